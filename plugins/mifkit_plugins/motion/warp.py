"""Camera warps acting on box states, and the camera-motion intension Ic of the paper's Eq. 3.

A warp ``A = [L | t]`` (2x3, previous frame -> current frame, full-resolution pixels) moves a box state
``[cx, cy, w, h, vcx, vcy, vw, vh]`` as

    centre   c' = L c + t              (exact)
    size     w' = sx w,  h' = sy h     (sx, sy: stretch of the image x / y axes = column norms of L)
    velocity v_c' = L v_c,  v_w' = sx v_w,  v_h' = sy v_h

which is the box convention of `mifkit.geometry.warp_boxes` (centre warped, axis-aligned box scaled by
the axis stretches). The map is affine in the state, ``s' = J s + b`` with ``J = diag(L, sx, sy, L, sx, sy)``
and ``b = [t, 0, ..., 0]``, so the covariance transforms exactly as ``J P J^T``.
"""

from __future__ import annotations

import math

import numpy as np

IDENTITY = np.eye(2, 3)


def state_warp(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(J (8, 8), b (8,)) of the warp `A` acting on [cx, cy, w, h, vcx, vcy, vw, vh]."""
    A = np.asarray(A, dtype=np.float64)
    L = A[:, :2]
    sx = math.hypot(L[0, 0], L[1, 0])
    sy = math.hypot(L[0, 1], L[1, 1])
    J = np.zeros((8, 8))
    J[0:2, 0:2] = L
    J[2, 2] = sx
    J[3, 3] = sy
    J[4:6, 4:6] = L
    J[6, 6] = sx
    J[7, 7] = sy
    b = np.zeros(8)
    b[0:2] = A[:, 2]
    return J, b


def warped_transition(A: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """(G, b) with G = J F_step and b the translation: warp(F_step s) = G s + b, built in one go.

    J F = [[J1, step J1], [0, J1]] with J1 = diag(L, sx, sy); a per-frame hot path, so the (8, 8)
    matrix is made from one nested list instead of element-wise writes."""
    (a00, a01, tx), (a10, a11, ty) = A.tolist()
    sx = math.hypot(a00, a10)
    sy = math.hypot(a01, a11)
    k = step
    G = np.array([
        [a00, a01, 0.0, 0.0, k * a00, k * a01, 0.0, 0.0],
        [a10, a11, 0.0, 0.0, k * a10, k * a11, 0.0, 0.0],
        [0.0, 0.0, sx, 0.0, 0.0, 0.0, k * sx, 0.0],
        [0.0, 0.0, 0.0, sy, 0.0, 0.0, 0.0, k * sy],
        [0.0, 0.0, 0.0, 0.0, a00, a01, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, a10, a11, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, sx, 0.0],
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, sy],
    ])
    b = np.array([tx, ty, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    return G, b


def intension(A: np.ndarray, translation: str = "pixels", width: float = 1.0, height: float = 1.0) -> float:
    """The paper's Eq. 3: Ic = 1 - (W . R) / (|W| |R|), W = vec(A), R = vec([I | 0]).

    ``W . R = a00 + a11`` and ``|R| = sqrt(2)``. The translation column of `A` is in pixels, so Ic depends
    on how it is scaled relative to the unitless linear part:

    - ``"pixels"``: the literal reading, W = vec(A) as estimated (a 10 px shift gives Ic ~ 0.86);
    - ``"image"``: the translation divided by the image width / height (a 10 px shift on a 1920-wide
      frame gives Ic ~ 1e-5: only rotation / zoom count);
    - ``"none"``: the translation left out (W = vec(L)): rotation and zoom only.
    Ic is 0 for the identity in every reading and lies in [0, 2].
    """
    A = np.asarray(A, dtype=np.float64)
    if translation == "pixels":
        tx, ty = A[0, 2], A[1, 2]
    elif translation == "image":
        tx, ty = A[0, 2] / width, A[1, 2] / height
    elif translation == "none":
        tx = ty = 0.0
    else:
        raise ValueError(f"unknown translation scaling {translation!r}")
    norm = math.sqrt(A[0, 0] ** 2 + A[0, 1] ** 2 + A[1, 0] ** 2 + A[1, 1] ** 2 + tx * tx + ty * ty)
    if norm == 0.0:
        return 1.0
    ic = 1.0 - (A[0, 0] + A[1, 1]) / (math.sqrt(2.0) * norm)
    return max(ic, 0.0)  # rounding can give -1e-16 for the identity
