"""Built-in ReID (embedding) stages."""

from __future__ import annotations

from mifkit.plugins import hookimpl
from mifkit.stages import Detections, Embeddings, Frame, ReIDStage


class NoReID(ReIDStage):
    """No appearance model: tracking by motion alone."""

    name = "none"
    active = False
    needs_images = False

    def embed(self, frame: Frame, detections: Detections) -> Embeddings:
        raise RuntimeError("the 'none' reid stage computes no embeddings")


@hookimpl
def register_stages():
    return [NoReID]
