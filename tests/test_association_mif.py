"""The `mif` association (motion only): chi-square gating and score rounds on synthetic data."""

from __future__ import annotations

import numpy as np
import pytest

from mifkit.stages import AssociationInput, Candidates, Detections, SequenceInfo, TrackView
from mifkit_plugins.association import MifAssociation, MifParams, chi2_gate

SEQ = SequenceInfo("MOT17-99-FRCNN", 30.0, 100, 1920, 1080, detector="FRCNN")


def view(n: int, hits=None, gap=None) -> TrackView:
    hits = np.full(n, 10, dtype=np.int64) if hits is None else np.asarray(hits, dtype=np.int64)
    gap = np.ones(n, dtype=np.int64) if gap is None else np.asarray(gap, dtype=np.int64)
    return TrackView(np.arange(1, n + 1), hits, hits + gap, gap, np.ones(n, dtype=np.int64))


def problem(track_boxes, det_boxes, scores, md=None, ad=None, hits=None, gap=None, dof=4):
    t, d = len(track_boxes), len(det_boxes)
    c = Candidates.dense(t, d)
    return AssociationInput(5, view(t, hits, gap), np.asarray(track_boxes, float),
                            Detections(np.asarray(det_boxes, float), np.asarray(scores, float)), c,
                            None if md is None else np.asarray(md, float), dof,
                            None if ad is None else np.asarray(ad, float))


def pairs(m) -> set:
    return set(zip(m.track_idx.tolist(), m.det_idx.tolist()))


BOX = [100.0, 100.0, 150.0, 250.0]
NEAR = [104.0, 102.0, 154.0, 252.0]


def test_chi2_gate_values():
    assert chi2_gate(4, 0.95) == pytest.approx(9.4877, abs=1e-3)
    assert chi2_gate(2, 0.95) == pytest.approx(5.9915, abs=1e-3)


def test_mahalanobis_gate_blocks_overlapping_pair_of_an_old_track():
    a = MifAssociation(MifParams(), SEQ)
    # overlap is large, but the filter says the detection is far beyond its uncertainty
    assert pairs(a.associate(problem([BOX], [NEAR], [0.9], md=[50.0]))) == set()
    assert pairs(a.associate(problem([BOX], [NEAR], [0.9], md=[3.0]))) == {(0, 0)}
    # a young track (hits < gate_min_hits) is not gated: its S is the initial guess
    assert pairs(a.associate(problem([BOX], [NEAR], [0.9], md=[50.0], hits=[1]))) == {(0, 0)}
    # the gate's dof comes from the problem: 2 dof -> 5.99
    assert pairs(a.associate(problem([BOX], [NEAR], [0.9], md=[7.0], dof=2))) == set()
    assert pairs(a.associate(problem([BOX], [NEAR], [0.9], md=[7.0], dof=4))) == {(0, 0)}
    # no motion distance (ecc / ego): IoU only
    assert pairs(a.associate(problem([BOX], [NEAR], [0.9]))) == {(0, 0)}


def test_low_score_second_round_only_for_tracks_seen_last_frame():
    a = MifAssociation(MifParams(high_score=0.6), SEQ)
    # score 0.3 < high: round 2, needs IoU >= 0.5 and a track matched in the previous frame
    assert pairs(a.associate(problem([BOX], [NEAR], [0.3]))) == {(0, 0)}
    assert pairs(a.associate(problem([BOX], [NEAR], [0.3], gap=[3]))) == set()
    b = MifAssociation(MifParams(high_score=0.6, second_round=False), SEQ)
    assert pairs(b.associate(problem([BOX], [NEAR], [0.3]))) == set()
    # the threshold itself: exactly high_score is a high-score detection
    assert pairs(b.associate(problem([BOX], [NEAR], [0.6]))) == {(0, 0)}
    assert pairs(b.associate(problem([BOX], [NEAR], [0.5999]))) == set()


def test_high_score_detection_preferred_in_round_one():
    a = MifAssociation(MifParams(), SEQ)
    far_low = [101.0, 101.0, 151.0, 251.0]  # better overlap but low score
    m = a.associate(problem([BOX], [NEAR, far_low], [0.9, 0.2]))
    assert pairs(m) == {(0, 0)}


def test_appearance_distances_are_refused_not_ignored():
    from mifkit.errors import MifkitError

    a = MifAssociation(MifParams(), SEQ)
    with pytest.raises(MifkitError, match="mift"):
        a.associate(problem([BOX], [NEAR], [0.9], md=[0.0], ad=[0.1]))


