"""Motion stages that carry a box only (no velocity, no covariance): `ecc` and `ego` of Table 1.

Both keep the last box of a track (the matched detection after an update) and move it by the camera
only: `ecc` with the frame's 2x3 warp, `ego` with the paper's Eq. 1 (epipolar constraint of the four
corners plus a constant-shape term) from a fundamental matrix estimated between consecutive frames.
Neither has a motion distance: associations fall back to box overlap.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeVar

import cv2
import numpy as np

from mifkit.geometry import warp_boxes
from mifkit.params import NoParams, param
from mifkit.stages import Frame, MotionStage, TrackColumns

BoxP = TypeVar("BoxP")


class _BoxMotion(MotionStage[BoxP]):
    distance_dof = 4

    def init_state(self, boxes: np.ndarray, frame: Frame) -> TrackColumns:
        return {"box": np.array(boxes, dtype=np.float64, copy=True)}

    def boxes(self, state: TrackColumns) -> np.ndarray:
        return state["box"]

    def update(self, state: TrackColumns, rows: np.ndarray, boxes: np.ndarray, frame: Frame) -> None:
        state["box"][rows] = boxes


class EccMotion(_BoxMotion[NoParams]):
    """Camera motion only: each track's box is carried by the frame's warp (no pedestrian motion)."""

    name = "ecc"
    uses_camera_motion = True

    def predict(self, state: TrackColumns, frame: Frame) -> None:
        if frame.camera_warp is not None:
            state["box"] = warp_boxes(state["box"], frame.camera_warp)


@dataclass(frozen=True)
class EgoParams:
    downscale: int = param(2, "features are found on the grayscale image shrunk by this factor", ge=1)
    max_corners: int = param(1000, "GFTT corners tracked by pyramidal Lucas-Kanade", ge=8)
    quality_level: float = param(0.01, "GFTT quality level", gt=0.0, lt=1.0)
    min_distance: float = param(8.0, "GFTT minimum distance between corners (working pixels)", ge=1.0)
    ransac_threshold: float = param(1.0, "RANSAC point-to-epipolar-line threshold (full-resolution px)", gt=0.0)
    min_inliers: int = param(15, "fewer RANSAC inliers than this: no fundamental matrix, boxes stay put", ge=8)
    shape_weight: float = param(1.0, "weight of Eq. 1's shape term (box diagonal kept from the last frame)",
                                ge=0.0)
    stay_weight: float = param(0.01, "weight of |x' - x|^2 ('targets have slow motion'): regularises the "
                                     "directions the epipolar lines leave free (e.g. along the lines)", gt=0.0)


class EgoMotion(_BoxMotion[EgoParams]):
    """Eq. 1 baseline: fundamental matrix from tracked corners, boxes moved onto the epipolar lines."""

    name = "ego"
    Params = EgoParams
    needs_images = True

    def __init__(self, params: EgoParams, sequence) -> None:
        super().__init__(params, sequence)
        self._gray: np.ndarray | None = None
        self._gray_index = -1
        self.estimates = 0
        self.failures = 0

    # -------------------------------------------------------------- images and the fundamental matrix

    def _remember(self, frame: Frame) -> np.ndarray:
        if self._gray_index != frame.index:
            img = frame.image()
            gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
            d = self.params.downscale
            if d > 1:
                gray = cv2.resize(gray, (gray.shape[1] // d, gray.shape[0] // d), interpolation=cv2.INTER_AREA)
            self._gray, self._gray_index = gray, frame.index
        assert self._gray is not None
        return self._gray

    def fundamental(self, prev: np.ndarray, cur: np.ndarray) -> np.ndarray | None:
        """F with x_cur^T F x_prev = 0 in full-resolution pixels, or None when estimation fails."""
        p = self.params
        self.estimates += 1
        pts = cv2.goodFeaturesToTrack(prev, p.max_corners, p.quality_level, p.min_distance, blockSize=3)
        if pts is None or len(pts) < p.min_inliers:
            self.failures += 1
            return None
        nxt, status, _ = cv2.calcOpticalFlowPyrLK(prev, cur, pts, None)
        ok = status.reshape(-1) == 1
        if ok.sum() < p.min_inliers:
            self.failures += 1
            return None
        d = float(p.downscale)
        p0 = (pts.reshape(-1, 2)[ok].astype(np.float64) + 0.5) * d - 0.5
        p1 = (nxt.reshape(-1, 2)[ok].astype(np.float64) + 0.5) * d - 0.5
        F, inliers = cv2.findFundamentalMat(p0, p1, cv2.FM_RANSAC, p.ransac_threshold, 0.99)
        if F is None or F.shape != (3, 3) or inliers is None or int(inliers.sum()) < p.min_inliers:
            self.failures += 1
            return None
        return F

    # -------------------------------------------------------------- Eq. 1

    def solve_boxes(self, boxes: np.ndarray, F: np.ndarray) -> np.ndarray:
        """Minimise Eq. 1 for every box at once (linear least squares in x1', y1', x2', y2').

        Residuals per box: the distance of each new corner to the epipolar line F x_i of its old corner
        (Eq. 1's algebraic residual divided by the line normal's norm, so it is in pixels), the shape
        term (x3' - x1') - (x3 - x1) weighted by sqrt(shape_weight), and sqrt(stay_weight) (x' - x).
        """
        p = self.params
        n = len(boxes)
        x1, y1, x2, y2 = boxes.T
        corners = np.stack([np.stack([x1, y1], 1), np.stack([x2, y1], 1),
                            np.stack([x2, y2], 1), np.stack([x1, y2], 1)], axis=1)  # (n, 4, 2)
        homog = np.concatenate([corners, np.ones((n, 4, 1))], axis=2)
        lines = homog @ F.T  # (n, 4, 3): a x' + b y' + c = 0 in the current frame
        norm = np.hypot(lines[..., 0], lines[..., 1])
        lines = lines / np.maximum(norm, 1e-12)[..., None]
        # which unknown (0: x1', 1: y1', 2: x2', 3: y2') each corner's x and y are
        xi = (0, 2, 2, 0)
        yi = (1, 1, 3, 3)
        rows = 4 + 2 + 4
        M = np.zeros((n, rows, 4))
        y = np.zeros((n, rows))
        for k in range(4):
            M[:, k, xi[k]] = lines[:, k, 0]
            M[:, k, yi[k]] = lines[:, k, 1]
            y[:, k] = -lines[:, k, 2]
        ws = np.sqrt(p.shape_weight)
        M[:, 4, 2], M[:, 4, 0], y[:, 4] = ws, -ws, ws * (x2 - x1)
        M[:, 5, 3], M[:, 5, 1], y[:, 5] = ws, -ws, ws * (y2 - y1)
        wr = np.sqrt(p.stay_weight)
        for k in range(4):
            M[:, 6 + k, k] = wr
            y[:, 6 + k] = wr * boxes[:, k]
        MtM = np.swapaxes(M, 1, 2) @ M
        Mty = (np.swapaxes(M, 1, 2) @ y[:, :, None])[:, :, 0]
        out = np.linalg.solve(MtM, Mty[:, :, None])[:, :, 0]
        bad = ~np.isfinite(out).all(axis=1) | (out[:, 2] <= out[:, 0]) | (out[:, 3] <= out[:, 1])
        out[bad] = boxes[bad]
        return out

    # -------------------------------------------------------------- stage interface

    def init_state(self, boxes: np.ndarray, frame: Frame) -> TrackColumns:
        self._remember(frame)
        return super().init_state(boxes, frame)

    def predict(self, state: TrackColumns, frame: Frame) -> None:
        prev = self._gray if self._gray_index == frame.index - 1 else None
        cur = self._remember(frame)
        if prev is None or len(state["box"]) == 0:
            return
        F = self.fundamental(prev, cur)
        if F is not None:
            state["box"] = self.solve_boxes(state["box"], F)

    def stats(self) -> dict[str, float | int]:
        return {"fundamental_estimates": self.estimates, "fundamental_failures": self.failures}
