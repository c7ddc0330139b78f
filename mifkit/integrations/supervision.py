"""`mifkit[supervision]`: a `Tracker` that takes and returns `supervision.Detections`.

    import supervision as sv
    from mifkit.integrations.supervision import SupervisionTracker

    tracker = SupervisionTracker("mift", frame_size=(1920, 1080), fps=30)
    tracked = tracker.update_with_detections(sv.Detections.from_ultralytics(result), image=frame)
    tracked.tracker_id  # mifkit's ids, one per confirmed track of this frame

The returned detections are the input rows the confirmed tracks came from (class ids, masks and
data carried along), with `xyxy` replaced by the tracker's box and `tracker_id` set. Only people
should be passed in: filter by class first (`detections[detections.class_id == 0]`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable

import numpy as np

from mifkit.errors import MifkitError
from mifkit.tracker import Tracker, Tracks

INSTALL = "pip install 'mifkit[supervision]'"


def _supervision() -> Any:
    try:
        import supervision
    except ImportError:
        raise MifkitError(f"the supervision adapter needs the supervision package: {INSTALL}") from None
    return supervision


class SupervisionTracker:
    """roboflow-style `update_with_detections` over a mifkit pipeline."""

    def __init__(self, pipeline: str | Path = "mift", *, frame_size: tuple[int, int], fps: float | None = None,
                 overrides: Iterable[str] = (), **tracker_options: Any) -> None:
        self.sv = _supervision()
        self.tracker = Tracker(pipeline, frame_size=frame_size, fps=fps, overrides=overrides, **tracker_options)
        self.last_tracks: Tracks | None = None

    def update_with_detections(self, detections: Any, *, image: np.ndarray | None = None,
                               camera_warp: np.ndarray | None = None) -> Any:
        if not isinstance(detections, self.sv.Detections):
            raise TypeError(f"detections: expected supervision.Detections, got {type(detections).__name__}")
        scores = detections.confidence if detections.confidence is not None else np.ones(len(detections))
        tracks = self.tracker.update(detections.xyxy, scores, image=image, camera_warp=camera_warp)
        self.last_tracks = tracks
        rows = tracks.det_index
        if (rows < 0).any():  # a predicted box has no input row: keep only the matched ones
            keep = rows >= 0
            rows, boxes, ids = rows[keep], tracks.boxes[keep], tracks.ids[keep]
        else:
            boxes, ids = tracks.boxes, tracks.ids
        out = detections[rows]
        out.xyxy = boxes.astype(np.float32) if detections.xyxy.dtype == np.float32 else boxes.copy()
        out.tracker_id = ids.astype(int)
        return out

    update = update_with_detections

    def finish(self) -> np.ndarray:
        return self.tracker.finish()

    def reset(self) -> None:
        self.tracker.reset()
        self.last_tracks = None
