"""Built-in appearance stages (per-track feature histories and appearance distances)."""

from __future__ import annotations

from mifkit.plugins import hookimpl
from mifkit.stages import AppearanceStage


class NoAppearance(AppearanceStage):
    """No appearance cue."""

    name = "none"
    active = False


@hookimpl
def register_stages():
    return [NoAppearance]
