"""Built-in camera-motion stages."""

from __future__ import annotations

import numpy as np

from mifkit.plugins import hookimpl
from mifkit.stages import CameraStage, Detections, Frame


class NoCameraMotion(CameraStage):
    """No camera motion: identity warp (static cameras, or motion stages that ignore the camera)."""

    name = "none"
    active = False

    def estimate(self, frame: Frame, detections: Detections) -> np.ndarray:
        return np.eye(2, 3)


@hookimpl
def register_stages():
    return [NoCameraMotion]
