"""`iou`, `mif` and `mift` association cases with more than one candidate per round, thresholds hit
exactly and the combined cost pinned by its own `max_cost`. The other association tests mostly pose
one track and one detection, where the assignment never reads its costs, so wrong costs lived.
Each case here was a surviving mutant of `scripts/mutation_testing.py`."""

from __future__ import annotations

import numpy as np
import pytest

from mifkit.association_rounds import chi2_gate
from mifkit.errors import MifkitError
from mifkit.geometry import pair_iou
from mifkit.stages import AssociationInput, Candidates, Detections, SequenceInfo, TrackView
from mifkit_plugins.association import IoUAssociation, IoUParams, MifAssociation, MifParams
from mifkit_plugins.association_appearance import MiftAssociation, MiftParams

SEQ = SequenceInfo("synthetic", 25.0, 100, 640, 480)


def box(x, width=10.0):
    return [x, 0.0, x + width, 20.0]


# 1-D shifts s of a 10 x 20 box: IoU (10 - s) / (10 + s). Tracks at 0 and 3, detections at 1 and -2:
# IoU [[9/11, 8/12], [8/12, 5/15]]. Both tracks want detection 0 and both detections want track 0,
# yet the optimum gives detection 0 to track 1: cost 1/3 + 1/3 < 2/11 + 2/3.
T_COMPETE = [box(0), box(3)]
D_COMPETE = [box(1), box(-2)]
BOX = [100.0, 100.0, 140.0, 200.0]
SHIFTED = [110.0, 100.0, 150.0, 200.0]  # IoU 0.6 with BOX
FAR = [400.0, 100.0, 440.0, 200.0]  # no overlap
THIN = [100.0, 100.0, 140.0, 120.0]  # inside BOX, IoU exactly 0.2


def problem(track_boxes, det_boxes, *, scores=None, tsu=None, hits=None, md=None, ad=None, dof=4):
    t, d = len(track_boxes), len(det_boxes)
    tsu = np.ones(t, dtype=np.int64) if tsu is None else np.asarray(tsu, dtype=np.int64)
    hits = np.full(t, 10, dtype=np.int64) if hits is None else np.asarray(hits, dtype=np.int64)
    view = TrackView(np.arange(1, t + 1), hits, hits + tsu, tsu, np.ones(t, dtype=np.int64))
    dets = Detections(np.asarray(det_boxes, float).reshape(-1, 4),
                      np.full(d, 0.9) if scores is None else np.asarray(scores, float))
    return AssociationInput(5, view, np.asarray(track_boxes, float), dets, Candidates.dense(t, d),
                            None if md is None else np.asarray(md, float).reshape(-1), dof,
                            None if ad is None else np.asarray(ad, float).reshape(-1))


def pairs(stage, prob):
    m = stage.associate(prob)
    return sorted(zip(m.track_idx.tolist(), m.det_idx.tolist()))


@pytest.mark.parametrize("stage", [IoUAssociation(IoUParams(min_iou=0.2), SEQ), MifAssociation(MifParams(), SEQ),
                                   MiftAssociation(MiftParams(), SEQ)])
def test_round_one_is_the_optimal_assignment_by_one_minus_iou(stage):
    assert pairs(stage, problem(T_COMPETE, D_COMPETE)) == [(0, 1), (1, 0)]
    # IoU exactly min_iou (0.2) may match
    assert pair_iou(np.array([BOX]), np.array([THIN]))[0] == 0.2
    assert pairs(stage, problem([BOX], [THIN])) == [(0, 0)]


@pytest.mark.parametrize("stage", [IoUAssociation(IoUParams(), SEQ), MifAssociation(MifParams(), SEQ),
                                   MiftAssociation(MiftParams(), SEQ)])
def test_no_candidates_give_empty_index_arrays(stage):
    empty = problem([BOX], np.zeros((0, 4)), md=np.zeros(0))
    m = stage.associate(empty)
    assert m.track_idx.dtype == np.intp and m.det_idx.dtype == np.intp
    assert m.track_idx.shape == (0,) and m.det_idx.shape == (0,)


def test_mif_refusal_names_the_key_and_the_way_out():
    with pytest.raises(MifkitError) as info:
        MifAssociation(MifParams(), SEQ).associate(problem([BOX], [SHIFTED], md=[0.0], ad=[0.1]))
    assert info.value.key == "association.use"
    assert info.value.message == ("association 'mif' is motion-only; with an appearance stage use association "
                                  "'mift' (the paper's combined motion + appearance cost)")


