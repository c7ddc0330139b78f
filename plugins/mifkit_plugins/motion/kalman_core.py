"""A constant-velocity Kalman filter over many boxes at once (batched numpy, no per-track loop).

Parametrisation
---------------
State per track ``s = [cx, cy, w, h, vcx, vcy, vw, vh]`` (box centre, width, height in full-resolution
pixels, and their rates of change); measurement ``z = [cx, cy, w, h]`` (``H = [I 0]``).

Transition ``F = [[I, dt I], [0, I]]``: per frame a position moves by ``dt * velocity``, so the velocity is
in pixels per *unit time* where one frame lasts ``dt`` (the paper's time step, 0.15). With constant
``Q`` and ``R`` the absolute scale of ``dt`` only rescales the velocity; together with the process noise
of the velocity it sets how fast the filter follows a change of speed.

Prior (paper Eq. 2 for ``G = F``; with the warp, ``J`` on the covariance is mifkit's departure, docs/paper.md)::

    s' = G s + b,   P' = alpha * G P G^T + Q'

with ``G = F`` for the plain filter; camera-aware models (``kalman_ecc``, ``mi``) pass ``G = J F``,
``b`` the warp's translation and ``Q' = J Q J^T`` (see `mifkit_plugins.motion.warp`). ``alpha`` is the
paper's fading-memory factor, multiplying the propagated covariance once. filterpy's ``KalmanFilter``
squares its ``alpha`` (``P = alpha**2 F P F^T + Q``): the paper's alpha equals filterpy's ``alpha**2``
(tested in ``tests/test_motion_kalman.py``).

Noise: standard deviations proportional to the box height ``h`` (taken from the state before the
prediction for ``Q``, from the prior for ``R``), so near and far pedestrians are treated alike:
``Q = diag((sp h)^2 x4, (sv h)^2 x4)``, ``R = (sm h)^2 I``.

Speed: ``S^-1`` is computed once per frame (for the Mahalanobis distances) and reused by the update of
the matched tracks; the 4x4 inverse is a vectorised symmetric-positive-definite solve (``np.linalg.inv``
over the batch), the predict is one broadcast matmul against a single (8, 8) matrix.
"""

from __future__ import annotations

import numpy as np

from .warp import state_warp, warped_transition

NDIM = 4
SDIM = 2 * NDIM
_DIAG8 = np.arange(SDIM)
_DIAG4 = np.arange(NDIM)


def transition(dt: float) -> np.ndarray:
    """Constant-velocity transition over [pos(4), vel(4)] with position += dt * velocity."""
    F = np.eye(SDIM)
    F[:NDIM, NDIM:] = dt * np.eye(NDIM)
    return F


# The box conversions as one small matrix product each (5-6x faster than column-wise arithmetic on
# small batches, and bit-identical: the products by 0.5 and 1 are exact, each output is one rounded sum).
_TLBR_TO_Z = np.array([[0.5, 0.0, -1.0, 0.0],
                       [0.0, 0.5, 0.0, -1.0],
                       [0.5, 0.0, 1.0, 0.0],
                       [0.0, 0.5, 0.0, 1.0]])
_Z_TO_TLBR = np.array([[1.0, 0.0, 1.0, 0.0],
                       [0.0, 1.0, 0.0, 1.0],
                       [-0.5, 0.0, 0.5, 0.0],
                       [0.0, -0.5, 0.0, 0.5]])


def boxes_to_z(boxes: np.ndarray) -> np.ndarray:
    """(N, 4) x1, y1, x2, y2 -> (N, 4) cx, cy, w, h."""
    return np.asarray(boxes, dtype=np.float64) @ _TLBR_TO_Z


def state_to_boxes(mean: np.ndarray) -> np.ndarray:
    """(T, >=4) states -> (T, 4) x1, y1, x2, y2."""
    return mean[:, :4] @ _Z_TO_TLBR


