"""Built-in appearance stages: per-track feature history and the appearance distance per candidate pair.

Every stage here keeps the same per-track history (MIFT Sec. 4.1: "each trajectory can hold at most
26 historical features"), as ring-buffer columns of the track store (T tracks, K = `history` slots):

    feat    (T, K, C) float32  unit-norm appearance features
    scale   (T, K)    float32  box height in pixels when the feature was taken
    aspect  (T, K)    float32  box width / height
    vis     (T, K)    float32  visibility predicted by the ReID model (1.0 when it has no such branch)
    time    (T, K)    int64    frame index
    count   (T,)      int64    features written so far (may exceed K)

Slot `count % K` is written next, so the filled slots are always `0 .. min(count, K) - 1` and, once
the buffer is full, the oldest entry is overwritten. The stages differ only in how the history is
turned into one feature to compare with a candidate detection (cosine distance, in [0, 2]):

    avg     the mean of the history, re-normalised
    latest  the newest history entry
    fusion  the paper's adaptive fusion (Sec. 3.3, Eq. 10-11), per (track, candidate) pair: for every
            history entry k, the differences to the candidate in scale |log h_c - log h_k|, aspect
            |log a_c - log a_k|, visibility |v_c - v_k| and time t_c - t_k are min-max normalised
            over the track's filled slots (for that pair), summed with weights lambda_1..4 into d_k;
            softmax(-d) over the history gives the weights of the fused feature.

See docs/appearance.md for the choices behind these definitions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from mifkit.params import NoParams, param
from mifkit.plugins import hookimpl
from mifkit.stages import AppearanceStage, Candidates, Detections, Embeddings, Frame, TrackColumns

_EPS = 1e-6


class NoAppearance(AppearanceStage[NoParams]):
    """No appearance cue."""

    name = "none"
    active = False


# The history is a (tracks, history, feature dim) buffer: 256 slots of 512 float32 features are
# 512 KB per track, so a typo like history=1000000 is refused instead of allocating gigabytes.
MAX_HISTORY = 256


@dataclass(frozen=True)
class HistoryParams:
    history: int = param(26, "features kept per track (ring buffer; the paper keeps 26)", ge=1, le=MAX_HISTORY)


@dataclass(frozen=True)
class FusionParams(HistoryParams):
    lambda_scale: float = param(1.0, "weight of the (min-max normalised) scale difference, Eq. 10 lambda_1", ge=0.0)
    lambda_aspect: float = param(1.0, "weight of the aspect-ratio difference, Eq. 10 lambda_2", ge=0.0)
    lambda_visibility: float = param(1.0, "weight of the visibility difference, Eq. 10 lambda_3", ge=0.0)
    lambda_time: float = param(1.0, "weight of the time difference, Eq. 10 lambda_4", ge=0.0)


HistoryP = TypeVar("HistoryP", bound=HistoryParams)


# --------------------------------------------------------------------------------------------- helpers

def box_descriptors(boxes: np.ndarray, visibility: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scale (box height), aspect (w / h) and visibility (1.0 without a visibility branch) of boxes (N, 4)."""
    w = np.maximum(boxes[:, 2] - boxes[:, 0], _EPS)
    h = np.maximum(boxes[:, 3] - boxes[:, 1], _EPS)
    vis = np.ones(len(boxes), dtype=np.float32) if visibility is None else \
        np.clip(np.asarray(visibility, dtype=np.float32), 0.0, 1.0)
    return h.astype(np.float32), (w / h).astype(np.float32), vis


def filled_slots(count: np.ndarray, k: int) -> np.ndarray:
    """(N, K) bool: which ring-buffer slots hold a feature, for tracks with `count` (N,) writes."""
    return np.arange(k)[None, :] < np.minimum(count, k)[:, None]


