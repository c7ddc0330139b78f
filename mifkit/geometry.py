"""Vectorised box geometry shared by stages (boxes are x1, y1, x2, y2 float64)."""

from __future__ import annotations

import math

import numpy as np


def pair_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of row i of `a` with row i of `b` (both (P, 4)): the sparse, per-candidate form.

    Written with few, in-place numpy calls (no np.clip, a masked divide only when a union is empty):
    it runs on every frame's candidate pairs."""
    iw = np.minimum(a[:, 2], b[:, 2]) - np.maximum(a[:, 0], b[:, 0])
    ih = np.minimum(a[:, 3], b[:, 3]) - np.maximum(a[:, 1], b[:, 1])
    np.maximum(iw, 0.0, out=iw)
    np.maximum(ih, 0.0, out=ih)
    inter = iw * ih
    union = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    union += (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union -= inter
    ok = union > 0
    if ok.all():
        return inter / union
    return np.divide(inter, union, out=np.zeros_like(inter), where=ok)


def _intersections(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    iw = np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0])
    ih = np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1])
    return np.clip(iw, 0.0, None) * np.clip(ih, 0.0, None)


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dense (len(a), len(b)) IoU matrix."""
    inter = _intersections(a, b)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def cover_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dense (len(a), len(b)) share of each box of `a`'s area inside each box of `b` (0 for an empty box):
    a small box inside a large one has a low IoU but a cover near 1."""
    inter = _intersections(a, b)
    area_a = ((a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1]))[:, None]
    return np.divide(inter, area_a, out=np.zeros_like(inter), where=area_a > 0)


def nms(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Greedy non-maximum suppression; returns kept indices in input order (deterministic ties)."""
    if len(boxes) == 0:
        return np.zeros(0, dtype=np.intp)
    order = np.lexsort((np.arange(len(scores)), -scores))
    iou = iou_matrix(boxes[order], boxes[order])
    suppressed = np.zeros(len(order), dtype=bool)
    for i in range(len(order)):
        if suppressed[i]:
            continue
        suppressed[i + 1:] |= iou[i, i + 1:] > iou_threshold
    return np.sort(order[~suppressed])


def warp_boxes(boxes: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Move (N, 4) x1, y1, x2, y2 boxes by the camera warp `A` (2x3, previous -> current frame).

    The box centre is warped exactly; width and height are multiplied by the stretch of the image x
    and y axes (the column norms of ``A[:, :2]``, i.e. the zoom of a similarity). The box stays
    axis-aligned and keeps its aspect ratio under a similarity: a pedestrian stays upright when the
    camera rolls slightly, where warping the two corners (as Tracktor does) would shrink or grow it
    with the rotation and the hull of four warped corners would inflate it. The Kalman stages' state
    warp (`mifkit_plugins.motion.warp.state_warp`) uses the same convention."""
    boxes = np.asarray(boxes, dtype=np.float64)
    if boxes.ndim != 2 or boxes.shape[1] != 4:
        raise ValueError(f"boxes must have shape (N, 4), got {boxes.shape}")
    A = np.asarray(A, dtype=np.float64)
    if A.shape != (2, 3):
        raise ValueError(f"A must have shape (2, 3), got {A.shape}")
    L = A[:, :2]
    stretch = (math.hypot(L[0, 0], L[1, 0]), math.hypot(L[0, 1], L[1, 1]))  # of the x and y axes
    centre = 0.5 * (boxes[:, 0:2] + boxes[:, 2:4])
    half = 0.5 * (boxes[:, 2:4] - boxes[:, 0:2]) * stretch
    centre = centre @ L.T + A[:, 2]
    out = np.empty_like(boxes)
    out[:, 0:2] = centre - half
    out[:, 2:4] = centre + half
    return out
