"""Appearance stages on generated data: hand-checked distances, fusion weights, masking, ring buffer."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mifkit.stages import Candidates, Detections, Embeddings, Frame, SequenceInfo
from mifkit_plugins.appearance import (AverageAppearance, FusionAppearance, FusionParams, HistoryParams,
                                       LatestAppearance, masked_softmax, minmax_rows)

SEQ = SequenceInfo("synthetic", 25.0, 100, 640, 480)


def frame(i: int) -> Frame:
    return Frame(i, SEQ, None)


def unit(*v) -> np.ndarray:
    x = np.asarray(v, dtype=np.float32)
    return x / np.linalg.norm(x)


def box(h: float, w: float | None = None, x: float = 100.0, y: float = 50.0) -> list[float]:
    w = h * 0.4 if w is None else w
    return [x, y, x + w, y + h]


def dets(*boxes) -> Detections:
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    return Detections(b, np.ones(len(b)))


def emb(features, visibility=None) -> Embeddings:
    f = np.asarray(features, dtype=np.float32).reshape(len(features), -1)
    return Embeddings(f, None if visibility is None else np.asarray(visibility, dtype=np.float32))


def one_track(stage, feats, boxes, times, vis=None):
    """A single track whose history is `feats` written at frames `times` (first one at birth)."""
    state = stage.init_state(emb(feats[:1], None if vis is None else vis[:1]), np.array([0]), dets(boxes[0]),
                             frame(times[0]))
    for i in range(1, len(feats)):
        stage.update(state, np.array([0]), emb(feats[i:i + 1], None if vis is None else vis[i:i + 1]),
                     np.array([0]), dets(boxes[i]), frame(times[i]))
    return state


def pairs(n_tracks: int, n_dets: int) -> Candidates:
    return Candidates.dense(n_tracks, n_dets)


E1, E2, E3 = unit(1, 0, 0), unit(0, 1, 0), unit(0, 0, 1)


# ------------------------------------------------------------------------------------------- avg / latest

def test_avg_is_the_cosine_distance_to_the_mean_of_the_history():
    st = AverageAppearance(HistoryParams(history=4), SEQ)
    state = one_track(st, [E1, E2], [box(100), box(100)], [1, 2])
    cands = [unit(1, 1, 0), E1, E3, unit(-1, -1, 0)]
    d = st.distance(state, pairs(1, 4), emb(cands), dets(*[box(100)] * 4), frame(3))
    # mean of e1, e2 re-normalised is (e1 + e2) / sqrt 2
    np.testing.assert_allclose(d, [0.0, 1 - 1 / math.sqrt(2), 1.0, 2.0], atol=1e-6)


def test_latest_is_the_cosine_distance_to_the_newest_feature():
    st = LatestAppearance(HistoryParams(history=4), SEQ)
    state = one_track(st, [E1, E2, unit(0, 1, 1)], [box(100)] * 3, [1, 2, 3])
    d = st.distance(state, pairs(1, 3), emb([E1, E2, E3]), dets(*[box(100)] * 3), frame(4))
    np.testing.assert_allclose(d, [1.0, 1 - 1 / math.sqrt(2), 1 - 1 / math.sqrt(2)], atol=1e-6)


def test_distances_follow_the_candidate_pairs_of_several_tracks():
    st = LatestAppearance(HistoryParams(history=3), SEQ)
    state = st.init_state(emb([E1, E2, E3]), np.array([0, 1, 2]), dets(box(100), box(90), box(80)), frame(1))
    # sparse graph: track 0 -> det 1, track 2 -> dets 0 and 1
    cands = Candidates(np.array([0, 2, 2]), np.array([1, 0, 1]), 3, 2)
    d = st.distance(state, cands, emb([E3, E1]), dets(box(100), box(100)), frame(2))
    np.testing.assert_allclose(d, [0.0, 0.0, 1.0], atol=1e-6)


# ------------------------------------------------------------------------------------------------ fusion

def test_fusion_with_all_equal_differences_reduces_to_avg():
    rng = np.random.default_rng(0)
    feats = rng.normal(size=(6, 16)).astype(np.float32)
    feats /= np.linalg.norm(feats, axis=1, keepdims=True)
    k = 8
    fusion = FusionAppearance(FusionParams(history=k), SEQ)
    avg = AverageAppearance(HistoryParams(history=k), SEQ)
    # same box, same visibility and same frame for every history entry: every difference is equal
    boxes = [box(120)] * 6
    states = [one_track(s, feats, boxes, [5] * 6, vis=np.full(6, 0.7)) for s in (fusion, avg)]
    cand = rng.normal(size=(3, 16)).astype(np.float32)
    cand /= np.linalg.norm(cand, axis=1, keepdims=True)
    e = emb(cand, visibility=[0.2, 0.7, 1.0])
    d_boxes = dets(box(60), box(120), box(300, 50))
    w, valid = fusion.fusion_weights(states[0], pairs(1, 3), e, d_boxes, frame(9))
    np.testing.assert_allclose(w[:, :6], 1 / 6, atol=1e-7)
    np.testing.assert_array_equal(w[:, 6:], 0.0)
    np.testing.assert_allclose(fusion.distance(states[0], pairs(1, 3), e, d_boxes, frame(9)),
                               avg.distance(states[1], pairs(1, 3), e, d_boxes, frame(9)), atol=1e-6)


def test_fusion_weights_prefer_the_entry_closest_in_scale_and_visibility():
    st = FusionAppearance(FusionParams(history=5), SEQ)
    # entry 0: tall and fully visible; entry 1: half the height and mostly occluded; same aspect, same frame
    state = one_track(st, [E1, E2], [box(200), box(100)], [3, 3], vis=np.array([1.0, 0.3]))
    e = emb([E1, E2], visibility=[1.0, 0.3])
    d_boxes = dets(box(200), box(100))
    w, _ = st.fusion_weights(state, pairs(1, 2), e, d_boxes, frame(4))
    # candidate 0 matches entry 0 exactly: normalised differences 0 (entry 0) and 1 + 1 (entry 1)
    a = 1 / (1 + math.exp(-2.0))
    np.testing.assert_allclose(w[0, :2], [a, 1 - a], atol=1e-6)
    np.testing.assert_allclose(w[1, :2], [1 - a, a], atol=1e-6)
    # so the fused feature of candidate 0 leans to e1 and its distance is below the avg one
    d = st.distance(state, pairs(1, 2), e, d_boxes, frame(4))
    expected = 1 - a / math.hypot(a, 1 - a)
    np.testing.assert_allclose(d, [expected, expected], atol=1e-6)
    assert d[0] < 1 - 1 / math.sqrt(2)


def test_fusion_lambdas_weigh_the_four_differences():
    # entry 0 is closer in scale, entry 1 closer in time: the lambdas decide
    feats, boxes, times = [E1, E2], [box(100), box(200)], [1, 9]
    e, d_boxes = emb([E1]), dets(box(100))
    by_scale = FusionAppearance(FusionParams(history=4, lambda_scale=3.0, lambda_time=1.0), SEQ)
    by_time = FusionAppearance(FusionParams(history=4, lambda_scale=1.0, lambda_time=3.0), SEQ)
    w_s, _ = by_scale.fusion_weights(one_track(by_scale, feats, boxes, times), pairs(1, 1), e, d_boxes, frame(10))
    w_t, _ = by_time.fusion_weights(one_track(by_time, feats, boxes, times), pairs(1, 1), e, d_boxes, frame(10))
    # d = (0 + 1 * lambda_time) vs (3 * 1 + 0): softmax(-d)
    np.testing.assert_allclose(w_s[0, :2], [1 / (1 + math.exp(-2)), 1 - 1 / (1 + math.exp(-2))], atol=1e-6)
    np.testing.assert_allclose(w_t[0, :2], [1 - 1 / (1 + math.exp(-2)), 1 / (1 + math.exp(-2))], atol=1e-6)


def test_fusion_without_visibility_uses_one_for_everybody():
    st = FusionAppearance(FusionParams(history=4), SEQ)
    state = one_track(st, [E1, E2], [box(100), box(100)], [2, 2])
    np.testing.assert_array_equal(state["vis"][0, :2], 1.0)
    w, _ = st.fusion_weights(state, pairs(1, 1), emb([E3]), dets(box(100)), frame(3))
    np.testing.assert_allclose(w[0, :2], 0.5)


@pytest.mark.parametrize("cls,params", [(AverageAppearance, HistoryParams(history=6)),
                                        (LatestAppearance, HistoryParams(history=6)),
                                        (FusionAppearance, FusionParams(history=6))])
def test_empty_history_slots_are_masked(cls, params):
    st = cls(params, SEQ)
    state = one_track(st, [E1, E2], [box(100), box(150)], [1, 2], vis=np.array([1.0, 0.5]))
    e, d_boxes = emb([E1, unit(1, 1, 0)], visibility=[1.0, 0.9]), dets(box(100), box(120))
    clean = st.distance(state, pairs(1, 2), e, d_boxes, frame(3))
    # garbage in the four unfilled slots must change nothing
    state["feat"][0, 2:] = E3
    state["scale"][0, 2:] = 1e4
    state["aspect"][0, 2:] = 7.0
    state["vis"][0, 2:] = 0.0
    state["time"][0, 2:] = -50
    np.testing.assert_allclose(st.distance(state, pairs(1, 2), e, d_boxes, frame(3)), clean, atol=1e-6)
    if isinstance(st, FusionAppearance):
        w, valid = st.fusion_weights(state, pairs(1, 2), e, d_boxes, frame(3))
        np.testing.assert_array_equal(valid[:, 2:], False)
        np.testing.assert_array_equal(w[:, 2:], 0.0)
        np.testing.assert_allclose(w.sum(axis=1), 1.0)


# ------------------------------------------------------------------------------------------- ring buffer

def test_ring_buffer_wraps_around_at_26():
    rng = np.random.default_rng(1)
    feats = rng.normal(size=(30, 8)).astype(np.float32)
    feats /= np.linalg.norm(feats, axis=1, keepdims=True)
    heights = 50.0 + np.arange(30)
    latest, avg = LatestAppearance(HistoryParams(), SEQ), AverageAppearance(HistoryParams(), SEQ)
    assert latest.params.history == 26
    s_latest = one_track(latest, feats, [box(h) for h in heights], list(range(1, 31)))
    s_avg = one_track(avg, feats, [box(h) for h in heights], list(range(1, 31)))
    assert s_latest["feat"].shape == (1, 26, 8) and s_latest["count"][0] == 30
    # writes 27..30 overwrote slots 0..3 (the oldest, frames 1..4); frames 5..26 are in slots 4..25
    np.testing.assert_array_equal(s_latest["time"][0], np.r_[27:31, 5:27])
    np.testing.assert_allclose(s_latest["scale"][0, :4], heights[26:30])
    d = latest.distance(s_latest, pairs(1, 2), emb(feats[[29, 28]]), dets(box(60), box(60)), frame(31))
    assert d[0] == pytest.approx(0.0, abs=1e-6) and d[1] > 1e-3
    mean = feats[4:30].mean(axis=0)
    mean /= np.linalg.norm(mean)
    d = avg.distance(s_avg, pairs(1, 1), emb(mean[None]), dets(box(60)), frame(31))
    assert d[0] == pytest.approx(0.0, abs=1e-5)


def test_update_touches_only_the_matched_tracks_and_skips_degenerate_features():
    st = AverageAppearance(HistoryParams(history=3), SEQ)
    state = st.init_state(emb([E1, E2, E3]), np.array([0, 1, 2]), dets(box(100), box(90), box(80)), frame(1))
    zero = np.zeros(3, dtype=np.float32)
    # track 2 <- det 0 (a real feature), track 0 <- det 1 (all-zero: a box outside the image)
    st.update(state, np.array([2, 0]), emb([E1, zero]), np.array([0, 1]), dets(box(70), box(60)), frame(2))
    np.testing.assert_array_equal(state["count"], [1, 1, 2])
    np.testing.assert_allclose(state["feat"][2, 1], E1)
    assert state["time"][2, 1] == 2 and state["scale"][2, 1] == pytest.approx(70.0)
    np.testing.assert_allclose(state["feat"][0, 1], 0.0)


def test_helpers():
    x = np.array([[1.0, 3.0, 2.0, 99.0], [5.0, 5.0, 5.0, 5.0]])
    valid = np.array([[True, True, True, False], [True, True, False, False]])
    np.testing.assert_allclose(minmax_rows(x, valid), [[0.0, 1.0, 0.5, 0.0], [0, 0, 0, 0]])
    w = masked_softmax(np.array([[0.0, -1.0, 5.0]]), np.array([[True, True, False]]))
    np.testing.assert_allclose(w, [[1 / (1 + math.exp(-1)), math.exp(-1) / (1 + math.exp(-1)), 0.0]])