def minmax_rows(x: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Min-max normalise each row of `x` (P, K) over its valid entries; a row without spread -> 0.

    Invalid entries come out as 0 (they are masked later anyway)."""
    lo = np.where(valid, x, np.inf).min(axis=1, keepdims=True)
    hi = np.where(valid, x, -np.inf).max(axis=1, keepdims=True)
    spread = hi - lo
    ok = np.isfinite(spread) & (spread > _EPS)
    out = (x - np.where(np.isfinite(lo), lo, 0.0)) / np.where(ok, spread, 1.0)
    return np.where(valid & ok, out, 0.0)


def masked_softmax(logits: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Softmax of each row of `logits` (P, K) over its valid entries (an all-invalid row -> zeros)."""
    z = np.where(valid, logits, -np.inf)
    top = z.max(axis=1, keepdims=True)
    e = np.where(valid, np.exp(z - np.where(np.isfinite(top), top, 0.0)), 0.0)
    total = e.sum(axis=1, keepdims=True)
    return e / np.where(total > 0, total, 1.0)


def normalise(x: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(x, axis=-1, keepdims=True)
    return x / np.maximum(n, 1e-12)


def cosine_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise 1 - cos between unit (or zero) vectors (P, C), clipped to [0, 2]."""
    return np.clip(1.0 - np.einsum("pc,pc->p", a, b), 0.0, 2.0)


# ---------------------------------------------------------------------------------------------- stages

class HistoryAppearance(AppearanceStage[HistoryP]):
    """Base of the history stages: ring-buffer columns, init and update; subclasses define `distance`."""

    Params = HistoryParams

    def init_state(self, embeddings: Embeddings, det_idx: np.ndarray, detections: Detections,
                   frame: Frame) -> TrackColumns:
        k = self.params.history
        n = len(det_idx)
        c = embeddings.features.shape[1]
        state: TrackColumns = {
            "feat": np.zeros((n, k, c), dtype=np.float32),
            "scale": np.ones((n, k), dtype=np.float32),
            "aspect": np.ones((n, k), dtype=np.float32),
            "vis": np.ones((n, k), dtype=np.float32),
            "time": np.zeros((n, k), dtype=np.int64),
            "count": np.zeros(n, dtype=np.int64),
        }
        self.update(state, np.arange(n), embeddings, det_idx, detections, frame)
        return state

    def update(self, state: TrackColumns, rows: np.ndarray, embeddings: Embeddings, det_idx: np.ndarray,
               detections: Detections, frame: Frame) -> None:
        rows = np.asarray(rows, dtype=np.intp)
        det_idx = np.asarray(det_idx, dtype=np.intp)
        feats = embeddings.features[det_idx]
        # a degenerate box (nothing inside the image) has an all-zero feature: it says nothing about
        # the track's appearance, so it is not written into the history
        real = np.einsum("nc,nc->n", feats, feats) > 0.5
        if not real.all():
            rows, det_idx, feats = rows[real], det_idx[real], feats[real]
        if len(rows) == 0:
            return
        scale, aspect, vis = box_descriptors(detections.boxes[det_idx],
                                             None if embeddings.visibility is None else embeddings.visibility[det_idx])
        slot = state["count"][rows] % self.params.history
        state["feat"][rows, slot] = feats
        state["scale"][rows, slot] = scale
        state["aspect"][rows, slot] = aspect
        state["vis"][rows, slot] = vis
        state["time"][rows, slot] = frame.index
        state["count"][rows] += 1


class AverageAppearance(HistoryAppearance[HistoryParams]):
    """Cosine distance to the mean of the track's feature history (Table 2 'ReID(avg)')."""

    name = "avg"

    def distance(self, state: TrackColumns, candidates: Candidates, embeddings: Embeddings,
                 detections: Detections, frame: Frame) -> np.ndarray:
        rows, inv = np.unique(candidates.track_idx, return_inverse=True)
        valid = filled_slots(state["count"][rows], self.params.history)
        mean = normalise(np.einsum("tk,tkc->tc", valid.astype(np.float32), state["feat"][rows]))
        return cosine_distance(mean[inv], embeddings.features[candidates.det_idx])


class LatestAppearance(HistoryAppearance[HistoryParams]):
    """Cosine distance to the newest feature of the track (Table 2 'ReID(latest)')."""

    name = "latest"

    def distance(self, state: TrackColumns, candidates: Candidates, embeddings: Embeddings,
                 detections: Detections, frame: Frame) -> np.ndarray:
        t = candidates.track_idx
        count = state["count"][t]
        newest = state["feat"][t, (count - 1) % self.params.history]
        d = cosine_distance(newest, embeddings.features[candidates.det_idx])
        return np.where(count > 0, d, 1.0)


class FusionAppearance(HistoryAppearance[FusionParams]):
    """The paper's adaptive feature fusion (scale, aspect, visibility, time) per candidate pair."""

    name = "fusion"
    Params = FusionParams

    def fusion_weights(self, state: TrackColumns, candidates: Candidates, embeddings: Embeddings,
                       detections: Detections, frame: Frame) -> tuple[np.ndarray, np.ndarray]:
        """(P, K) softmax weights over each pair's track history, and the (P, K) filled-slot mask."""
        p = self.params
        t, d = candidates.track_idx, candidates.det_idx
        valid = filled_slots(state["count"][t], p.history)
        scale, aspect, vis = box_descriptors(detections.boxes[d],
                                             None if embeddings.visibility is None else embeddings.visibility[d])
        diffs = (
            (p.lambda_scale, np.abs(np.log(scale)[:, None] - np.log(state["scale"][t]))),
            (p.lambda_aspect, np.abs(np.log(aspect)[:, None] - np.log(state["aspect"][t]))),
            (p.lambda_visibility, np.abs(vis[:, None] - state["vis"][t])),
            (p.lambda_time, (frame.index - state["time"][t]).astype(np.float32)),
        )
        total = np.zeros(valid.shape, dtype=np.float64)
        for lam, diff in diffs:
            if lam:
                total += lam * minmax_rows(diff, valid)
        return masked_softmax(-total, valid), valid

    def distance(self, state: TrackColumns, candidates: Candidates, embeddings: Embeddings,
                 detections: Detections, frame: Frame) -> np.ndarray:
        w, valid = self.fusion_weights(state, candidates, embeddings, detections, frame)
        fused = normalise(np.einsum("pk,pkc->pc", w.astype(np.float32), state["feat"][candidates.track_idx]))
        dist = cosine_distance(fused, embeddings.features[candidates.det_idx])
        return np.where(valid.any(axis=1), dist, 1.0)


@hookimpl
def register_stages():
    return [NoAppearance, AverageAppearance, LatestAppearance, FusionAppearance]
