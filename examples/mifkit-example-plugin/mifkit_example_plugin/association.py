"""`greedy` association: match candidate pairs greedily by IoU.

Greedy matching takes the pair with the highest IoU, removes its track and detection, and repeats.
It is not optimal like the Hungarian solution of the built-in `iou` stage, but it is simple,
predictable (a clearly best overlap always wins) and often as good on crowded pedestrian scenes.

The implementation is vectorised: instead of walking the sorted pairs one by one, each round
takes every pair that is the best remaining pair of both its track and its detection ("locally
dominant"). With a strict total order on the pairs (IoU, then track, then detection) every such
pair is also taken by the sequential greedy algorithm, so the result is identical; a round costs
a few numpy calls and scenes need only a handful of rounds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mifkit.geometry import pair_iou
from mifkit.params import param
from mifkit.stages import AssociationInput, AssociationStage, Matches


@dataclass(frozen=True)
class GreedyParams:
    min_iou: float = param(0.3, "pairs whose predicted box overlaps the detection less than this cannot match",
                           ge=0.0, le=1.0)
    motion_gate: float | None = param(
        None, "also forbid pairs whose motion distance exceeds this chi-square quantile (e.g. 0.95) of the "
              "motion stage's degrees of freedom; null: no gate; ignored when the motion stage has no distance",
        gt=0.0, lt=1.0)


class GreedyAssociation(AssociationStage):
    """Greedy one-to-one matching by IoU (best overlap first), optionally gated by motion distance."""

    name = "greedy"
    Params = GreedyParams

    def __init__(self, params: GreedyParams, sequence) -> None:
        super().__init__(params, sequence)
        self._gate_cache: dict[int, float] = {}

    def _gate(self, dof: int) -> float:
        if dof not in self._gate_cache:
            from scipy.stats import chi2

            self._gate_cache[dof] = float(chi2.ppf(self.params.motion_gate, dof))
        return self._gate_cache[dof]

    def associate(self, problem: AssociationInput) -> Matches:
        c = problem.candidates
        iou = pair_iou(problem.track_boxes[c.track_idx], problem.detections.boxes[c.det_idx])
        allowed = iou >= self.params.min_iou
        if self.params.motion_gate is not None and problem.motion_distance is not None:
            allowed &= problem.motion_distance <= self._gate(problem.motion_dof)
        rows, cols = greedy_match(c.track_idx[allowed], c.det_idx[allowed], iou[allowed])
        return Matches(rows, cols)


def greedy_match(track_idx: np.ndarray, det_idx: np.ndarray, score: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Greedy one-to-one matching of pairs, highest `score` first; ties by lower track, then lower det.

    Returns (tracks, dets) of the matched pairs, sorted by track.
    """
    track_idx = np.asarray(track_idx, dtype=np.intp)
    det_idx = np.asarray(det_idx, dtype=np.intp)
    if track_idx.shape[0] == 0:
        return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
    # Strict total order: position in this sort is each pair's rank (0 = best).
    order = np.lexsort((det_idx, track_idx, -np.asarray(score, dtype=np.float64)))
    t, d = track_idx[order], det_idx[order]
    out_t, out_d = [], []
    while t.shape[0]:
        # First occurrence in rank order = the best remaining pair of that track / detection.
        best_of_track = np.zeros(t.shape[0], dtype=bool)
        best_of_track[np.unique(t, return_index=True)[1]] = True
        best_of_det = np.zeros(d.shape[0], dtype=bool)
        best_of_det[np.unique(d, return_index=True)[1]] = True
        take = best_of_track & best_of_det  # never empty: the top-ranked pair is best of both
        out_t.append(t[take])
        out_d.append(d[take])
        # Drop every pair that touches a matched track or detection; the order stays sorted.
        keep = ~(np.isin(t, t[take]) | np.isin(d, d[take]))
        t, d = t[keep], d[keep]
    rows, cols = np.concatenate(out_t), np.concatenate(out_d)
    by_track = np.argsort(rows, kind="stable")
    return rows[by_track], cols[by_track]
