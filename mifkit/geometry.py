"""Vectorised box geometry shared by stages (boxes are x1, y1, x2, y2 float64)."""

from __future__ import annotations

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


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dense (len(a), len(b)) IoU matrix."""
    iw = np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0])
    ih = np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1])
    inter = np.clip(iw, 0.0, None) * np.clip(ih, 0.0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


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