class BatchKalman:
    """Noise model and the batched operations: initiate, predict, innovation, Mahalanobis, update."""

    def __init__(self, dt: float, alpha: float, std_position: float, std_velocity: float,
                 std_measurement: float, std_init_velocity: float, init_position_factor: float = 2.0) -> None:
        self.dt = float(dt)
        self.alpha = float(alpha)
        self.F = transition(self.dt)
        self.std_position = std_position
        self.std_velocity = std_velocity
        self.std_measurement = std_measurement
        self.std_init_velocity = std_init_velocity
        self.init_position_factor = init_position_factor
        # Q / h^2 as a diagonal and as a matrix, so camera-aware predicts can pass J Q J^T / h^2.
        self.q_unit = np.concatenate([np.full(NDIM, std_position ** 2), np.full(NDIM, std_velocity ** 2)])
        self.Q_unit = np.diag(self.q_unit)
        self.r_unit = std_measurement ** 2
        self._compact_cache: dict = {}

    @staticmethod
    def _h2(mean: np.ndarray) -> np.ndarray:
        h = np.maximum(mean[:, 3], 1.0)
        return h * h

    # ------------------------------------------------------------------ model pieces (also used by tests)

    def process_noise(self, mean: np.ndarray) -> np.ndarray:
        """(T, 8, 8) Q for each track (from the height in `mean`)."""
        return self._h2(mean)[:, None, None] * self.Q_unit

    def measurement_noise(self, mean: np.ndarray) -> np.ndarray:
        """(T, 4, 4) R for each track (from the height in `mean`)."""
        return (self.r_unit * self._h2(mean))[:, None, None] * np.eye(NDIM)

    # ------------------------------------------------------------------ operations

    def initiate(self, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = boxes_to_z(boxes)
        n = len(z)
        mean = np.zeros((n, SDIM))
        mean[:, :NDIM] = z
        h2 = self._h2(z)
        var = np.empty((n, SDIM))
        var[:, :NDIM] = (self.init_position_factor * self.std_position) ** 2 * h2[:, None]
        var[:, NDIM:] = self.std_init_velocity ** 2 * h2[:, None]
        cov = np.zeros((n, SDIM, SDIM))
        cov[:, _DIAG8, _DIAG8] = var
        return mean, cov

    def predict(self, mean: np.ndarray, cov: np.ndarray, G: np.ndarray | None = None,
                b: np.ndarray | None = None, Q_unit: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """s' = G s + b; P' = alpha G P G^T + h^2 Q_unit. G (8, 8) shared by all tracks (default F)."""
        G = self.F if G is None else G
        h2 = self._h2(mean)
        new_mean = mean @ G.T
        if b is not None:
            new_mean += b
        # G P G^T: the right product as one (T*8, 8) x (8, 8) GEMM, then a broadcast left product
        # (about 2x faster than `G @ cov @ G.T` on small batches)
        n = cov.shape[0]
        new_cov = np.matmul(G, (cov.reshape(n * SDIM, SDIM) @ G.T).reshape(n, SDIM, SDIM))
        new_cov *= self.alpha
        if Q_unit is None:
            new_cov[:, _DIAG8, _DIAG8] += h2[:, None] * self.q_unit
        else:
            new_cov += h2[:, None, None] * Q_unit
        return new_mean, new_cov

    def innovation(self, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
        """S = H P H^T + R, (T, 4, 4)."""
        S = cov[:, :NDIM, :NDIM].copy()
        S[:, _DIAG4, _DIAG4] += (self.r_unit * self._h2(mean))[:, None]
        return S

    def innovation_inverse(self, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
        return np.linalg.inv(self.innovation(mean, cov))

    @staticmethod
    def mahalanobis_with(S_inv: np.ndarray, mean: np.ndarray, track_idx: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Squared Mahalanobis distance (det - track)^T S^-1 (det - track) per pair (the paper's d_m)."""
        diff = z - mean[track_idx, :NDIM]
        tmp = (S_inv[track_idx] @ diff[:, :, None])[:, :, 0]
        return np.einsum("pi,pi->p", diff, tmp)

    def mahalanobis(self, mean: np.ndarray, cov: np.ndarray, track_idx: np.ndarray, z: np.ndarray) -> np.ndarray:
        return self.mahalanobis_with(self.innovation_inverse(mean, cov), mean, track_idx, z)

    def update(self, mean: np.ndarray, cov: np.ndarray, z: np.ndarray,
               S_inv: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Kalman correction of M tracks with measurements z (M, 4); `S_inv` (M, 4, 4) if already known."""
        if S_inv is None:
            S_inv = self.innovation_inverse(mean, cov)
        K = cov[:, :, :NDIM] @ S_inv  # P H^T S^-1, (M, 8, 4)
        innov = z - mean[:, :NDIM]
        new_mean = mean + (K @ innov[:, :, None])[:, :, 0]
        new_cov = cov - K @ cov[:, :NDIM, :]
        return new_mean, new_cov


# ---------------------------------------------------------------------------- compact (shared-block) form
#
# With the noise model above every one of the four coordinates has the same initial variances, the
# same Q and the same R (all proportional to h^2 of the same track), and F treats them alike. A warp
# that is a similarity (L = s Rot, as in the MOTChallenge GMC files and ECC's euclidean mode) keeps this
# symmetry: J (C kron I4) J^T = s^2 (C kron I4) since Rot Rot^T = I. So the 8x8 covariance is exactly
# P = C kron I4 with C the 2x2 covariance of (position, velocity) shared by cx, cy, w and h, S is the
# scalar (C00 + r h^2) times I4, and predict / update / Mahalanobis reduce to a few (T,) operations.
# The stages use this form while the warps are similarities and expand to the full 8x8 filter for good
# at the first warp that is not (`expand_compact`). Stored as (T, 3) = [C00, C01, C11].


def initiate_compact(kf: BatchKalman, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    z = boxes_to_z(boxes)
    mean = np.zeros((len(z), SDIM))
    mean[:, :NDIM] = z
    h2 = kf._h2(z)
    c = np.zeros((len(z), 3))
    c[:, 0] = (kf.init_position_factor * kf.std_position) ** 2 * h2
    c[:, 2] = kf.std_init_velocity ** 2 * h2
    return mean, c


def predict_compact(kf: BatchKalman, mean: np.ndarray, c: np.ndarray, G: np.ndarray | None, b: np.ndarray | None,
                    step: float, scale2: float) -> tuple[np.ndarray, np.ndarray]:
    """s' = G s + b (G = J F_step); C' = scale2 (alpha F2 C F2^T + Q2), F2 = [[1, step], [0, 1]].

    C' is linear in [C00, C01, C11]: one (T, 3) x (3, 3) product plus h^2 times the noise row."""
    h2 = kf._h2(mean)
    new_mean = mean @ (kf.F if G is None else G).T
    if b is not None:
        new_mean += b
    key = (step, scale2)
    cached = kf._compact_cache.get(key)
    if cached is None:
        a = kf.alpha * scale2
        M = np.array([[a, 2.0 * a * step, a * step * step],
                      [0.0, a, a * step],
                      [0.0, 0.0, a]])
        q = scale2 * np.array([kf.std_position ** 2, 0.0, kf.std_velocity ** 2])
        cached = (M.T.copy(), q)
        if len(kf._compact_cache) < 64:  # kalman / kalman_ecc reuse a few keys; mi's steps vary per frame
            kf._compact_cache[key] = cached
    Mt, q = cached
    out = c @ Mt
    out += h2[:, None] * q
    return new_mean, out


def innovation_compact(kf: BatchKalman, mean: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(T,) the scalar s of S = s I4."""
    return c[:, 0] + kf.r_unit * kf._h2(mean)


def mahalanobis_compact(s: np.ndarray, mean: np.ndarray, track_idx: np.ndarray, z: np.ndarray) -> np.ndarray:
    diff = z - mean[track_idx, :NDIM]
    diff *= diff
    return diff.sum(axis=1) / s[track_idx]


_K_SEL = np.array([0, 0, 1])
_C_SEL = np.array([0, 1, 1])


def update_compact(mean: np.ndarray, c: np.ndarray, z: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Kalman correction in the compact form: K = [C00, C01]^T / s (kron I4), P -= K H P."""
    k = c[:, :2] / s[:, None]  # (M, 2): gains of position and velocity
    innov = z - mean[:, :NDIM]
    new_mean = mean + (k[:, :, None] * innov[:, None, :]).reshape(len(mean), SDIM)
    # C00 -= k0 C00, C01 -= k0 C01, C11 -= k1 C01
    out = c - k[:, _K_SEL] * c[:, _C_SEL]
    return new_mean, out


def expand_compact(c: np.ndarray) -> np.ndarray:
    """(T, 3) [C00, C01, C11] -> (T, 8, 8) C kron I4."""
    full = np.zeros((len(c), SDIM, SDIM))
    i = np.arange(NDIM)
    full[:, i, i] = c[:, 0:1]
    full[:, i, i + NDIM] = c[:, 1:2]
    full[:, i + NDIM, i] = c[:, 1:2]
    full[:, i + NDIM, i + NDIM] = c[:, 2:3]
    return full


def similarity_scale(A: np.ndarray, tol: float = 1e-12) -> float | None:
    """s if the 2x2 part of `A` is s times a rotation (within `tol`), else None."""
    a00, a01, a10, a11 = A[0, 0], A[0, 1], A[1, 0], A[1, 1]
    if abs(a00 - a11) <= tol and abs(a01 + a10) <= tol:
        return float(np.hypot(a00, a10))
    return None


# ---------------------------------------------------------------------------- the two backends
#
# One interface over the two covariance forms, so a motion stage never branches on the form: it asks
# its backend, and swaps the compact backend for the full one (`expand_compact` on the stored
# covariances) at the first warp the compact form cannot represent.


class CompactCovariance:
    """(T, 3) shared 2x2 blocks: exact while every warp is a similarity (see above); the fast form."""

    compact = True

    def __init__(self, kf: BatchKalman) -> None:
        self.kf = kf

    @staticmethod
    def handles(A: np.ndarray) -> bool:
        return similarity_scale(A) is not None

    def initiate(self, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return initiate_compact(self.kf, boxes)

    def predict(self, mean: np.ndarray, cov: np.ndarray, step: float,
                A: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Prior: position += step * velocity, then the warp `A` (None: no warp)."""
        kf = self.kf
        if A is None:
            return predict_compact(kf, mean, cov, kf.F if step == kf.dt else transition(step), None, step, 1.0)
        scale = similarity_scale(A)
        G, b = warped_transition(A, step)  # warp(F s) = J F s + b
        return predict_compact(kf, mean, cov, G, b, step, scale * scale)  # type: ignore[operator]

    def innovation(self, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
        """(T,) scalar s of S = s I4."""
        return innovation_compact(self.kf, mean, cov)

    @staticmethod
    def mahalanobis(S: np.ndarray, mean: np.ndarray, track_idx: np.ndarray, z: np.ndarray) -> np.ndarray:
        return mahalanobis_compact(S, mean, track_idx, z)

    @staticmethod
    def update(mean: np.ndarray, cov: np.ndarray, z: np.ndarray, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return update_compact(mean, cov, z, S)

    @staticmethod
    def full(cov: np.ndarray) -> np.ndarray:
        return expand_compact(cov)


class FullCovariance:
    """(T, 8, 8) covariances: exact for any warp (affine, anisotropic)."""

    compact = False

    def __init__(self, kf: BatchKalman) -> None:
        self.kf = kf

    @staticmethod
    def handles(A: np.ndarray) -> bool:
        return True

    def initiate(self, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.kf.initiate(boxes)

    def predict(self, mean: np.ndarray, cov: np.ndarray, step: float,
                A: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Prior: position += step * velocity, then the warp `A` (None: no warp)."""
        kf = self.kf
        if A is None:
            return kf.predict(mean, cov, kf.F if step == kf.dt else transition(step))
        G, b = warped_transition(A, step)
        J, _ = state_warp(A)  # J (alpha F P F^T + Q) J^T = alpha G P G^T + J Q J^T
        return kf.predict(mean, cov, G, b, J @ kf.Q_unit @ J.T)

    def innovation(self, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
        """(T, 4, 4) S^-1."""
        return self.kf.innovation_inverse(mean, cov)

    @staticmethod
    def mahalanobis(S: np.ndarray, mean: np.ndarray, track_idx: np.ndarray, z: np.ndarray) -> np.ndarray:
        return BatchKalman.mahalanobis_with(S, mean, track_idx, z)

    def update(self, mean: np.ndarray, cov: np.ndarray, z: np.ndarray, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.kf.update(mean, cov, z, S)

    @staticmethod
    def full(cov: np.ndarray) -> np.ndarray:
        return cov


CovarianceBackend = CompactCovariance | FullCovariance
