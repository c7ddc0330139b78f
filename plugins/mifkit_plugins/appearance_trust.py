"""How far the appearance distance of a (track, detection) pair can be trusted: the fail-safe
extension of MIFT's combined cost (docs/paper.md, "Extensions").

Eq. 13 weighs appearance by time alone (1 - w, w = miss_rate ** time_gap). A ReID embedding is worth
little when the crop is a few pixels tall, when another person covers part of it, when the track's
own feature history is spread over several looks (it may already hold someone else), or when two
candidates are about equally close in appearance. Each of these signals gives a factor in [0, 1];
their product r scales the appearance weight to (1 - w) r and widens the appearance gate to
appearance_gate / r. r = 0 leaves exactly the motion-only pair of `mift_mi.yaml`: no appearance term, no gate.

Every function works on whole arrays of pairs, detections or tracks (no loop over objects).
"""

from __future__ import annotations

import numpy as np

from mifkit.association_rounds import group_gaps
from mifkit.stages import TrackColumns


def ramp(x: np.ndarray, zero_at: float, full_at: float) -> np.ndarray:
    """0 at or below `zero_at`, 1 at or above `full_at`, linear in between (zero_at < full_at)."""
    return np.clip((x - zero_at) / (full_at - zero_at), 0.0, 1.0)


def height_factor(det_heights: np.ndarray, min_height: float) -> np.ndarray:
    """(D,) trust in a crop of this height: 0 up to `min_height` pixels, full from twice that.

    OSNet and the paper's model read 256 x 128 inputs: a 30 px person is upsampled 8x and its
    embedding mostly encodes blur and background."""
    return ramp(det_heights, min_height, 2.0 * min_height)


def coverage(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(A, B) fraction of each box of `a` covered by each box of `b` (intersection / area of a)."""
    iw = np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0])
    ih = np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1])
    inter = np.maximum(iw, 0.0) * np.maximum(ih, 0.0)
    area = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    return np.divide(inter, area[:, None], out=np.zeros_like(inter), where=area[:, None] > 0)


def pair_visibility(det_boxes: np.ndarray, track_boxes: np.ndarray, occluder_tracks: np.ndarray,
                    t_idx: np.ndarray, d_idx: np.ndarray) -> np.ndarray:
    """(P,) visible fraction of each pair's detection crop: 1 - the largest share of it covered by
    another detection, or by the predicted box of another track in `occluder_tracks` (bool (T,):
    tracks whose prediction is recent enough to say where a person stands). The pair's own track
    is not an occluder of its own detection."""
    n_d = len(det_boxes)
    by_dets = coverage(det_boxes, det_boxes)
    by_dets[np.arange(n_d), np.arange(n_d)] = 0.0
    covered = by_dets.max(axis=1)[d_idx] if n_d > 1 else np.zeros(len(d_idx))
    if occluder_tracks.any():
        by_tracks = coverage(det_boxes, track_boxes)  # (D, T)
        by_tracks[:, ~occluder_tracks] = 0.0
        # the largest cover by a track other than the pair's own: the best, or the second best
        # where the best is the pair's track
        n_t = by_tracks.shape[1]
        if n_t > 1:
            top2 = np.argpartition(-by_tracks, 1, axis=1)[:, :2]
            first = np.take_along_axis(by_tracks, top2, axis=1)
            swap = first[:, 1] > first[:, 0]
            best_t = np.where(swap, top2[:, 1], top2[:, 0])
            best_v = np.where(swap, first[:, 1], first[:, 0])
            second_v = np.where(swap, first[:, 0], first[:, 1])
            other = np.where(best_t[d_idx] == t_idx, second_v[d_idx], best_v[d_idx])
        else:
            other = np.where(t_idx == 0, 0.0, by_tracks[d_idx, 0])
        covered = np.maximum(covered, other)
    return 1.0 - covered


def visibility_factor(visibility: np.ndarray, min_visibility: float) -> np.ndarray:
    """(P,) 0 at or below `min_visibility`, full from halfway between it and a fully visible crop."""
    return ramp(visibility, min_visibility, 0.5 * (1.0 + min_visibility))


def group_margin(group: np.ndarray, dist: np.ndarray, eligible: np.ndarray) -> np.ndarray:
    """(P,) for each pair, second-best minus best `dist` among the eligible pairs of its group (the
    same detection, or the same track); inf where the group has fewer than two eligible pairs."""
    out = np.full(len(group), np.inf)
    sel = eligible.nonzero()[0]
    if len(sel) < 2:
        return out
    _, gap = group_gaps(group[sel], dist[sel])
    # every pair of the group (eligible or not) gets its group's margin
    per_group = np.full(int(group.max()) + 1, np.inf)
    per_group[group[sel]] = gap
    return per_group[group]


def margin_factor(margin: np.ndarray, full_margin: float) -> np.ndarray:
    """(P,) 0 when the two closest candidates are equally close in appearance, full from `full_margin`."""
    return np.clip(margin / full_margin, 0.0, 1.0)


def history_spread(columns: TrackColumns, rows: np.ndarray) -> np.ndarray | None:
    """(len(rows),) 1 - |mean of the track's unit features| over its filled history slots: 0 when
    every stored look is the same, larger as the looks disagree. None when the appearance stage
    keeps no feature history (`feat` and `count` columns)."""
    if "feat" not in columns or "count" not in columns:
        return None
    feat = columns["feat"][rows]
    k = feat.shape[1]
    filled = np.arange(k)[None, :] < np.minimum(columns["count"][rows], k)[:, None]
    n = filled.sum(axis=1)
    mean = np.einsum("tk,tkc->tc", filled.astype(np.float32), feat) / np.maximum(n, 1)[:, None]
    spread = 1.0 - np.linalg.norm(mean, axis=1)
    return np.where(n > 0, np.clip(spread, 0.0, 1.0), 1.0)


def spread_factor(spread: np.ndarray, max_spread: float) -> np.ndarray:
    """(T,) full trust up to half `max_spread`, none from `max_spread` on."""
    return 1.0 - ramp(spread, 0.5 * max_spread, max_spread)
