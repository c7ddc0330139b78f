"""Built-in association stages: combine per-pair distances, solve the assignment over candidates.

`iou`: SORT's single IoU assignment. `mif`: the paper's Section 3.4 association, in rounds over the
candidate graph only (`mifkit.assignment.solve_checked` on the pairs each round allows):

1. high-score detections x all tracks: cost 1 - IoU of the predicted box, with pairs outside the
   chi-square gate of the Mahalanobis distance d_m (innovation covariance S of the filter, dof =
   `AssociationInput.motion_dof`) removed for tracks old enough for S to mean something
   (`gate_min_hits`).
2. (ByteTrack's second round, `mifkit.association_rounds.low_score_round`, shared with `mift`)
   low-score detections x the tracks of round 1 left unmatched that were matched in the previous
   frame: 1 - IoU, stricter `low_min_iou`.
3. reconnection: remaining high-score detections x remaining lost tracks (time gap 2 .. max_time_gap):
   cost d_m' = d_m / chi2_gate inside the gate (no overlap needed: a track lost for a while has drifted
   off its detection, which is where S, grown by the fading memory, is the better judge).
Motion stages without a distance (ecc, ego) use IoU in every round and skip round 3.

`mif` is the motion-only association. With an appearance stage, the paper's combined cost
d = w d_m + (1 - w) d_a lives in one place, the `mift` stage (association_appearance.py); `mif`
refuses appearance distances rather than ignoring them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mifkit.assignment import solve_checked, solve_sparse
from mifkit.association_rounds import chi2_gate, low_score_round
from mifkit.errors import MifkitError
from mifkit.geometry import pair_iou
from mifkit.params import param
from mifkit.plugins import hookimpl
from mifkit.stages import AssociationInput, AssociationStage, Matches

_EMPTY = np.zeros(0, dtype=np.intp)


@dataclass(frozen=True)
class IoUParams:
    min_iou: float = param(0.3, "pairs whose predicted box overlaps the detection less than this cannot match",
                           ge=0.0, le=1.0)


class IoUAssociation(AssociationStage[IoUParams]):
    """SORT-style: cost 1 - IoU between predicted track boxes and detections, one optimal assignment."""

    name = "iou"
    Params = IoUParams

    def associate(self, problem: AssociationInput) -> Matches:
        c = problem.candidates
        iou = pair_iou(problem.track_boxes[c.track_idx], problem.detections.boxes[c.det_idx])
        rows, cols = solve_sparse(c.n_tracks, c.n_dets, c.track_idx, c.det_idx, 1.0 - iou,
                                  1.0 - self.params.min_iou)
        return Matches(rows, cols)


@dataclass(frozen=True)
class MifParams:
    high_score: float = param(0.5, "detections whose normalised score is at least this take part in round 1; "
                                   "the others only in round 2")
    min_iou: float = param(0.2, "round 1: least IoU of a pair", ge=0.0, le=1.0)
    gate_probability: float = param(0.95, "chi-square gate on the Mahalanobis distance: keep this fraction of "
                                          "true matches (0.95 -> 9.49 for 4 dof)", gt=0.0, lt=1.0)
    gate_min_hits: int = param(3, "tracks with fewer matches are not Mahalanobis-gated (their S is still the "
                                  "initial guess)", ge=0)
    use_gate: bool = param(True, "apply the Mahalanobis gate in round 1 (when the motion stage has a distance)")
    second_round: bool = param(True, "round 2: low-score detections for tracks matched in the previous frame")
    low_min_iou: float = param(0.5, "round 2: least IoU of a pair", ge=0.0, le=1.0)
    reconnect: bool = param(False, "round 3: Mahalanobis-gated reconnection of lost tracks (it cost "
                                   "0.4 HOTA with pipelines/mi.yaml on MOT17 train: see docs/motion.md)")
    max_time_gap: int = param(10, "round 3: lost tracks up to this many frames since their last match "
                                  "(the paper's time gap for camera-motion scenes)", ge=1)


class MifAssociation(AssociationStage[MifParams]):
    """Motion-only rounds: IoU with a Mahalanobis chi-square gate, low-score round, optional reconnection."""

    name = "mif"
    Params = MifParams

    def associate(self, problem: AssociationInput) -> Matches:
        p = self.params
        c = problem.candidates
        if problem.appearance_distance is not None:
            raise MifkitError("association 'mif' is motion-only; with an appearance stage use association "
                              "'mift' (the paper's combined motion + appearance cost)", key="association.use")
        if len(c) == 0:
            return Matches(_EMPTY, _EMPTY)
        t_idx, d_idx = c.track_idx, c.det_idx
        scores = problem.detections.scores
        high_det = scores >= p.high_score
        pair_high = high_det[d_idx]
        md = problem.motion_distance
        gate = chi2_gate(problem.motion_dof, p.gate_probability)
        iou = pair_iou(problem.track_boxes[t_idx], problem.detections.boxes[d_idx])

        # round 1
        cost = 1.0 - iou
        allowed = pair_high & (iou >= p.min_iou)
        if md is not None and p.use_gate:
            allowed &= (md <= gate) | (problem.tracks.hits[t_idx] < p.gate_min_hits)
        max_cost = 1.0 - p.min_iou
        sel = allowed.nonzero()[0]
        rows, cols = solve_checked(t_idx[sel], d_idx[sel], cost[sel], max_cost)
        out_rows, out_cols = [rows], [cols]
        if len(rows) == c.n_tracks:  # every track matched: nothing left for rounds 2 and 3
            return Matches(rows, cols)
        free_t = np.ones(c.n_tracks, dtype=bool)
        free_t[rows] = False
        reconnect = p.reconnect and md is not None

        # round 2: low-score detections, tracks matched in the previous frame
        if p.second_round and not high_det.all():
            rows2, cols2 = low_score_round(problem, iou, pair_high, free_t, p.low_min_iou)
            if len(rows2):
                out_rows.append(rows2)
                out_cols.append(cols2)
                free_t[rows2] = False

        # round 3: reconnection of lost tracks by the Mahalanobis distance
        if reconnect and md is not None:
            free_d = np.ones(c.n_dets, dtype=bool)
            free_d[np.concatenate(out_cols)] = False
            gap = problem.tracks.time_since_update
            lost = free_t & (gap >= 2) & (gap <= p.max_time_gap) & (problem.tracks.hits >= p.gate_min_hits)
            if lost.any():
                allowed = pair_high & lost[t_idx] & free_d[d_idx] & (md <= gate)
                sel = allowed.nonzero()[0]
                if len(sel):
                    rows, cols = solve_checked(t_idx[sel], d_idx[sel], md[sel] / gate, 1.0)
                    out_rows.append(rows)
                    out_cols.append(cols)

        if len(out_rows) == 1:
            return Matches(out_rows[0], out_cols[0])
        return Matches(np.concatenate(out_rows), np.concatenate(out_cols))


@hookimpl
def register_stages():
    return [IoUAssociation, MifAssociation]