@pytest.mark.parametrize("stage", [MifAssociation(MifParams(high_score=0.5), SEQ),
                                   MiftAssociation(MiftParams(high_score=0.5), SEQ)])
def test_round_two_never_rematches_a_round_one_track(stage):
    # Track 0 takes the high-score detection in round 1; the low-score one overlaps it too, but
    # only the still-free track 1 (far away) could take it in round 2.
    prob = problem([BOX, FAR], [SHIFTED, BOX], scores=[0.9, 0.2], md=np.zeros(4), ad=np.zeros(4))
    if isinstance(stage, MifAssociation):
        prob = problem([BOX, FAR], [SHIFTED, BOX], scores=[0.9, 0.2], md=np.zeros(4))
    assert pairs(stage, prob) == [(0, 0)]


GATE_95 = chi2_gate(4, 0.95)


def reconnecting(**kwargs):
    return MifAssociation(MifParams(reconnect=True, max_time_gap=10, **kwargs), SEQ)


def test_mif_reconnection_boundaries():
    st = reconnecting()
    lost = lambda **kw: problem([BOX], [FAR], md=[kw.pop("md", 2.0)], **kw)  # noqa: E731
    assert pairs(st, lost(tsu=[2])) == [(0, 0)]  # the shortest gap that counts as lost
    assert pairs(st, lost(tsu=[10])) == [(0, 0)]  # exactly max_time_gap
    assert pairs(st, lost(tsu=[11])) == []
    assert pairs(st, lost(tsu=[3], hits=[3])) == [(0, 0)]  # exactly gate_min_hits
    assert pairs(st, lost(tsu=[3], hits=[2])) == []
    assert pairs(st, lost(tsu=[3], md=GATE_95)) == [(0, 0)]  # exactly at the gate
    assert pairs(st, lost(tsu=[3], md=np.nextafter(GATE_95, np.inf))) == []


def test_mif_reconnection_leaves_round_one_detections_alone():
    # Track 0 (seen last frame) takes the detection by overlap; lost track 1 would like it by
    # Mahalanobis distance, but it is gone.
    prob = problem([BOX, FAR], [SHIFTED], tsu=[1, 3], md=[1.0, 2.0])
    assert pairs(reconnecting(), prob) == [(0, 0)]


def test_mif_reconnection_solves_by_distance_over_gate_with_limit_one():
    # Two lost tracks, two far detections; md / gate: [[0.1, 0.95], [0.95, outside]].
    # With the limit 1: (0, 0) alone (worth 0.9) beats (0, 1) + (1, 0) (worth 0.05 + 0.05).
    g = GATE_95
    far2 = [500.0, 100.0, 540.0, 200.0]
    prob = problem([BOX, [120.0, 100.0, 160.0, 200.0]], [FAR, far2], tsu=[3, 3],
                   md=[0.1 * g, 0.95 * g, 0.95 * g, 2 * g])
    assert pairs(reconnecting(), prob) == [(0, 0)]
    # With a hard component decided by the distance: (0, 1) + (1, 0) = 0.35 beats (0, 0) + (1, 1) = 0.5.
    prob = problem([BOX, [120.0, 100.0, 160.0, 200.0]], [FAR, far2], tsu=[3, 3],
                   md=[0.1 * g, 0.2 * g, 0.15 * g, 0.4 * g])
    assert pairs(reconnecting(), prob) == [(0, 1), (1, 0)]


GATE_99 = chi2_gate(4, 0.99)


def test_mift_lost_means_missed_at_least_one_frame():
    st = MiftAssociation(MiftParams(appearance_gate=2.0), SEQ)
    # seen last frame (time_since_update 1): the far detection is not allowed, even inside the gate
    assert pairs(st, problem([BOX], [FAR], tsu=[1], md=[1.0], ad=[0.0])) == []
    # missed one frame (2): lost, so the Mahalanobis gate allows it without overlap
    assert pairs(st, problem([BOX], [FAR], tsu=[2], md=[1.0], ad=[0.0])) == [(0, 0)]
    # the gate and gate_min_hits at exactly their values
    assert pairs(st, problem([BOX], [FAR], tsu=[3], md=[GATE_99], ad=[0.0])) == [(0, 0)]
    assert pairs(st, problem([BOX], [FAR], tsu=[3], hits=[3], md=[1.0], ad=[0.0])) == [(0, 0)]
    assert pairs(st, problem([BOX], [FAR], tsu=[3], hits=[2], md=[1.0], ad=[0.0])) == []


