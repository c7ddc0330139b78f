"""`motion_blobs` detector: how to wrap your own detection model as a mifkit detector stage.

Everything model-specific lives in `load_model`, which returns a callable
`model(image_bgr) -> (boxes_xyxy, scores)`. Replace it with your network (load the weights once
there, run it in the callable) and keep the stage class as it is. The stand-in model here is real
but simple: moving foreground blobs of a static camera (OpenCV's MOG2 background subtractor),
scored by how much of their box is foreground.

Use it with `mifkit track VIDEO --detector motion_blobs` once this package is installed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

from mifkit.params import param
from mifkit.stages import Detections, DetectorStage, Frame, SequenceInfo

Model = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class MotionBlobParams:
    history: int = param(100, "frames the background model remembers", ge=1)
    min_height: int = param(40, "blobs lower than this many pixels are not people", ge=1)
    min_fill: float = param(0.2, "fraction of the box that must be foreground", ge=0.0, le=1.0)


def load_model(params: MotionBlobParams) -> Model:
    """Your model goes here: return a callable from a BGR uint8 image to (N, 4) x1, y1, x2, y2
    boxes in that image's pixels and (N,) scores (any scale)."""
    subtractor = cv2.createBackgroundSubtractorMOG2(history=params.history, detectShadows=False)
    kernel = np.ones((5, 5), np.uint8)

    def model(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mask = subtractor.apply(image)
        mask = cv2.morphologyEx((mask > 0).astype(np.uint8), cv2.MORPH_CLOSE, kernel)
        n, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        x, y, w, h, area = (stats[1:, i].astype(np.float64) for i in range(5))  # label 0 is the background
        fill = area / np.maximum(w * h, 1.0)
        keep = (h >= params.min_height) & (fill >= params.min_fill)
        boxes = np.stack([x, y, x + w, y + h], axis=1)[keep]
        return boxes, fill[keep]

    return model


class MotionBlobDetector(DetectorStage):
    """Moving blobs of a static camera (MOG2), shown as the template for wrapping your own model."""

    name = "motion_blobs"
    Params = MotionBlobParams
    needs_images = True

    def __init__(self, params: MotionBlobParams, sequence: SequenceInfo) -> None:
        super().__init__(params, sequence)
        self.model = load_model(params)  # one instance per sequence: its state never leaks across

    def detect(self, frame: Frame) -> Detections:
        boxes, scores = self.model(frame.image())
        return Detections(np.asarray(boxes, dtype=np.float64).reshape(-1, 4),
                          np.asarray(scores, dtype=np.float64).reshape(-1))
