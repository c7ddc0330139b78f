"""The `mift` association stage (combined motion + appearance cost) on hand-made problems."""

from __future__ import annotations

import numpy as np
import pytest

from mifkit.stages import AssociationInput, Candidates, Detections, SequenceInfo, TrackView
from mifkit_plugins.association_appearance import MiftAssociation, MiftParams

SEQ = SequenceInfo("synthetic", 25.0, 100, 640, 480)


def problem(track_boxes, det_boxes, *, tsu, hits=None, appearance=None, motion=None, scores=None):
    t = len(track_boxes)
    d = len(det_boxes)
    tsu = np.asarray(tsu, dtype=np.int64)
    hits = np.full(t, 10, dtype=np.int64) if hits is None else np.asarray(hits, dtype=np.int64)
    view = TrackView(np.arange(1, t + 1), hits, hits + tsu, tsu, np.ones(t, dtype=np.int64))
    dets = Detections(np.asarray(det_boxes, float), np.ones(d) if scores is None else np.asarray(scores, float))
    cands = Candidates.dense(t, d)
    ad = None if appearance is None else np.asarray(appearance, float).reshape(-1)
    md = None if motion is None else np.asarray(motion, float).reshape(-1)
    return AssociationInput(5, view, np.asarray(track_boxes, float), dets, cands, md, 4, ad)


def matches(stage, prob):
    m = stage.associate(prob)
    return sorted(zip(m.track_idx.tolist(), m.det_idx.tolist()))


BOX = [100, 100, 140, 200]
SHIFTED = [110, 100, 150, 200]  # IoU 0.6 with BOX
FAR = [400, 100, 440, 200]  # no overlap


def test_a_track_of_the_previous_frame_is_judged_by_motion_alone():
    st = MiftAssociation(MiftParams(miss_rate=0.9, appearance_gate=2.0), SEQ)
    w = st.weights(problem([BOX], [BOX, SHIFTED], tsu=[1], appearance=[0.3, 0.0]))
    np.testing.assert_allclose(w, 1.0)
    # the appearance says det 1, the overlap says det 0: with w = 1 overlap wins
    assert matches(st, problem([BOX], [BOX, SHIFTED], tsu=[1], appearance=[[0.3, 0.0]])) == [(0, 0)]


def test_the_appearance_weight_grows_with_the_time_lost():
    st = MiftAssociation(MiftParams(miss_rate=0.5, appearance_gate=2.0), SEQ)
    prob = problem([BOX, BOX, BOX], [BOX], tsu=[1, 2, 4], appearance=[0.0, 0.0, 0.0])
    np.testing.assert_allclose(st.weights(prob), [1.0, 0.5, 0.125])
    # lost 3 frames (w = 0.125): the non-overlapping detection inside the Mahalanobis gate with the
    # right appearance beats the overlapping one with the wrong appearance
    prob = problem([BOX], [SHIFTED, FAR], tsu=[4], appearance=[[0.24, 0.02]], motion=[[1.0, 4.0]])
    assert matches(st, prob) == [(0, 1)]
    # the same for a track of the previous frame: the far one is not even allowed
    prob = problem([BOX], [SHIFTED, FAR], tsu=[1], appearance=[[0.24, 0.02]], motion=[[1.0, 4.0]])
    assert matches(st, prob) == [(0, 0)]


def test_gates():
    st = MiftAssociation(MiftParams(appearance_gate=0.25), SEQ)
    # appearance gate
    assert matches(st, problem([BOX], [BOX], tsu=[1], appearance=[0.26])) == []
    assert matches(st, problem([BOX], [BOX], tsu=[1], appearance=[0.24])) == [(0, 0)]
    # a lost track outside the Mahalanobis gate and without overlap cannot match
    gate = 13.28  # chi2(4) at 0.99
    assert matches(st, problem([BOX], [FAR], tsu=[3], appearance=[0.0], motion=[gate + 1])) == []
    assert matches(st, problem([BOX], [FAR], tsu=[3], appearance=[0.0], motion=[gate - 1])) == [(0, 0)]
    # ... nor can a young track (its covariance is still the initial guess)
    assert matches(st, problem([BOX], [FAR], tsu=[3], hits=[1], appearance=[0.0], motion=[1.0])) == []


def test_without_appearance_it_is_an_iou_assignment():
    st = MiftAssociation(MiftParams(min_iou=0.3), SEQ)
    prob = problem([BOX, FAR], [SHIFTED, [402, 100, 442, 200]], tsu=[1, 1])
    assert matches(st, prob) == [(0, 0), (1, 1)]
    assert matches(st, problem([BOX], [[130, 100, 170, 200]], tsu=[1])) == []  # IoU 0.2 < 0.3


def test_low_score_detections_only_in_the_second_round():
    st = MiftAssociation(MiftParams(high_score=0.5, low_min_iou=0.5, appearance_gate=2.0), SEQ)
    prob = problem([BOX, FAR], [SHIFTED, FAR], tsu=[1, 1], appearance=np.zeros((2, 2)), scores=[0.2, 0.9])
    assert matches(st, prob) == [(0, 0), (1, 1)]
    # a low-score detection never goes to a lost track
    prob = problem([BOX], [BOX], tsu=[3], appearance=[0.0], scores=[0.2])
    assert matches(st, prob) == []


@pytest.mark.parametrize("motion_cost", ["iou", "mahalanobis"])
def test_empty_candidates(motion_cost):
    st = MiftAssociation(MiftParams(motion_cost=motion_cost), SEQ)
    prob = problem([BOX], np.zeros((0, 4)), tsu=[1], appearance=np.zeros(0), motion=np.zeros(0))
    assert matches(st, prob) == []
