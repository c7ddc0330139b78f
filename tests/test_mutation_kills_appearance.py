"""Appearance stage cases the other tests left open: the history's dtypes (the module's documented
table), visibility and cosine clipping, softmax on large or distant logits, the spread threshold,
aspect written by `update`, tracks without any feature. Each one was a surviving mutant of
`scripts/mutation_testing.py`."""

from __future__ import annotations

import numpy as np
import pytest

from mifkit.stages import Candidates, Detections, Embeddings, Frame, SequenceInfo
from mifkit_plugins.appearance import (_EPS, FusionAppearance, FusionParams, HistoryParams, LatestAppearance,
                                       box_descriptors, cosine_distance, masked_softmax, minmax_rows)

SEQ = SequenceInfo("synthetic", 25.0, 100, 640, 480)
E1 = np.array([1.0, 0.0, 0.0], dtype=np.float32)
E2 = np.array([0.0, 1.0, 0.0], dtype=np.float32)


def dets(*boxes):
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    return Detections(b, np.ones(len(b)))


def emb(*features):
    return Embeddings(np.asarray(features, dtype=np.float32), None)


def test_history_columns_have_the_documented_dtypes():
    st = FusionAppearance(FusionParams(history=4), SEQ)
    vis = Embeddings(np.array([E1, E2]), np.array([0.5, 0.8], dtype=np.float64))  # float64 visibility in
    state = st.init_state(vis, np.array([0, 1]), dets([0, 0, 40, 100], [0, 0, 30, 90]), Frame(1, SEQ, None))
    want = {"feat": np.float32, "scale": np.float32, "aspect": np.float32, "vis": np.float32, "time": np.int64,
            "count": np.int64}
    assert {k: v.dtype for k, v in state.items()} == {k: np.dtype(v) for k, v in want.items()}
    for visibility in (None, np.array([0.5, 0.8])):
        h, a, v = box_descriptors(np.array([[0.0, 0.0, 40.0, 100.0], [0.0, 0.0, 30.0, 90.0]]), visibility)
        assert h.dtype == a.dtype == v.dtype == np.float32


def test_visibility_is_clipped_to_zero_one():
    _, _, v = box_descriptors(np.zeros((3, 4)) + [0, 0, 1, 1], np.array([1.3, -0.2, 0.4]))
    np.testing.assert_allclose(v, [1.0, 0.0, 0.4], rtol=1e-6)


def test_cosine_distance_is_clipped_to_zero_two():
    a = np.array([[1.0000001, 0.0], [1.0000001, 0.0]])
    b = np.array([[1.0000001, 0.0], [-1.0000001, 0.0]])
    assert cosine_distance(a, b).tolist() == [0.0, 2.0]


def test_masked_softmax_is_stable_per_row():
    logits = np.array([[0.0, 1.0, 0.0],
                       [-1000.0, -999.0, 0.0],  # far below the other rows' maxima
                       [1000.0, 1001.0, 5000.0],  # exp would overflow without the row max
                       [3.0, 4.0, 5.0]])  # no valid entry
    valid = np.array([[True, True, False], [True, True, False], [True, True, False], [False, False, False]])
    with np.errstate(all="raise"):
        w = masked_softmax(logits, valid)
    p = 1 / (1 + np.exp(-1.0))
    np.testing.assert_allclose(w, [[1 - p, p, 0], [1 - p, p, 0], [1 - p, p, 0], [0, 0, 0]], rtol=1e-12)


def test_minmax_spread_at_eps_counts_as_none():
    valid = np.ones((2, 2), dtype=bool)
    x = np.array([[0.0, _EPS], [0.0, 2 * _EPS]])
    np.testing.assert_allclose(minmax_rows(x, valid), [[0.0, 0.0], [0.0, 1.0]])


def test_update_writes_the_aspect_that_fusion_weighs():
    # Two history entries differing only in aspect; the candidate has the second one's aspect.
    st = FusionAppearance(FusionParams(history=4, lambda_scale=0.0, lambda_visibility=0.0, lambda_time=0.0), SEQ)
    state = st.init_state(emb(E1), np.array([0]), dets([0, 0, 40, 100]), Frame(1, SEQ, None))
    st.update(state, np.array([0]), emb(E2), np.array([0]), dets([0, 0, 20, 100]), Frame(2, SEQ, None))
    assert state["aspect"][0, :2].tolist() == pytest.approx([0.4, 0.2])
    w, _ = st.fusion_weights(state, Candidates.dense(1, 1), emb(E2), dets([0, 0, 20, 100]), Frame(3, SEQ, None))
    p = 1 / (1 + np.exp(-1.0))  # differences normalised to 1 and 0
    np.testing.assert_allclose(w[0, :2], [1 - p, p], rtol=1e-6)


@pytest.mark.parametrize("cls,params", [(LatestAppearance, HistoryParams(history=3)),
                                        (FusionAppearance, FusionParams(history=3))])
def test_a_track_without_any_feature_is_at_distance_one(cls, params):
    st = cls(params, SEQ)
    zero = np.zeros(3, dtype=np.float32)  # a box outside the image: never written
    state = st.init_state(emb(zero, E1), np.array([0, 1]), dets([0, 0, 40, 100], [50, 0, 90, 100]),
                          Frame(1, SEQ, None))
    assert state["count"].tolist() == [0, 1]
    d = st.distance(state, Candidates.dense(2, 1), emb(E1), dets([0, 0, 40, 100]), Frame(2, SEQ, None))
    np.testing.assert_allclose(d, [1.0, 0.0], atol=1e-6)