def test_mift_high_score_threshold_itself_is_high():
    st = MiftAssociation(MiftParams(high_score=0.5, appearance_gate=2.0), SEQ)
    # a lost track only meets high-score detections (round 2 is for tracks of the previous frame)
    assert pairs(st, problem([BOX], [FAR], scores=[0.5], tsu=[3], md=[1.0], ad=[0.0])) == [(0, 0)]
    assert pairs(st, problem([BOX], [FAR], scores=[0.4999], tsu=[3], md=[1.0], ad=[0.0])) == []


@pytest.mark.parametrize("motion_cost", ["iou", "mahalanobis"])
def test_mift_motion_cost_chooses_the_distance(motion_cost):
    st = MiftAssociation(MiftParams(motion_cost=motion_cost), SEQ)
    # detection 0 overlaps more (IoU 0.6 vs 1/3) but detection 1 is nearer by Mahalanobis
    other = [120.0, 100.0, 160.0, 200.0]
    prob = problem([BOX], [SHIFTED, other], md=[0.8 * GATE_99, 0.1 * GATE_99])
    assert pairs(st, prob) == ([(0, 0)] if motion_cost == "iou" else [(0, 1)])
    # beyond the gate d_m is capped at 1 (= max_cost): a track of the previous frame still matches
    # an overlapping detection
    assert pairs(st, problem([BOX], [SHIFTED], md=[1.5 * GATE_99])) == [(0, 0)]
    st = MiftAssociation(MiftParams(motion_cost=motion_cost, max_cost=0.9), SEQ)
    want = [(0, 0)] if motion_cost == "iou" else []  # 0.4 vs 1
    assert pairs(st, problem([BOX], [SHIFTED], md=[1.5 * GATE_99])) == want


# Combined cost of BOX x SHIFTED lost 2 frames (time_since_update 3) with miss_rate 0.8:
# w = 0.8 ** 2 = 0.64, d_m = 1 - 0.6, d_a = 0.25: 0.64 * 0.4 + 0.36 * 0.25 = 0.346.
COST = 0.346


@pytest.mark.parametrize("unembedded_far", [False, True])
def test_mift_combined_cost_is_pinned_by_max_cost(unembedded_far):
    # With a far detection that was not embedded (NaN distance), the stage takes its mixed branch.
    dets, md, ad = [SHIFTED], [1.0], [0.25]
    if unembedded_far:
        dets, md, ad = [SHIFTED, FAR], [1.0, 100.0], [0.25, np.nan]
    for max_cost, want in [(COST + 1e-9, [(0, 0)]), (COST - 1e-9, [])]:
        st = MiftAssociation(MiftParams(miss_rate=0.8, appearance_gate=0.3, max_cost=max_cost), SEQ)
        assert pairs(st, problem([BOX], dets, tsu=[3], md=md, ad=ad)) == want, max_cost


def test_mift_unembedded_detection_is_judged_by_motion_alone():
    st = lambda max_cost: MiftAssociation(MiftParams(miss_rate=0.8, max_cost=max_cost), SEQ)  # noqa: E731
    prob = problem([BOX], [SHIFTED, FAR], tsu=[3], md=[1.0, 100.0], ad=[np.nan, 0.1])
    assert pairs(st(0.4 + 1e-9), prob) == [(0, 0)]  # d_m = 0.4 of the unembedded one
    assert pairs(st(0.4 - 1e-9), prob) == []


def test_mift_appearance_gate_in_the_mixed_branch():
    st = MiftAssociation(MiftParams(appearance_gate=0.3), SEQ)
    # the embedded detection exactly at the gate may match
    prob = problem([BOX], [SHIFTED, FAR], tsu=[1], md=[1.0, 100.0], ad=[0.3, np.nan])
    assert pairs(st, prob) == [(0, 0)]
    # above the gate it may not, and the far unembedded one stays impossible by motion
    prob = problem([BOX], [SHIFTED, FAR], tsu=[1], md=[1.0, 100.0], ad=[0.31, np.nan])
    assert pairs(st, prob) == []


