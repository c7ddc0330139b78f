"""Kalman motion stages of the paper (Table 1 rows): `kalman`, `kalman_ecc` (Eq. 2, with a departure: the
covariance is warped too, docs/paper.md) and `mi` (Eq. 3-4).

All three share the batched filter of `kalman_core` over ``[cx, cy, w, h, vcx, vcy, vw, vh]`` and differ
only in the per-frame prior:

- ``kalman``:      s' = F s,             P' = alpha F P F^T + Q
- ``kalman_ecc``:  s' = warp(F s),       P' = J (alpha F P F^T + Q) J^T
- ``mi``:          s' = warp(F_c s),     P' = J (alpha F_c P F_c^T + Q) J^T,  F_c = [[I, (dt + Ic) I], [0, I]]

with J the warp's action on the state (`warp.state_warp`). Since one warp holds for the whole frame,
each prior is a single (8, 8) matrix ``G = J F`` and offset ``b`` shared by every track.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, TypeVar

import numpy as np

from mifkit.params import param
from mifkit.stages import Candidates, Detections, Frame, MotionStage, SequenceInfo, TrackColumns

from .kalman_core import (
    NDIM,
    BatchKalman,
    CompactCovariance,
    CovarianceBackend,
    FullCovariance,
    boxes_to_z,
    expand_compact,
    state_to_boxes,
)
from .warp import intension


@dataclass(frozen=True)
class KalmanParams:
    alpha: float = param(1.2, "fading-memory factor of Eq. 2 (P = alpha F P F^T + Q); 1 = plain Kalman "
                              "(filterpy's alpha is the square root of this)", ge=1.0)
    dt: float = param(0.15, "time step of the transition: position += dt * velocity per frame", gt=0.0)
    std_position: float = param(1 / 160, "process noise std of position, as a fraction of box height "
                                         "(measured on MOT17 train: smaller than SORT's 1/20 is better, "
                                         "see docs/motion.md)", gt=0.0)
    std_velocity: float = param(1 / 160, "process noise std of velocity, as a fraction of box height", gt=0.0)
    std_measurement: float = param(1 / 10, "measurement noise std, as a fraction of box height", gt=0.0)
    std_init_velocity: float = param(10 / 160, "initial velocity std of a new track, fraction of height", gt=0.0)
    init_position_factor: float = param(2.0, "initial position std of a new track = this x std_position", gt=0.0)


KalmanP = TypeVar("KalmanP", bound=KalmanParams)


class KalmanMotion(MotionStage[KalmanP]):
    """Constant-velocity Kalman filter with fading memory over [cx, cy, w, h] and their velocities."""

    name = "kalman"
    Params = KalmanParams
    distance_dof = 4

    def __init__(self, params: KalmanP, sequence: SequenceInfo) -> None:
        super().__init__(params, sequence)
        self.kf = BatchKalman(params.dt, params.alpha, params.std_position, params.std_velocity,
                              params.std_measurement, params.std_init_velocity, params.init_position_factor)
        # Compact covariance form (see kalman_core): exact while every warp is a similarity; the first
        # other warp switches this sequence's tracks to the full 8x8 filter.
        self.backend: CovarianceBackend = CompactCovariance(self.kf)
        self._S: np.ndarray | None = None  # this frame's S^-1 (full) or scalar s (compact), per track

    @property
    def compact(self) -> bool:
        return self.backend.compact

    def use_full_covariance(self, state: TrackColumns | None = None) -> None:
        """Switch to the full 8x8 backend (for good), expanding the covariances in `state`."""
        if self.backend.compact:
            self.backend = FullCovariance(self.kf)
            if state is not None:
                state["cov"] = expand_compact(state["cov"])

    def init_state(self, boxes: np.ndarray, frame: Frame) -> TrackColumns:
        mean, cov = self.backend.initiate(boxes)
        return {"mean": mean, "cov": cov}

    def prior_model(self, frame: Frame) -> tuple[float, np.ndarray | None]:
        """(step, warp) of this frame's prior: position += step * velocity, then the warp (None: none)."""
        return self.params.dt, None

    def predict(self, state: TrackColumns, frame: Frame) -> None:
        step, A = self.prior_model(frame)
        self._S = None
        if A is not None and not self.backend.handles(A):
            self.use_full_covariance(state)
        state["mean"], state["cov"] = self.backend.predict(state["mean"], state["cov"], step, A)

    def boxes(self, state: TrackColumns) -> np.ndarray:
        return state_to_boxes(state["mean"])

    def _innovation(self, state: TrackColumns) -> np.ndarray:
        S = self._S
        if S is None or S.shape[0] != state["mean"].shape[0]:
            S = self._S = self.backend.innovation(state["mean"], state["cov"])
        return S

    def distance(self, state: TrackColumns, candidates: Candidates, detections: Detections) -> np.ndarray:
        z = boxes_to_z(detections.boxes[candidates.det_idx])
        return self.backend.mahalanobis(self._innovation(state), state["mean"], candidates.track_idx, z)

    def update(self, state: TrackColumns, rows: np.ndarray, boxes: np.ndarray, frame: Frame) -> None:
        S = self._innovation(state)[rows]
        mean, cov = self.backend.update(state["mean"][rows], state["cov"][rows], boxes_to_z(boxes), S)
        state["mean"][rows] = mean
        state["cov"][rows] = cov
        self._S = None  # the matched tracks' posteriors changed

    def full_covariance(self, state: TrackColumns) -> np.ndarray:
        """(T, 8, 8) covariance whatever the internal form (for tests and inspection)."""
        return self.backend.full(state["cov"])


