"""Exact values at the boundaries where plausible one-token bugs hide (see scripts/mutations.py).

Each test pins a value by an independent hand computation or at the exact edge of a comparison, so
that an off-by-one, a swapped argument or a dropped term changes the outcome, not just a tolerance.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mifkit.geometry import iou_matrix, nms, pair_iou
from mifkit.stages import (AssociationInput, Candidates, Detections, Embeddings, Frame, SequenceInfo,
                           TrackView)
from mifkit_plugins.appearance import FusionAppearance, FusionParams
from mifkit_plugins.association import MifAssociation, MifParams, chi2_gate
from mifkit_plugins.association_appearance import MiftAssociation, MiftParams
from mifkit_plugins.lifecycle import DefaultLifecycle, LifecycleParams, interpolate_gaps
from mifkit_plugins.motion.kalman import MIMotion, MIParams

WIDE = SequenceInfo("wide", 30.0, 100, 1920, 1080)  # non-square: width and height swapped would show
WARP = np.array([[0.98, -0.05, 24.0], [0.05, 0.98, -9.0]])  # small rotation + zoom, 24 px / -9 px shift


# ------------------------------------------------------------------------------------ Ic (Eq. 3-4)

def _ic_by_vectors(A: np.ndarray, tx: float, ty: float) -> float:
    """Eq. 3 literally: 1 - W.R / (|W| |R|) with W = vec([L | t']) and R = vec([I | 0])."""
    W = np.array([A[0, 0], A[0, 1], tx, A[1, 0], A[1, 1], ty])
    R = np.array([1.0, 0.0, 0.0, 0.0, 1.0, 0.0])
    return 1.0 - W @ R / (np.linalg.norm(W) * np.linalg.norm(R))


@pytest.mark.parametrize("mode, tx, ty, expected", [
    ("pixels", 24.0, -9.0, 0.9460088202),
    ("image", 24.0 / 1920, -9.0 / 1080, 0.0013575218),  # translation / (width, height)
    ("none", 0.0, 0.0, 0.0012990055),
])
def test_intension_exact_for_every_translation_mode_with_gain(mode, tx, ty, expected):
    gain = 0.7
    motion = MIMotion(MIParams(ic_translation=mode, ic_gain=gain), WIDE)
    ic = _ic_by_vectors(WARP, tx, ty)
    assert ic == pytest.approx(expected, abs=1e-10)  # the hand-computed figure
    assert motion.intension(WARP) == pytest.approx(gain * ic, rel=1e-12)
    # the prior couples position to velocity by dt + Ic
    frame = Frame(2, WIDE, None)
    frame.camera_warp = WARP
    step, A = motion.prior_model(frame)
    assert step == pytest.approx(motion.params.dt + gain * ic, rel=1e-12) and A is WARP


def test_image_reading_divides_x_by_width_and_y_by_height():
    # with the axes swapped (x / height, y / width) Ic is 0.0014327 instead of 0.0013575
    right = _ic_by_vectors(WARP, 24.0 / 1920, -9.0 / 1080)
    swapped = _ic_by_vectors(WARP, 24.0 / 1080, -9.0 / 1920)
    assert abs(right - swapped) > 0.01 * right
    assert MIMotion(MIParams(ic_translation="image"), WIDE).intension(WARP) == pytest.approx(right, rel=1e-12)


def test_intension_is_clipped_at_ic_max_after_the_gain():
    ic = _ic_by_vectors(WARP, 24.0, -9.0)
    assert MIMotion(MIParams(ic_gain=0.5, ic_max=0.4), WIDE).intension(WARP) == 0.4
    assert MIMotion(MIParams(ic_gain=0.5, ic_max=0.5), WIDE).intension(WARP) == pytest.approx(0.5 * ic)


# ------------------------------------------------------------------------------------- lifecycle

def _view(hits, tsu):
    hits = np.asarray(hits, dtype=np.int64)
    tsu = np.asarray(tsu, dtype=np.int64)
    return TrackView(np.arange(1, len(hits) + 1), hits, hits + tsu, tsu, np.ones(len(hits), dtype=np.int64))


def test_keep_at_the_max_age_boundary_and_for_tentative_tracks():
    life = DefaultLifecycle(LifecycleParams(min_hits=3, max_age=5), WIDE)
    view = _view(hits=[9, 9, 9, 2, 2, 3], tsu=[5, 6, 0, 0, 1, 1])
    kept = life.keep(view, Frame(10, WIDE, None))
    # lost exactly max_age frames: kept; one more: dropped; matched now: kept;
    # tentative and matched: kept; tentative and missed once: dropped; confirmed (hits == min_hits) and missed: kept
    assert kept.tolist() == [True, False, True, True, False, True]


def test_a_trajectory_of_exactly_min_length_rows_survives_finalize():
    life = DefaultLifecycle(LifecycleParams(min_hits=1, min_length=3), WIDE)
    life.report(_view(hits=[1, 1], tsu=[0, 0]), Frame(1, WIDE, None))  # both confirmed
    rows = np.array([[f, tid, 0, 0, 10, 20, 1.0] for f, tid in
                     [(1, 1), (1, 2), (2, 1), (2, 2), (3, 1)]], dtype=float)  # id 1: 3 rows, id 2: 2 rows
    out = life.finalize(rows)
    assert out[:, 1].tolist() == [1, 1, 1]


def test_interpolation_fills_a_gap_of_exactly_max_gap_frames():
    rows = np.array([[1, 7, 0, 0, 10, 10, 0.9], [4, 7, 30, 0, 40, 10, 0.6],  # gap of 2 missing frames
                     [1, 8, 0, 0, 10, 10, 1.0], [5, 8, 0, 0, 10, 10, 1.0]])  # gap of 3: left open
    out = interpolate_gaps(rows, 2)
    filled = out[out[:, 1] == 7]
    np.testing.assert_allclose(filled[:, 0], [1, 2, 3, 4])
    np.testing.assert_allclose(filled[1:3, 2], [10, 20])  # x1 linear from 0 to 30
    np.testing.assert_allclose(filled[1:3, 6], [0.6, 0.6])  # the smaller end score
    assert (out[:, 1] == 8).sum() == 2


# ------------------------------------------------------------------------------------ gates

def _problem(track_boxes, det_boxes, *, tsu, hits=10, appearance=None, motion=None):
    t, d = len(track_boxes), len(det_boxes)
    view = _view(np.full(t, hits), np.full(t, tsu))
    dets = Detections(np.asarray(det_boxes, float), np.ones(d))
    ad = None if appearance is None else np.asarray(appearance, float)
    md = None if motion is None else np.asarray(motion, float)
    return AssociationInput(5, view, np.asarray(track_boxes, float), dets, Candidates.dense(t, d), md, 4, ad)


BOX = [100.0, 100.0, 140.0, 200.0]


def test_chi2_gate_values():
    assert chi2_gate(4, 0.95) == pytest.approx(9.487729036781154, rel=1e-12)
    assert chi2_gate(4, 0.99) == pytest.approx(13.276704135987622, rel=1e-12)


def test_appearance_gate_admits_a_pair_exactly_at_the_gate():
    st = MiftAssociation(MiftParams(appearance_gate=0.25, miss_rate=0.5), WIDE)
    at_gate = st.associate(_problem([BOX], [BOX], tsu=2, appearance=[0.25]))
    assert at_gate.det_idx.tolist() == [0]
    above = st.associate(_problem([BOX], [BOX], tsu=2, appearance=[np.nextafter(0.25, 1.0)]))
    assert above.det_idx.tolist() == []


def test_mahalanobis_gate_admits_a_pair_exactly_at_the_gate():
    gate = chi2_gate(4, 0.95)
    st = MifAssociation(MifParams(high_score=0.5, min_iou=0.2, gate_probability=0.95, gate_min_hits=3), WIDE)
    assert st.associate(_problem([BOX], [BOX], tsu=1, motion=[gate])).det_idx.tolist() == [0]
    assert st.associate(_problem([BOX], [BOX], tsu=1, motion=[np.nextafter(gate, 99.0)])).det_idx.tolist() == []


# ---------------------------------------------------------------------------------- fusion (Eq. 8-9)

def test_aspect_only_fusion_weights_by_hand():
    """History aspects 0.3, 0.5, 0.8 against a candidate of aspect 0.5 (w = 0.5 h, not 0.4 h)."""
    st = FusionAppearance(FusionParams(history=4, lambda_scale=0.0, lambda_aspect=1.0, lambda_visibility=0.0,
                                       lambda_time=0.0), WIDE)
    aspects = np.array([0.3, 0.5, 0.8, 1.0], dtype=np.float32)
    feats = np.eye(4, 8, dtype=np.float32)[None]
    state = {"feat": feats, "scale": np.full((1, 4), 100.0, np.float32), "aspect": aspects[None],
             "vis": np.ones((1, 4), np.float32), "time": np.array([[1, 2, 3, 0]]), "count": np.array([3])}
    dets = Detections(np.array([[0.0, 0.0, 50.0, 100.0]]), np.ones(1))  # aspect 0.5
    emb = Embeddings(np.eye(1, 8, dtype=np.float32))
    w, valid = st.fusion_weights(state, Candidates.dense(1, 1), emb, dets, Frame(4, WIDE, None))
    assert valid.tolist() == [[True, True, True, False]]
    d = np.abs(np.log(0.5) - np.log([0.3, 0.5, 0.8]))  # 0.5108, 0, 0.4700
    d = (d - d.min()) / (d.max() - d.min())  # min-max over the filled slots: 1, 0, 0.9201
    expected = np.exp(-d) / np.exp(-d).sum()
    np.testing.assert_allclose(w[0, :3], expected, rtol=1e-5)
    assert w[0, 3] == 0.0
    np.testing.assert_allclose(expected, [0.2083, 0.5661, 0.2256], atol=1e-4)  # the hand-computed figures


# ------------------------------------------------------------------------------------ IoU and NMS

def test_iou_matrix_by_hand():
    a = np.array([[0, 0, 10, 10], [5, 5, 15, 15]], dtype=float)
    b = np.array([[0, 0, 10, 10], [10, 0, 20, 10], [20, 20, 30, 30], [2, 2, 6, 8]], dtype=float)
    expected = np.array([
        [1.0, 0.0, 0.0, 24 / 100],  # identical; touching; apart; 4x6 inside 10x10
        [25 / 175, 25 / 175, 0.0, 3 / 121],  # 5x5 overlaps of two 10x10; 1x3 of 100 + 24
    ])
    np.testing.assert_allclose(iou_matrix(a, b), expected, rtol=1e-12)
    # the per-pair form agrees on every pair
    ia, ib = np.meshgrid(np.arange(2), np.arange(4), indexing="ij")
    np.testing.assert_allclose(pair_iou(a[ia.ravel()], b[ib.ravel()]), expected.ravel(), rtol=1e-12)


def test_nms_removes_overlaps_of_a_better_box_and_keeps_the_rest():
    boxes = np.array([[0, 0, 10, 10],  # 0.90, IoU 100/105 with box 3: removed
                      [1, 0, 11, 10],  # 0.80, IoU 90/115 with box 3: removed
                      [20, 0, 30, 10],  # 0.70, apart: kept
                      [0, 0, 10, 10.5]], dtype=float)  # 0.95, the best: kept
    scores = np.array([0.9, 0.8, 0.7, 0.95])
    assert nms(boxes, scores, 0.5).tolist() == [2, 3]
    assert nms(boxes, scores, 0.99).tolist() == [0, 1, 2, 3]


def test_nms_keeps_a_box_whose_overlap_equals_the_threshold():
    boxes = np.array([[0, 0, 10, 10], [0, 0, 10, 5]], dtype=float)  # IoU exactly 50 / 100
    assert iou_matrix(boxes[:1], boxes[1:])[0, 0] == 0.5
    assert nms(boxes, np.array([0.9, 0.8]), 0.5).tolist() == [0, 1]
    assert nms(boxes, np.array([0.9, 0.8]), math.nextafter(0.5, 0.0)).tolist() == [0]
