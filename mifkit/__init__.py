"""mifkit: a plugin-based toolkit for online pedestrian tracking-by-detection (MIF).

    from mifkit import Tracker
    tracker = Tracker("mift", frame_size=(1920, 1080), fps=30)
    tracks = tracker.update(boxes_xyxy, scores, image=frame)

Importing the package has no side effects: plugins are discovered only when a registry is built,
and `Tracker` / `Tracks` are imported on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"
__all__ = ["Tracker", "Tracks", "__version__"]

if TYPE_CHECKING:
    from mifkit.tracker import Tracker, Tracks


def __getattr__(name: str) -> Any:
    if name in ("Tracker", "Tracks"):
        from mifkit import tracker

        return getattr(tracker, name)
    raise AttributeError(f"module 'mifkit' has no attribute {name!r}")