class KalmanEccMotion(KalmanMotion[KalmanP]):
    """Kalman+ECC (Eq. 2 warps the state; warping the covariance as well is mifkit's departure)."""

    name = "kalman_ecc"
    Params = KalmanParams
    uses_camera_motion = True

    def prior_model(self, frame: Frame) -> tuple[float, np.ndarray | None]:
        return self.params.dt, frame.camera_warp


@dataclass(frozen=True)
class MIParams(KalmanParams):
    ic_translation: Literal["pixels", "image", "none"] = param(
        "pixels", "how Eq. 3 scales the warp's translation (pixels) against its unitless linear part: "
                  "'pixels' = literal vec(A); 'image' = divided by image width/height; 'none' = left out")
    ic_gain: float = param(1.0, "multiplier of Ic in F_c (1 = Eq. 4 as written)", ge=0.0)
    ic_max: float = param(2.0, "upper clip of the intension Ic (2 = its natural maximum: no clipping)", ge=0.0)


class MIMotion(KalmanEccMotion[MIParams]):
    """Motion integration (Eq. 3-4): transition coupling position to velocity by (dt + Ic), then the warp."""

    name = "mi"
    Params = MIParams

    def __init__(self, params: MIParams, sequence: SequenceInfo) -> None:
        super().__init__(params, sequence)
        self.ic_sum = 0.0
        self.ic_count = 0

    def intension(self, A: np.ndarray) -> float:
        p = self.params
        ic = intension(A, p.ic_translation, float(self.sequence.width), float(self.sequence.height))
        return min(p.ic_gain * ic, p.ic_max)

    def prior_model(self, frame: Frame) -> tuple[float, np.ndarray | None]:
        A = frame.camera_warp
        if A is None:
            return self.params.dt, None
        ic = self.intension(A)
        self.ic_sum += ic
        self.ic_count += 1
        return self.params.dt + ic, A

    def stats(self) -> dict[str, float | int]:
        # sums (the CLI adds stats over sequences): mean Ic = ic_sum / ic_frames
        return {"ic_sum": self.ic_sum, "ic_frames": self.ic_count}


__all__ = ["KalmanMotion", "KalmanEccMotion", "MIMotion", "NDIM"]
