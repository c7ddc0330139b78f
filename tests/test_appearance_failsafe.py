"""Appearance that fails safe (issue 11, item 4): the `trust_*` parameters of the `mift` stage.

Hand-checked cases of each trust factor, of the combined cost they give, and that the stage with
every `trust_*` null is the paper's Eq. 13 (byte-identical tracking output)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mifkit.stages import AssociationInput, Candidates, Detections, SequenceInfo, TrackView
from mifkit_plugins import appearance_trust as tl
from mifkit_plugins.association_appearance import MiftAssociation, MiftParams

SEQ = SequenceInfo("synthetic", 25.0, 100, 640, 480)


def problem(track_boxes, det_boxes, *, tsu, appearance, motion=None, columns=None):
    t, d = len(track_boxes), len(det_boxes)
    tsu = np.asarray(tsu, dtype=np.int64)
    hits = np.full(t, 10, dtype=np.int64)
    view = TrackView(np.arange(1, t + 1), hits, hits + tsu, tsu, np.ones(t, dtype=np.int64), columns)
    dets = Detections(np.asarray(det_boxes, float), np.ones(d))
    md = None if motion is None else np.asarray(motion, float).reshape(-1)
    return AssociationInput(5, view, np.asarray(track_boxes, float), dets, Candidates.dense(t, d), md, 4,
                            np.asarray(appearance, float).reshape(-1))


def matches(stage, prob):
    m = stage.associate(prob)
    return sorted(zip(m.track_idx.tolist(), m.det_idx.tolist()))


TALL = [100, 100, 140, 200]  # 100 px tall
TINY = [100, 100, 108, 120]  # 20 px tall
FAR_TALL = [400, 100, 440, 200]


# ------------------------------------------------------------------------------------------ factors

def test_height_factor_ramps_from_min_to_twice_min():
    np.testing.assert_allclose(tl.height_factor(np.array([10.0, 40.0, 60.0, 80.0, 200.0]), 40.0),
                               [0.0, 0.0, 0.5, 1.0, 1.0])


def test_coverage_is_the_share_of_the_first_box():
    a = np.array([[0.0, 0.0, 10.0, 10.0]])
    b = np.array([[5.0, 0.0, 15.0, 10.0], [0.0, 0.0, 20.0, 20.0], [50.0, 50.0, 60.0, 60.0]])
    np.testing.assert_allclose(tl.coverage(a, b), [[0.5, 1.0, 0.0]])
    np.testing.assert_allclose(tl.coverage(b[:1], a), [[0.5]])


def test_pair_visibility_ignores_the_pairs_own_track_and_stale_tracks():
    dets = np.array([[0.0, 0.0, 10.0, 10.0], [100.0, 0.0, 110.0, 10.0]])
    # track 0 sits on det 0, track 1 covers the left 30 % of det 0, track 2 (stale) covers all of det 1
    tracks = np.array([[0.0, 0.0, 10.0, 10.0], [-5.0, 0.0, 3.0, 10.0], [100.0, 0.0, 110.0, 10.0]])
    recent = np.array([True, True, False])
    t_idx = np.array([0, 1, 2, 0, 1, 2])
    d_idx = np.array([0, 0, 0, 1, 1, 1])
    vis = tl.pair_visibility(dets, tracks, recent, t_idx, d_idx)
    # det 0: for track 0 the other cover is track 1 (0.3); for track 1 and 2 it is track 0 (1.0)
    np.testing.assert_allclose(vis, [0.7, 0.0, 0.0, 1.0, 1.0, 1.0])


def test_pair_visibility_counts_other_detections():
    dets = np.array([[0.0, 0.0, 10.0, 10.0], [8.0, 0.0, 18.0, 10.0], [40.0, 0.0, 50.0, 10.0]])
    tracks = np.array([[40.0, 0.0, 50.0, 10.0]])
    vis = tl.pair_visibility(dets, tracks, np.array([True]), np.zeros(3, dtype=np.intp), np.arange(3))
    np.testing.assert_allclose(vis, [0.8, 0.8, 1.0])


def test_group_margin_and_its_factor():
    group = np.array([0, 0, 0, 1, 2, 2])
    dist = np.array([0.40, 0.10, 0.15, 0.2, 0.3, 0.9])
    eligible = np.array([True, True, True, True, True, False])
    m = tl.group_margin(group, dist, eligible)
    # group 0: 0.15 - 0.10; group 1 has one pair; group 2 has one eligible pair
    np.testing.assert_allclose(m, [0.05, 0.05, 0.05, np.inf, np.inf, np.inf])
    np.testing.assert_allclose(tl.margin_factor(m, 0.1), [0.5, 0.5, 0.5, 1.0, 1.0, 1.0])
    assert tl.margin_factor(np.array([0.0]), 0.1)[0] == 0.0


def test_history_spread():
    k, c = 4, 3
    feat = np.zeros((3, k, c), dtype=np.float32)
    feat[0, :2] = [1.0, 0.0, 0.0]  # the same look twice: spread 0
    feat[1, 0] = [1.0, 0.0, 0.0]
    feat[1, 1] = [0.0, 1.0, 0.0]  # two orthogonal looks: |mean| = sqrt(2) / 2
    cols = {"feat": feat, "count": np.array([2, 2, 0])}
    s = tl.history_spread(cols, np.arange(3))
    np.testing.assert_allclose(s, [0.0, 1.0 - np.sqrt(0.5), 1.0], atol=1e-6)
    np.testing.assert_allclose(tl.spread_factor(s, 0.4), [1.0, 0.535534, 0.0], atol=1e-5)
    assert tl.history_spread({}, np.arange(1)) is None


# ------------------------------------------------------------------------------------- association

def stage(**kw):
    return MiftAssociation(MiftParams(miss_rate=0.5, appearance_gate=0.25, **kw), SEQ)


def test_a_tiny_crop_gets_no_appearance_term_and_no_gate():
    # track lost 3 frames (w = 0.125) at the tiny detection's place; the appearance says "someone else"
    # (0.9, far beyond the gate). With height trust the tiny crop's pair is motion-only, as in mift_mi.
    prob = problem([TINY], [TINY], tsu=[4], appearance=[[0.9]], motion=[[0.0]])
    st = stage(trust_min_height=30.0)
    np.testing.assert_allclose(st.trust(prob, np.ones(1, dtype=bool))[0], [0.0])
    assert matches(st, prob) == [(0, 0)]
    assert matches(stage(), prob) == []  # Eq. 13: the gate refuses it
    assert matches(MiftAssociation(MiftParams(miss_rate=0.5, appearance_gate=0.25), SEQ),
                   problem([TINY], [TINY], tsu=[4], appearance=[[np.nan]], motion=[[0.0]])) == [(0, 0)]


def test_zero_trust_reproduces_the_motion_only_choice():
    # one lost track, two detections in its Mahalanobis gate: motion prefers det 0 (IoU 0.6),
    # appearance det 1. Both crops tiny: the motion-only answer; both tall: the appearance answer.
    shifted_tiny = [102, 100, 110, 120]
    far_tiny = [300, 100, 308, 120]
    app = [[0.24, 0.0]]
    prob = problem([TINY], [shifted_tiny, far_tiny], tsu=[4], appearance=app, motion=[[1.0, 4.0]])
    st = stage(trust_min_height=30.0)
    assert matches(st, prob) == [(0, 0)]
    prob_tall = problem([TALL], [[110, 100, 150, 200], FAR_TALL], tsu=[4], appearance=app, motion=[[1.0, 4.0]])
    assert matches(st, prob_tall) == [(0, 1)]
    assert matches(stage(), prob_tall) == [(0, 1)]


def test_a_clear_margin_keeps_full_weight_and_a_tie_removes_it():
    # two lost tracks (w = 0.125) and one detection between them
    det = [[120, 100, 160, 200]]
    clear = problem([TALL, FAR_TALL], det, tsu=[4, 4], appearance=[[0.05], [0.6]], motion=[[1.0], [1.0]])
    st = stage(trust_full_margin=0.2)
    eligible = np.ones(2, dtype=bool)
    np.testing.assert_allclose(st.trust(clear, eligible), [[1.0, 1.0], [1.0, 1.0]])
    tie = problem([TALL, FAR_TALL], det, tsu=[4, 4], appearance=[[0.20], [0.20]], motion=[[1.0], [1.0]])
    np.testing.assert_allclose(st.trust(tie, eligible), [[1.0, 1.0], [0.0, 0.0]])  # (embedding, decisive)
    half = problem([TALL, FAR_TALL], det, tsu=[4, 4], appearance=[[0.10], [0.20]], motion=[[1.0], [1.0]])
    np.testing.assert_allclose(st.trust(half, eligible)[1], [0.5, 0.5])
    # with the clear margin appearance decides: track 0 (d_a 0.05) although track 1 is as close in motion
    assert matches(st, clear) == [(0, 0)]
    # a tie leaves motion alone (equal costs: the first track), but the gate still refuses a far look
    far = problem([TALL, FAR_TALL], det, tsu=[4, 4], appearance=[[0.5], [0.5]], motion=[[1.0], [1.0]])
    assert matches(st, far) == []


def test_trust_scales_the_appearance_weight_of_the_cost():
    # one lost track (w = 0.125), one detection with IoU 0.6 (d_m 0.4) and d_a 0.2; half trust by
    # height (60 px with min 40): a = 0.875 * 0.5, cost = (1 - a) 0.4 + a 0.2 = 0.3125
    box = [100, 100, 120, 160]
    shifted = [104, 100, 124, 160]  # IoU 16 / 24 = 2/3 -> d_m 1/3
    prob = problem([box], [shifted], tsu=[4], appearance=[[0.2]], motion=[[0.0]])
    st = stage(trust_min_height=40.0)
    r = st.trust(prob, np.ones(1, dtype=bool))[0]
    np.testing.assert_allclose(r, [0.5])
    a = 0.875 * 0.5
    expected = (1 - a) / 3 + a * 0.2
    # a max_cost just above the expected cost matches, just below does not
    hi = MiftAssociation(MiftParams(miss_rate=0.5, appearance_gate=0.25, trust_min_height=40.0,
                                    max_cost=expected + 1e-9), SEQ)
    lo = MiftAssociation(MiftParams(miss_rate=0.5, appearance_gate=0.25, trust_min_height=40.0,
                                    max_cost=expected - 1e-9), SEQ)
    assert matches(hi, prob) == [(0, 0)]
    assert matches(lo, prob) == []


def test_the_gate_loosens_with_the_trust():
    # tracked track (w = 1): appearance only gates. d_a 0.6 with gate 0.25: refused at full trust;
    # at half trust (60 px, floor 40) the gate is 0.25 / 0.5 = 0.5
    box = [100, 100, 120, 160]
    prob = problem([box], [box], tsu=[1], appearance=[[0.45]])
    assert matches(stage(trust_min_height=10.0), prob) == []
    assert matches(stage(trust_min_height=40.0), prob) == [(0, 0)]
    prob = problem([box], [box], tsu=[1], appearance=[[0.55]])
    assert matches(stage(trust_min_height=40.0), prob) == []


def test_spread_trust_reads_the_track_history():
    feat = np.zeros((1, 4, 2), dtype=np.float32)
    feat[0, 0] = [1.0, 0.0]
    feat[0, 1] = [0.0, 1.0]  # spread 0.29
    cols = {"feat": feat, "count": np.array([2])}
    box = [100, 100, 120, 160]
    prob = problem([box], [box], tsu=[1], appearance=[[0.6]], columns=cols)
    assert matches(stage(trust_max_spread=1.0), prob) == []  # 0.29 < 0.5: full trust, gated
    np.testing.assert_allclose(stage(trust_max_spread=0.2).trust(prob, np.ones(1, dtype=bool))[0], [0.0])
    assert matches(stage(trust_max_spread=0.2), prob) == [(0, 0)]


def test_motion_settled_detections_are_not_vetoed_by_appearance():
    # a tracked track with one detection on it and a far look (0.9): settled by motion, so the
    # appearance gate does not refuse it; with two tracked tracks about equally close the detection
    # is contested and the gate applies again
    box = [100, 100, 140, 200]
    near = [102, 100, 142, 200]
    alone = problem([box], [near], tsu=[1], appearance=[[0.9]])
    assert matches(stage(), alone) == []
    assert matches(stage(trust_motion_margin=0.2), alone) == [(0, 0)]
    np.testing.assert_allclose(stage(trust_motion_margin=0.2).trust(alone, np.ones(1, dtype=bool))[0], [0.0])
    twin = [104, 100, 144, 200]
    contested = problem([box, twin], [near], tsu=[1, 1], appearance=[[0.9], [0.9]])
    np.testing.assert_allclose(stage(trust_motion_margin=0.2).trust(contested, np.ones(2, dtype=bool))[0], [1.0, 1.0])
    assert matches(stage(trust_motion_margin=0.2), contested) == []


def test_trust_parameters_are_validated():
    from mifkit.errors import MifkitError
    from mifkit.params import build_params

    with pytest.raises(MifkitError, match="trust_min_visibility"):
        build_params(MiftParams, {"trust_min_visibility": 1.0}, prefix="association.params")
    with pytest.raises(MifkitError, match="trust_full_margin"):
        build_params(MiftParams, {"trust_full_margin": 0.0}, prefix="association.params")


# ---------------------------------------------------------------------------------- off = unchanged

TUD_CAMPUS = Path(__file__).resolve().parents[1] / "examples" / "data" / "TUD-Campus"


def _track(pipeline, overrides, frames=15):
    from mifkit.io.mot import ImageLoader, read_detections, read_seqinfo
    from mifkit.tracker import Tracker

    seq = read_seqinfo(TUD_CAMPUS)
    table = read_detections(TUD_CAMPUS / "det" / "det.txt", seq)
    loader = ImageLoader(seq)
    tracker = Tracker(pipeline, frame_size=(seq.width, seq.height), fps=seq.frame_rate, overrides=overrides)
    for f in range(1, frames + 1):
        rows = table.frames == f
        tracker.update(table.boxes[rows], table.scores[rows], image=lambda f=f: loader(f))
    loader.close()
    return tracker.finish()


def test_off_is_eq13_full_trust_matches_it_and_zero_trust_is_mift_mi(monkeypatch, reid_memo):
    """Off (every trust_* null) never takes the trust path; trust 1 everywhere (a 0.000001 px height
    floor) gives the same tracks as Eq. 13; trust 0 everywhere (a floor taller than any person)
    gives exactly mift_mi's tracks, the fail-safe's worst case."""
    threads = ["reid.params.num_threads=1"]
    calls = []
    real = MiftAssociation.trust
    monkeypatch.setattr(MiftAssociation, "trust", lambda self, *a: calls.append(1) or real(self, *a))
    off = _track("mift", threads)
    assert calls == []
    full = _track("mift", threads + ["association.params.trust_min_height=0.000001"])
    assert calls  # the trust path ran
    none = _track("mift", threads + ["association.params.trust_min_height=10000"])
    mi = _track("mift_mi", [])
    assert len(off) > 0
    np.testing.assert_array_equal(full, off)
    np.testing.assert_array_equal(none, mi)
    assert not np.array_equal(off, mi)  # on these frames appearance does change the tracks


def test_the_trust_of_a_pair_is_the_product_of_every_factor_that_is_set():
    """All four embedding factors at once, each below 1 on some pair (found by mutation testing:
    each factor was only ever checked alone, from a trust of 1)."""
    tracks = [[100, 100, 140, 200], [120, 100, 160, 200], [300, 100, 340, 200]]
    dets = [[100, 100, 140, 200], [300, 130, 340, 200]]  # 100 and 70 px tall
    feat = np.zeros((3, 4, 2), dtype=np.float32)
    feat[:, 0] = [1.0, 0.0]
    feat[0, 1] = [0.0, 1.0]  # track 0's looks disagree (spread 0.29)
    cols = {"feat": feat, "count": np.array([2, 1, 1])}
    # track 2 is stale (missed last frame): its box is no occluder of detection 1
    prob = problem(tracks, dets, tsu=[1, 1, 2], appearance=[[0.3, 0.5], [0.4, 0.6], [0.5, 0.2]], columns=cols)
    st = stage(trust_min_height=40.0, trust_min_visibility=0.2, trust_motion_margin=0.9, trust_max_spread=0.4)
    trust, decisive = st.trust(prob, np.ones(6, dtype=bool))
    t_idx, d_idx = prob.candidates.track_idx, prob.candidates.det_idx
    boxes = np.asarray(dets, float)
    height = tl.height_factor(boxes[:, 3] - boxes[:, 1], 40.0)[d_idx]
    vis = tl.visibility_factor(tl.pair_visibility(boxes, np.asarray(tracks, float), np.array([True, True, False]),
                                                  t_idx, d_idx), 0.2)
    _, d_m, tracked, _, _, allowed = st._motion_terms(prob)
    motion = (~st._settled(prob, d_m, tracked, allowed, 0.9))[d_idx]
    spread = tl.spread_factor(tl.history_spread(cols, np.arange(3)), 0.4)[t_idx]
    # each factor below 1 somewhere, and motion leaves the pairs open (1), so that a factor that
    # replaced the product instead of scaling it would show
    assert height.min() < 1.0 and vis.min() < 1.0 and spread.min() < 1.0 and motion.all()
    np.testing.assert_allclose(trust, height * vis * motion * spread)
    np.testing.assert_allclose(decisive, 1.0)  # no margin factor set
    # by hand: track 0 on detection 0 is half covered by track 1 (visibility 0.5 -> 0.75), its looks
    # spread 0.29 (-> 0.55), the crop is 100 px (1) and two tracks contest it (not settled: 1)
    pair = int(np.flatnonzero((t_idx == 0) & (d_idx == 0))[0])
    np.testing.assert_allclose(trust[pair], 0.75 * (1.0 - (1.0 - np.sqrt(0.5) - 0.2) / 0.2), rtol=1e-6)
