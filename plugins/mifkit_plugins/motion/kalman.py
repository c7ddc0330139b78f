"""`kalman`: pedestrian motion only, a fading-memory constant-velocity Kalman filter (Eq. 2 without warp)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mifkit.params import param
from mifkit.stages import Candidates, Detections, Frame, MotionStage, TrackColumns

from .kalman_core import BatchKalman, boxes_to_z, state_to_boxes


@dataclass(frozen=True)
class KalmanParams:
    alpha: float = param(1.2, "fading-memory factor of Eq. 2 (P = alpha F P F^T + Q); 1 = plain Kalman", ge=1.0)
    dt: float = param(0.15, "time step of the transition: position += dt * velocity per frame", gt=0.0)
    std_position: float = param(1 / 20, "process noise std of position, as a fraction of box height", gt=0.0)
    std_velocity: float = param(1 / 160, "process noise std of velocity, as a fraction of box height", gt=0.0)
    std_measurement: float = param(1 / 20, "measurement noise std, as a fraction of box height", gt=0.0)
    std_init_velocity: float = param(10 / 160, "initial velocity std of a new track, fraction of height", gt=0.0)


class KalmanMotion(MotionStage):
    """Constant-velocity Kalman filter with fading memory over [cx, cy, w, h] and their velocities."""

    name = "kalman"
    Params = KalmanParams
    distance_dof = 4

    def __init__(self, params: KalmanParams, sequence) -> None:
        super().__init__(params, sequence)
        self.kf = BatchKalman(params.dt, params.alpha, params.std_position, params.std_velocity,
                              params.std_measurement, params.std_init_velocity)

    def init_state(self, boxes: np.ndarray, frame: Frame) -> TrackColumns:
        mean, cov = self.kf.initiate(boxes)
        return {"mean": mean, "cov": cov}

    def transition(self, state: TrackColumns, frame: Frame) -> np.ndarray | None:
        """The state-transition matrix for this frame (None: the filter's constant F)."""
        return None

    def predict(self, state: TrackColumns, frame: Frame) -> None:
        state["mean"], state["cov"] = self.kf.predict(state["mean"], state["cov"], self.transition(state, frame))

    def boxes(self, state: TrackColumns) -> np.ndarray:
        return state_to_boxes(state["mean"])

    def distance(self, state: TrackColumns, candidates: Candidates, detections: Detections) -> np.ndarray:
        z = boxes_to_z(detections.boxes[candidates.det_idx])
        return self.kf.mahalanobis(state["mean"], state["cov"], candidates.track_idx, z)

    def update(self, state: TrackColumns, rows: np.ndarray, boxes: np.ndarray, frame: Frame) -> None:
        mean, cov = self.kf.update(state["mean"][rows], state["cov"][rows], boxes_to_z(boxes))
        state["mean"][rows] = mean
        state["cov"][rows] = cov
