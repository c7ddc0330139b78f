"""A constant-velocity Kalman filter over many boxes at once (batched numpy, no per-track loop).

State per track: [cx, cy, w, h, vcx, vcy, vw, vh]; measurement: [cx, cy, w, h]. Position moves by
`dt * velocity` per frame (the paper's time step, dt = 0.15 by default), and the prior covariance is
inflated by the fading-memory factor alpha: P = alpha F P F^T + Q (the paper's Eq. 2). Note that
filterpy's `KalmanFilter.alpha` is squared internally: the paper's alpha equals filterpy's alpha**2.
Process and measurement noise scale with the box height, so they fit near and far pedestrians alike.
"""

from __future__ import annotations

import numpy as np

NDIM = 4


def transition(dt: float) -> np.ndarray:
    F = np.eye(2 * NDIM)
    F[:NDIM, NDIM:] = dt * np.eye(NDIM)
    return F


def boxes_to_z(boxes: np.ndarray) -> np.ndarray:
    """(N, 4) x1, y1, x2, y2 -> (N, 4) cx, cy, w, h."""
    z = np.empty_like(boxes, dtype=np.float64)
    z[:, 0] = 0.5 * (boxes[:, 0] + boxes[:, 2])
    z[:, 1] = 0.5 * (boxes[:, 1] + boxes[:, 3])
    z[:, 2] = boxes[:, 2] - boxes[:, 0]
    z[:, 3] = boxes[:, 3] - boxes[:, 1]
    return z


def state_to_boxes(mean: np.ndarray) -> np.ndarray:
    half_w = 0.5 * mean[:, 2]
    half_h = 0.5 * mean[:, 3]
    return np.stack([mean[:, 0] - half_w, mean[:, 1] - half_h, mean[:, 0] + half_w, mean[:, 1] + half_h], axis=1)


class BatchKalman:
    """Noise model and the three batched operations: initiate, predict, update (+ Mahalanobis)."""

    def __init__(self, dt: float, alpha: float, std_position: float, std_velocity: float,
                 std_measurement: float, std_init_velocity: float) -> None:
        self.dt = dt
        self.alpha = alpha
        self.F = transition(dt)
        self.std_position = std_position
        self.std_velocity = std_velocity
        self.std_measurement = std_measurement
        self.std_init_velocity = std_init_velocity

    def _scale(self, h: np.ndarray) -> np.ndarray:
        return np.maximum(h, 1.0)

    def initiate(self, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = boxes_to_z(boxes)
        n = len(z)
        mean = np.zeros((n, 2 * NDIM))
        mean[:, :NDIM] = z
        h = self._scale(z[:, 3])
        std = np.empty((n, 2 * NDIM))
        std[:, :NDIM] = 2.0 * self.std_position * h[:, None]
        std[:, NDIM:] = self.std_init_velocity * h[:, None]
        cov = np.zeros((n, 2 * NDIM, 2 * NDIM))
        idx = np.arange(2 * NDIM)
        cov[:, idx, idx] = std ** 2
        return mean, cov

    def process_noise(self, mean: np.ndarray) -> np.ndarray:
        h = self._scale(mean[:, 3])
        var = np.empty((len(mean), 2 * NDIM))
        var[:, :NDIM] = (self.std_position * h[:, None]) ** 2
        var[:, NDIM:] = (self.std_velocity * h[:, None]) ** 2
        return var

    def predict(self, mean: np.ndarray, cov: np.ndarray, F: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """x = F x; P = alpha F P F^T + Q. `F` may be (8, 8) or per track (T, 8, 8)."""
        F = self.F if F is None else F
        if F.ndim == 2:
            mean = mean @ F.T
            cov = F @ cov @ F.T
        else:
            mean = np.einsum("tij,tj->ti", F, mean)
            cov = F @ cov @ np.swapaxes(F, 1, 2)
        cov *= self.alpha
        idx = np.arange(2 * NDIM)
        cov[:, idx, idx] += self.process_noise(mean)
        return mean, cov

    def measurement_var(self, mean: np.ndarray) -> np.ndarray:
        h = self._scale(mean[:, 3])
        return np.repeat(((self.std_measurement * h) ** 2)[:, None], NDIM, axis=1)

    def innovation(self, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
        """S = H P H^T + R, (T, 4, 4)."""
        S = cov[:, :NDIM, :NDIM].copy()
        idx = np.arange(NDIM)
        S[:, idx, idx] += self.measurement_var(mean)
        return S

    def mahalanobis(self, mean: np.ndarray, cov: np.ndarray, track_idx: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Squared Mahalanobis distance of measurement z[p] to track track_idx[p] (the paper's d_m)."""
        S_inv = np.linalg.inv(self.innovation(mean, cov))
        diff = z - mean[track_idx, :NDIM]
        return np.einsum("pi,pij,pj->p", diff, S_inv[track_idx], diff)

    def update(self, mean: np.ndarray, cov: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Standard Kalman correction of M tracks with their measurements z (M, 4)."""
        S = self.innovation(mean, cov)
        PHt = cov[:, :, :NDIM]  # P H^T, (M, 8, 4)
        K = np.swapaxes(np.linalg.solve(S, np.swapaxes(PHt, 1, 2)), 1, 2)  # P H^T S^-1 (S symmetric)
        innov = z - mean[:, :NDIM]
        mean = mean + np.einsum("mij,mj->mi", K, innov)
        cov = cov - K @ cov[:, :NDIM, :]
        return mean, cov
