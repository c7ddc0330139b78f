"""Association pieces shared by several association stages (`mif` and `mift`).

The chi-square gate on a squared Mahalanobis distance, and ByteTrack's second round (low-score
detections for the tracks matched in the previous frame that the first round left free). Both
stages call these, so the two trackers cannot drift apart on what the round means or which solver
it uses.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.special import chdtri  # imported here, not in the frame loop (scipy.stats takes seconds)

from mifkit.assignment import solve_checked
from mifkit.stages import AssociationInput

__all__ = ["chi2_gate", "low_score_round"]

_EMPTY = np.zeros(0, dtype=np.intp)


@lru_cache(maxsize=None)
def chi2_gate(dof: int, probability: float) -> float:
    """Inverse chi-square CDF: the squared-Mahalanobis threshold that keeps `probability` of true matches."""
    return float(chdtri(dof, 1.0 - probability))


def low_score_round(problem: AssociationInput, iou: np.ndarray, pair_high: np.ndarray, free_tracks: np.ndarray,
                    min_iou: float) -> tuple[np.ndarray, np.ndarray]:
    """ByteTrack's second round: low-score detections x still-free tracks matched in the previous frame.

    `iou` and `pair_high` (is the pair's detection high-score) are per candidate pair, `free_tracks`
    (T,) marks the tracks earlier rounds left unmatched. Cost 1 - IoU, pairs below `min_iou` are
    impossible. Returns matched (track rows, detection indices), sorted by track."""
    c = problem.candidates
    t_idx = c.track_idx
    # time_since_update counts from the previous frame: 1 = matched there (after this frame's predict)
    recent = free_tracks & (problem.tracks.time_since_update <= 1)
    allowed = ~pair_high & (iou >= min_iou) & recent[t_idx]
    sel = allowed.nonzero()[0]
    if len(sel) == 0:
        return _EMPTY, _EMPTY
    # candidate pairs: distinct and sorted; 1 - iou <= 1 - min_iou follows from iou >= min_iou
    return solve_checked(t_idx[sel], c.det_idx[sel], 1.0 - iou[sel], 1.0 - min_iou)


def group_gaps(group: np.ndarray, cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pair: the cheapest cost of its group (the pairs of one detection, or of one track) and the
    gap from it to the group's second cheapest (inf for a group of one pair)."""
    order = np.lexsort((cost, group))
    g, c = group[order], cost[order]
    first = np.ones(len(g), dtype=bool)
    first[1:] = g[1:] != g[:-1]
    starts = first.nonzero()[0]
    ends = np.append(starts[1:], len(g))
    gap = np.full(len(starts), np.inf)
    two = ends - starts >= 2
    gap[two] = c[starts[two] + 1] - c[starts[two]]
    which = np.cumsum(first) - 1
    best, pair_gap = np.empty(len(g)), np.empty(len(g))
    best[order] = c[starts][which]
    pair_gap[order] = gap[which]
    return best, pair_gap


def close_rivals(group: np.ndarray, cost: np.ndarray, margin: float) -> np.ndarray:
    """(P,) bool: pairs whose group (a detection, or a track) has two or more pairs and whose cost is
    within `margin` of the group's cheapest, when the group's second cheapest is within `margin` too.
    Those are the pairs that motion alone cannot tell apart."""
    if len(group) < 2:
        return np.zeros(len(group), dtype=bool)
    best, gap = group_gaps(group, cost)
    return (gap < margin) & (cost - best < margin)