def test_only_candidate_pairs_are_considered():
    a = MifAssociation(MifParams(), SEQ)
    prob = problem([BOX, [400.0, 100.0, 450.0, 250.0]], [NEAR, [402.0, 101.0, 452.0, 251.0]], [0.9, 0.9])
    sparse = Candidates(np.array([1], dtype=np.intp), np.array([1], dtype=np.intp), 2, 2)
    prob = AssociationInput(prob.frame, prob.tracks, prob.track_boxes, prob.detections, sparse, None, 4, None)
    assert pairs(a.associate(prob)) == {(1, 1)}


def dense_reference(nt, nd, t, d, cost, max_cost):
    """lapjv on the dense matrix (absent pairs infinite): independent of the sparse shortcuts."""
    from mifkit.assignment import solve_dense

    matrix = np.full((nt, nd), np.inf)
    matrix[t, d] = cost
    return solve_dense(matrix, max_cost)


def test_shortcut_solver_agrees_with_dense_lapjv():
    from mifkit.assignment import solve_checked

    rng = np.random.default_rng(5)
    for i in range(600):
        nt, nd = rng.integers(1, 8, 2)
        c = Candidates.dense(int(nt), int(nd))
        keep = rng.random(len(c)) < (0.15, 0.4, 0.8)[i % 3]
        t, d = c.track_idx[keep], c.det_idx[keep]
        cost = rng.random(len(t)) * 0.7
        got = solve_checked(t, d, cost, 0.7)
        want = dense_reference(int(nt), int(nd), t, d, cost, 0.7)
        got_pairs = set(zip(*map(list, got)))
        want_pairs = set(zip(*map(list, want)))
        assert got_pairs == want_pairs
        assert list(got[0]) == sorted(got[0])  # rows sorted, like solve_dense


def test_shortcut_solver_is_optimal_with_ties():
    """Costs on a coarse grid tie often: the shortcuts may then pick another optimum than the solver,
    but never a worse one (same objective, a valid matching)."""
    from mifkit.assignment import solve_checked

    def objective(rows, cols, cost_of, max_cost, nt, nd):
        unmatched = (nt - len(rows)) + (nd - len(cols))
        return sum(cost_of[(r, c)] for r, c in zip(rows, cols)) + max_cost / 2 * unmatched

    rng = np.random.default_rng(11)
    for i in range(600):
        nt, nd = (int(v) for v in rng.integers(1, 8, 2))
        c = Candidates.dense(nt, nd)
        keep = rng.random(len(c)) < (0.3, 0.6, 0.9)[i % 3]
        t, d = c.track_idx[keep], c.det_idx[keep]
        cost = rng.integers(0, 4, len(t)) * 0.2  # 0, 0.2, 0.4, 0.6
        cost_of = {(int(a), int(b)): float(v) for a, b, v in zip(t, d, cost)}
        got = solve_checked(t, d, cost, 0.7)
        want = dense_reference(nt, nd, t, d, cost, 0.7)
        assert len(set(got[0])) == len(got[0]) and len(set(got[1])) == len(got[1])
        assert all((int(a), int(b)) in cost_of for a, b in zip(*got))
        assert list(got[0]) == sorted(got[0])
        assert np.isclose(objective(*got, cost_of, 0.7, nt, nd), objective(*want, cost_of, 0.7, nt, nd))


def test_reconnection_round_matches_lost_tracks_by_mahalanobis_only_when_enabled():
    far = [300.0, 100.0, 350.0, 250.0]  # no overlap with the predicted box
    prob = lambda gap, md: problem([BOX], [far], [0.9], md=[md], gap=[gap])  # noqa: E731
    on = MifAssociation(MifParams(reconnect=True, max_time_gap=10), SEQ)
    off = MifAssociation(MifParams(), SEQ)
    assert pairs(on.associate(prob(3, 2.0))) == {(0, 0)}
    assert pairs(off.associate(prob(3, 2.0))) == set()
    assert pairs(on.associate(prob(3, 20.0))) == set()  # outside the gate
    assert pairs(on.associate(prob(11, 2.0))) == set()  # beyond max_time_gap
    assert pairs(on.associate(prob(1, 2.0))) == set()  # not lost: round 1 needs overlap


def test_pair_iou_is_bit_identical_to_the_dense_formula():
    from mifkit.geometry import iou_matrix, pair_iou

    def reference(a, b):
        return np.diagonal(iou_matrix(a, b)).copy() if len(a) else np.zeros(0)

    rng = np.random.default_rng(9)
    for n in (0, 1, 7, 60):
        for _ in range(20):
            p = rng.uniform(0, 100, (n, 2))
            q = rng.uniform(0, 100, (n, 2))
            a = np.hstack([p, p + rng.uniform(-5, 50, (n, 2))])  # some boxes have negative size
            b = np.hstack([q, q + rng.uniform(-5, 50, (n, 2))])
            assert np.array_equal(pair_iou(a, b), reference(a, b))
    z = np.zeros((2, 4))
    assert np.array_equal(pair_iou(z, z), reference(z, z))  # empty unions -> 0