def test_mift_cost_exactly_at_max_cost_matches():
    max_cost = float(1.0 - pair_iou(np.array([BOX]), np.array([SHIFTED]))[0])
    st = MiftAssociation(MiftParams(max_cost=max_cost), SEQ)
    assert pairs(st, problem([BOX], [SHIFTED])) == [(0, 0)]


# Hard component for the limit: (0, 0) alone (cost 0) or (0, 1) + (1, 0) (costs 2/3 and 1/2);
# (1, 1) is no candidate. The pair alone wins while the limit L < 2/3 + 1/2 - 0, i.e. at
# L = 1 - min_iou (0.8 or 0.7); a limit above 1.17 would take the two.
LIMIT_TRACKS = [[0.0, 0.0, 10.0, 20.0], [0.0, 0.0, 10.0, 40.0]]
LIMIT_DETS = [[0.0, 0.0, 10.0, 20.0], [5.0, 0.0, 15.0, 20.0]]


@pytest.mark.parametrize("stage", [IoUAssociation(IoUParams(), SEQ), MifAssociation(MifParams(), SEQ)])
def test_the_limit_is_one_minus_min_iou(stage):
    prob = problem(LIMIT_TRACKS, LIMIT_DETS)
    sparse = Candidates(np.array([0, 0, 1], dtype=np.intp), np.array([0, 1, 0], dtype=np.intp), 2, 2)
    prob = AssociationInput(prob.frame, prob.tracks, prob.track_boxes, prob.detections, sparse, None, 4, None)
    assert pairs(stage, prob) == [(0, 0)]
    # and no pair below min_iou (0.3 for iou, 0.2 for mif): IoU 0.15 and 0 never match
    assert pairs(stage, problem([[0.0, 0.0, 10.0, 20.0]], [[0.0, 0.0, 10.0, 3.0]])) == []
    assert pairs(stage, problem([BOX], [FAR])) == []


def test_mif_gates_a_track_with_exactly_gate_min_hits():
    st = MifAssociation(MifParams(gate_min_hits=3), SEQ)
    assert pairs(st, problem([BOX], [SHIFTED], hits=[3], md=[50.0])) == []
    assert pairs(st, problem([BOX], [SHIFTED], hits=[2], md=[50.0])) == [(0, 0)]


def test_mift_needs_appearance_only_where_motion_cannot_decide():
    assert MiftAssociation(MiftParams(), SEQ).needs_appearance(problem([BOX], [SHIFTED])) is None
    st = MiftAssociation(MiftParams(embed_margin=0.1, high_score=0.5), SEQ)
    # one track of the previous frame for the detection: settled by motion
    assert st.needs_appearance(problem([BOX], [SHIFTED], md=[1.0])).tolist() == [False]
    # a lost track only: appearance decides
    assert st.needs_appearance(problem([BOX], [SHIFTED], tsu=[3], md=[1.0])).tolist() == [True]
    # two tracks within the margin (d_m 0.4 both) for one detection: contested
    close = [120.0, 100.0, 160.0, 200.0]
    assert st.needs_appearance(problem([BOX, close], [SHIFTED], md=[1.0, 1.0])).tolist() == [True]
    # the same two, one far behind (d_m 1 - 1/3): settled
    behind = [120.0, 100.0, 160.0, 200.0]
    assert st.needs_appearance(problem([SHIFTED, behind], [SHIFTED], md=[1.0, 1.0])).tolist() == [False]
    # one track within the margin for two detections: both contested
    assert st.needs_appearance(problem([BOX], [SHIFTED, [90.0, 100.0, 130.0, 200.0]],
                                       md=[1.0, 1.0])).tolist() == [True, True]
    # a low-score detection only meets IoU in round 2: never embedded
    assert st.needs_appearance(problem([BOX], [SHIFTED], scores=[0.2], md=[1.0])).tolist() == [False]
    # a pair above max_cost settles nothing
    st = MiftAssociation(MiftParams(embed_margin=0.1, max_cost=0.3), SEQ)
    assert st.needs_appearance(problem([BOX], [SHIFTED], md=[1.0])).tolist() == [True]
    # ... and a pair exactly at max_cost still settles its detection (associate may take it)
    at = float(1.0 - pair_iou(np.array([BOX]), np.array([SHIFTED]))[0])
    st = MiftAssociation(MiftParams(embed_margin=0.1, max_cost=at), SEQ)
    assert st.needs_appearance(problem([BOX], [SHIFTED], md=[1.0])).tolist() == [False]
