"""Association stage `mift`: the paper's combined motion + appearance cost (Sec. 3.4, Eq. 13).

    w = miss_rate ** time_gap          time_gap = frames the track has been lost (0: matched last frame)
    d = w d_m + (1 - w) d_a            d_a = the appearance stage's cosine distance (fused history)

`time_gap` follows Algorithm 1: the lost length L_k is reset to 0 when a track is assigned and grows
by one per missed frame, so a track matched in the previous frame is judged by motion alone and the
appearance term takes over the longer the track has been lost (its predicted position drifts).

d_m is either 1 - IoU of the predicted box (`motion_cost: iou`, on the same [0, 1] scale as a cosine
distance) or the squared Mahalanobis distance divided by its chi-square gate (`mahalanobis`, also
1 at the gate). Pairs are impossible when outside the appearance gate, the Mahalanobis gate (tracks
with at least `gate_min_hits` matches) or, for tracks matched in the previous frame, below
`min_iou`; the assignment is solved over the candidate graph with `max_cost` as the limit. A second
round (ByteTrack's, `mifkit.association_rounds.low_score_round`, shared with `mif`) gives low-score
detections to the still-unmatched tracks of the previous frame by IoU alone. Without an appearance
distance the stage is the same rounds with w = 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from mifkit.assignment import solve_sparse
from mifkit.association_rounds import chi2_gate, close_rivals, low_score_round
from mifkit.geometry import pair_iou
from mifkit.params import param
from mifkit.plugins import hookimpl
from mifkit.stages import AssociationInput, AssociationStage, Matches, SequenceInfo

from . import appearance_trust as trust_lib

_EMPTY = np.zeros(0, dtype=np.intp)


@dataclass(frozen=True)
class MiftParams:
    motion_cost: Literal["iou", "mahalanobis"] = param(
        "iou", "d_m of the combined cost: 1 - IoU of the predicted box, or squared Mahalanobis / chi2 gate")
    miss_rate: float = param(0.9, "w = miss_rate ** time_gap: the weight of motion for a track lost time_gap "
                                  "frames (1 = motion only)", gt=0.0, le=1.0)
    appearance_gate: float = param(0.3, "pairs with a cosine appearance distance above this cannot match",
                                   ge=0.0, le=2.0)
    min_iou: float = param(0.2, "tracks matched in the previous frame: least IoU of a pair", ge=0.0, le=1.0)
    gate_probability: float = param(0.99, "chi-square gate on the Mahalanobis distance (fraction of true "
                                          "matches kept)", gt=0.0, lt=1.0)
    gate_min_hits: int = param(3, "tracks with fewer matches are not Mahalanobis-gated", ge=0)
    max_cost: float = param(1.0, "pairs whose combined cost exceeds this cannot match", gt=0.0)
    high_score: float | None = param(None, "round 1 takes detections scoring at least this (null: all)")
    low_min_iou: float = param(0.5, "round 2 (low-score detections, tracks of the previous frame): least IoU",
                               ge=0.0, le=1.0)
    embed_margin: float | None = param(
        None, "ReID only where it decides: a high-score detection whose candidates among the tracks of the "
              "previous frame are one, or a best ahead of the second (and of its track's second) by more than "
              "this d_m, is matched by motion alone and not embedded. null: embed every detection", ge=0.0)
    # Appearance that fails safe (an extension, docs/paper.md): each set signal gives a factor in
    # [0, 1]. The product r of the height, visibility, spread and motion-settled factors
    # scales the pair's appearance weight to (1 - w) r m and widens its appearance gate to
    # appearance_gate / r, so r = 0 is the motion-only pair of mift_mi.yaml; the margin factor m
    # (is appearance decisive between the candidates) scales the weight only.
    # All null (the default): Eq. 13 as in the paper, byte-identical to the stage without them.
    trust_min_height: float | None = param(
        None, "appearance trust: a detection crop at most this tall (pixels) gets no appearance term, "
              "full weight from twice this height. null: off", gt=0.0)
    trust_min_visibility: float | None = param(
        None, "appearance trust: visible fraction of the crop (1 - largest share covered by another "
              "detection or another recent track's predicted box) at which the appearance term is 0; full "
              "from halfway to 1. null: off", ge=0.0, lt=1.0)
    trust_full_margin: float | None = param(
        None, "appearance trust: second-best minus best appearance distance among a detection's (and "
              "a track's) candidates giving the appearance term full weight; a tie gives 0 (the gate "
              "stays). null: off", gt=0.0)
    trust_motion_margin: float | None = param(
        None, "appearance trust: a detection motion settles (one candidate among the tracks of the previous "
              "frame, or a best ahead of the second by more than this d_m, both ways) is matched by motion "
              "alone, as embed_margin does but with every crop embedded. null: off", ge=0.0)
    trust_max_spread: float | None = param(
        None, "appearance trust: track history spread (1 - norm of the mean unit feature) at which the "
              "appearance term is 0; full weight up to half this. null: off", gt=0.0, le=1.0)


class MiftAssociation(AssociationStage[MiftParams]):
    """MIFT Eq. 13: d = w d_m + (1 - w) d_a with w = miss_rate ** time_gap, gated, over the candidate graph."""

    name = "mift"
    Params = MiftParams

    def __init__(self, params: MiftParams, sequence: SequenceInfo) -> None:
        super().__init__(params, sequence)
        self._trusts_by_pair = any(v is not None for v in (
            params.trust_min_height, params.trust_min_visibility, params.trust_full_margin, params.trust_max_spread,
            params.trust_motion_margin))

    def trust(self, problem: AssociationInput, eligible: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per pair, in [0, 1]: the trust r in its embedding (the product of the height, visibility,
        history-spread and motion-settled factors that are set) and how decisive appearance is between its
        candidates (the margin factor; 1 when unset). The appearance weight is (1 - w) r m, the gate
        appearance_gate / r. `eligible`: pairs motion allows whose distance is known, the ones the
        margin is taken over (mifkit_plugins.appearance_trust)."""
        p = self.params
        c = problem.candidates
        t_idx, d_idx = c.track_idx, c.det_idx
        trust = np.ones(len(c))
        boxes = problem.detections.boxes
        if p.trust_min_height is not None:
            trust *= trust_lib.height_factor(boxes[:, 3] - boxes[:, 1], p.trust_min_height)[d_idx]
        if p.trust_min_visibility is not None:
            recent = problem.tracks.time_since_update <= 1
            vis = trust_lib.pair_visibility(boxes, problem.track_boxes, recent, t_idx, d_idx)
            trust *= trust_lib.visibility_factor(vis, p.trust_min_visibility)
        if p.trust_full_margin is not None:
            d_a = problem.appearance_distance
            assert d_a is not None
            margin = np.minimum(trust_lib.group_margin(d_idx, d_a, eligible),
                                trust_lib.group_margin(t_idx, d_a, eligible))
            decisive = trust_lib.margin_factor(margin, p.trust_full_margin)
        else:
            decisive = np.ones(len(c))
        if p.trust_motion_margin is not None:
            _, d_m, tracked, _, _, allowed = self._motion_terms(problem)
            trust *= ~self._settled(problem, d_m, tracked, allowed, p.trust_motion_margin)[d_idx]
        if p.trust_max_spread is not None and problem.tracks.appearance is not None:
            rows, inv = np.unique(t_idx, return_inverse=True)
            spread = trust_lib.history_spread(problem.tracks.appearance, rows)
            if spread is not None:
                trust *= trust_lib.spread_factor(spread, p.trust_max_spread)[inv]
        return trust, decisive

    def weights(self, problem: AssociationInput) -> np.ndarray:
        """(P,) motion weight w of each candidate pair."""
        gap = problem.tracks.time_since_update[problem.candidates.track_idx] - 1
        return np.power(self.params.miss_rate, np.maximum(gap, 0).astype(np.float64))

    def _motion_terms(self, problem: AssociationInput):
        """Per candidate pair: IoU, d_m, tracked (matched in the previous frame), is the detection
        high-score (and per detection), and where motion allows a match."""
        p = self.params
        c = problem.candidates
        t_idx, d_idx = c.track_idx, c.det_idx
        iou = pair_iou(problem.track_boxes[t_idx], problem.detections.boxes[d_idx])
        md = problem.motion_distance
        tracked = problem.tracks.time_since_update[t_idx] <= 1
        high_det = np.ones(c.n_dets, dtype=bool) if p.high_score is None else \
            problem.detections.scores >= p.high_score
        pair_high = high_det[d_idx]

        # where a pair may match: overlapping the predicted box, or, for a lost track, anywhere inside
        # the Mahalanobis gate (its covariance has grown with every missed frame)
        near = iou >= p.min_iou
        if md is not None:
            gate = chi2_gate(problem.motion_dof, p.gate_probability)
            near |= ~tracked & (md <= gate) & (problem.tracks.hits[t_idx] >= p.gate_min_hits)
        allowed = pair_high & near
        if p.motion_cost == "mahalanobis" and md is not None:
            d_m = np.minimum(md / gate, 1.0)
        else:
            d_m = 1.0 - iou
        return iou, d_m, tracked, high_det, pair_high, allowed

    def needs_appearance(self, problem: AssociationInput) -> np.ndarray | None:
        p = self.params
        if p.embed_margin is None:
            return None
        _, d_m, tracked, high_det, _, allowed = self._motion_terms(problem)
        return high_det & ~self._settled(problem, d_m, tracked, allowed, p.embed_margin)

    def _settled(self, problem: AssociationInput, d_m: np.ndarray, tracked: np.ndarray, allowed: np.ndarray,
                 margin: float) -> np.ndarray:
        """(D,) detections motion settles: pairs with the tracks matched in the previous frame are
        decided by motion alone (w = 1), appearance only gates them; a detection settled there (one
        such track, or a best ahead of the second, and of its track's second, by more than `margin`
        in d_m) needs no appearance. The rest (lost-track and new candidates, contested ones) do."""
        c = problem.candidates
        sel = (allowed & tracked & (d_m <= self.params.max_cost)).nonzero()[0]
        t, d, cost = c.track_idx[sel], c.det_idx[sel], d_m[sel]
        settled = np.zeros(c.n_dets, dtype=bool)
        settled[d] = True
        settled[d[close_rivals(d, cost, margin)]] = False  # two tracks close for one detection
        settled[d[close_rivals(t, cost, margin)]] = False  # two detections close for one track
        return settled

    def associate(self, problem: AssociationInput) -> Matches:
        p = self.params
        c = problem.candidates
        if len(c) == 0:
            return Matches(_EMPTY, _EMPTY)
        t_idx, d_idx = c.track_idx, c.det_idx
        iou, d_m, tracked, high_det, pair_high, allowed = self._motion_terms(problem)
        if problem.appearance_distance is not None and self._trusts_by_pair:
            d_a = problem.appearance_distance
            known = ~np.isnan(d_a)
            trust, decisive = self.trust(problem, allowed & known)
            a = (1.0 - self.weights(problem)) * trust * decisive  # weight of the appearance term
            d_a0 = np.where(known, d_a, 0.0)
            cost = np.where(known, (1.0 - a) * d_m + a * d_a0, d_m)
            # the gate widens with the trust in the embedding: appearance_gate / r (r = 0: no gate); a
            # tie between candidates says nothing against the gate's "not the same person"
            allowed &= ~known | (d_a0 * trust <= p.appearance_gate)
        elif problem.appearance_distance is not None:
            d_a = problem.appearance_distance
            w = self.weights(problem)
            known = ~np.isnan(d_a)
            if known.all():
                cost = w * d_m + (1.0 - w) * d_a
                allowed &= d_a <= p.appearance_gate
            else:  # detections not embedded (unambiguous by motion): motion alone
                cost = np.where(known, w * d_m + (1.0 - w) * d_a, d_m)  # NaN rows are not taken
                allowed &= ~known | (d_a <= p.appearance_gate)
        else:
            cost = d_m
        allowed &= cost <= p.max_cost
        sel = np.flatnonzero(allowed)
        rows, cols = solve_sparse(c.n_tracks, c.n_dets, t_idx[sel], d_idx[sel], cost[sel], p.max_cost)
        if p.high_score is None or high_det.all():
            return Matches(rows, cols)

        free_t = np.ones(c.n_tracks, dtype=bool)
        free_t[rows] = False
        r2, c2 = low_score_round(problem, iou, pair_high, free_t, p.low_min_iou)
        if len(r2) == 0:
            return Matches(rows, cols)
        return Matches(np.concatenate([rows, r2]), np.concatenate([cols, c2]))


@hookimpl
def register_stages():
    return [MiftAssociation]
