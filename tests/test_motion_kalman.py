"""The batched Kalman filter against filterpy, and the camera-aware priors on synthetic warps."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from mifkit.stages import Frame, SequenceInfo
from mifkit_plugins.motion.boxes import EccMotion
from mifkit_plugins.motion.kalman import KalmanEccMotion, KalmanMotion, KalmanParams, MIMotion, MIParams
from mifkit_plugins.motion.kalman_core import NDIM, BatchKalman, boxes_to_z, state_to_boxes, transition
from mifkit.geometry import warp_boxes
from mifkit_plugins.motion.warp import intension, state_warp

SEQ = SequenceInfo("SYN-01", 30.0, 100, 1920, 1080)


def frame(index: int, warp: np.ndarray | None = None) -> Frame:
    f = Frame(index, SEQ, None)
    f.camera_warp = warp
    return f


def similarity(scale: float, angle: float, tx: float, ty: float) -> np.ndarray:
    c, s = scale * math.cos(angle), scale * math.sin(angle)
    return np.array([[c, -s, tx], [s, c, ty]])


@pytest.mark.parametrize("alpha", [1.0, 1.2, 1.5])
def test_matches_filterpy_over_random_predicts_and_updates(alpha):
    rng = np.random.default_rng(7)
    dt = 0.15
    kf = BatchKalman(dt, alpha, 1 / 20, 1 / 160, 1 / 20, 10 / 160)
    boxes = np.array([[100.0, 200.0, 150.0, 320.0], [800.0, 400.0, 830.0, 480.0], [5.0, 5.0, 40.0, 90.0]])
    mean, cov = kf.initiate(boxes)
    refs = []
    for i in range(len(boxes)):
        ref = KalmanFilter(dim_x=8, dim_z=4)
        ref.F = transition(dt)
        ref.H = np.hstack([np.eye(4), np.zeros((4, 4))])
        ref.x = mean[i].copy()
        ref.P = cov[i].copy()
        ref.alpha = math.sqrt(alpha)  # filterpy squares it: P = alpha**2 F P F^T + Q
        refs.append(ref)
    for _step in range(60):
        for ref in refs:  # Q from the state before the prediction, like BatchKalman
            ref.Q = kf.process_noise(ref.x[None, :])[0]
        mean, cov = kf.predict(mean, cov)
        for ref in refs:
            ref.predict()
        np.testing.assert_allclose(mean, np.stack([r.x for r in refs]), rtol=1e-9, atol=1e-7)
        np.testing.assert_allclose(cov, np.stack([r.P for r in refs]), rtol=1e-9, atol=1e-7)
        rows = np.flatnonzero(rng.random(len(boxes)) < 0.7)
        if len(rows) == 0:
            continue
        z = mean[rows, :NDIM] + rng.normal(0.0, 3.0, (len(rows), NDIM))
        for i, zi in zip(rows, z):
            refs[i].R = kf.measurement_noise(refs[i].x[None, :])[0]
            refs[i].update(zi)
        new_mean, new_cov = kf.update(mean[rows], cov[rows], z)
        mean[rows], cov[rows] = new_mean, new_cov
        np.testing.assert_allclose(mean, np.stack([r.x for r in refs]), rtol=1e-8, atol=1e-6)
        np.testing.assert_allclose(cov, np.stack([r.P for r in refs]), rtol=1e-7, atol=1e-6)


def test_filterpy_alpha_is_squared():
    """The reason for sqrt above: filterpy's alpha = 1.2 would inflate by 1.44, not the paper's 1.2."""
    ref = KalmanFilter(dim_x=2, dim_z=1)
    ref.F = np.eye(2)
    ref.P = np.eye(2)
    ref.Q = np.zeros((2, 2))
    ref.alpha = 1.2
    ref.predict()
    assert ref.P[0, 0] == pytest.approx(1.44)


def test_mahalanobis_against_explicit_inverse():
    rng = np.random.default_rng(1)
    kf = BatchKalman(0.15, 1.2, 1 / 20, 1 / 160, 1 / 20, 10 / 160)
    mean, cov = kf.initiate(np.array([[0.0, 0.0, 20.0, 60.0], [50.0, 50.0, 90.0, 160.0]]))
    mean, cov = kf.predict(mean, cov)
    z = mean[[0, 1, 1], :4] + rng.normal(0, 2, (3, 4))
    got = kf.mahalanobis(mean, cov, np.array([0, 1, 1]), z)
    S = kf.innovation(mean, cov)
    want = [(z[p] - mean[t, :4]) @ np.linalg.inv(S[t]) @ (z[p] - mean[t, :4]) for p, t in enumerate([0, 1, 1])]
    np.testing.assert_allclose(got, want, rtol=1e-10)


def test_box_state_round_trip():
    boxes = np.array([[1.0, 2.0, 11.0, 32.0], [-5.0, 0.0, 5.0, 8.0]])
    np.testing.assert_allclose(state_to_boxes(boxes_to_z(boxes)), boxes)


# ---------------------------------------------------------------------------- warps


def test_pure_translation_moves_a_static_box_exactly():
    A = np.array([[1.0, 0.0, 12.5], [0.0, 1.0, -3.0]])
    box = np.array([[100.0, 200.0, 140.0, 300.0]])
    want = box + [12.5, -3.0, 12.5, -3.0]
    ecc = EccMotion(None, SEQ)
    st = ecc.init_state(box, frame(1))
    ecc.predict(st, frame(2, A))
    np.testing.assert_allclose(ecc.boxes(st), want)
    for cls, params in ((KalmanEccMotion, KalmanParams()), (MIMotion, MIParams())):
        m = cls(params, SEQ)
        st = m.init_state(box, frame(1))  # zero initial velocity: only the warp moves it
        m.predict(st, frame(2, A))
        np.testing.assert_allclose(m.boxes(st), want, atol=1e-9)


def test_state_warp_matches_box_warp_and_moves_covariance():
    A = similarity(1.02, 0.01, 4.0, -2.0)
    boxes = np.array([[100.0, 200.0, 140.0, 300.0], [10.0, 20.0, 30.0, 80.0]])
    J, b = state_warp(A)
    s = np.zeros((2, 8))
    s[:, :4] = boxes_to_z(boxes)
    s[:, 4:] = [[1.0, 2.0, 0.1, 0.2], [-1.0, 0.5, 0.0, 0.0]]
    moved = s @ J.T + b
    np.testing.assert_allclose(state_to_boxes(moved), warp_boxes(boxes, A), atol=1e-9)
    np.testing.assert_allclose(moved[:, 4:6], s[:, 4:6] @ A[:, :2].T, atol=1e-12)  # velocity: linear part only
    # kalman_ecc prior = J (alpha F P F^T + Q) J^T
    m = KalmanEccMotion(KalmanParams(), SEQ)
    st = m.init_state(boxes, frame(1))
    P0, x0 = m.full_covariance(st).copy(), st["mean"].copy()
    m.predict(st, frame(2, A))
    F = transition(m.params.dt)
    Q = m.kf.process_noise(x0)
    want = J @ (m.params.alpha * F @ P0 @ F.T + Q) @ J.T
    np.testing.assert_allclose(m.full_covariance(st), want, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(st["mean"], x0 @ F.T @ J.T + b, atol=1e-9)


def test_intension_of_identity_is_zero_and_grows_with_motion():
    I = np.eye(2, 3)
    for mode in ("pixels", "image", "none"):
        assert intension(I, mode, 1920, 1080) == pytest.approx(0.0, abs=1e-12)
    shift = np.array([[1.0, 0.0, 10.0], [0.0, 1.0, 0.0]])
    assert intension(shift, "pixels") == pytest.approx(1 - 2 / (math.sqrt(2) * math.sqrt(102)))
    assert intension(shift, "image", 1920, 1080) < 1e-4
    assert intension(shift, "none") == pytest.approx(0.0, abs=1e-12)
    assert intension(similarity(1.0, 0.2, 0, 0), "none") == pytest.approx(1 - math.cos(0.2))


def test_mi_with_identity_warp_is_kalman():
    rng = np.random.default_rng(3)
    boxes = np.array([[100.0, 200.0, 140.0, 300.0], [500.0, 100.0, 560.0, 260.0]])
    k = KalmanMotion(KalmanParams(), SEQ)
    mi = MIMotion(MIParams(), SEQ)
    sk, sm = k.init_state(boxes, frame(1)), mi.init_state(boxes, frame(1))
    for f in range(2, 20):
        k.predict(sk, frame(f))
        mi.predict(sm, frame(f, np.eye(2, 3)))
        np.testing.assert_allclose(sm["mean"], sk["mean"], atol=1e-9)
        np.testing.assert_allclose(sm["cov"], sk["cov"], rtol=1e-10, atol=1e-9)
        z = k.boxes(sk) + rng.normal(0, 1.5, (2, 4))
        rows = np.array([0, 1])
        k.update(sk, rows, z, frame(f))
        mi.update(sm, rows, z, frame(f))


def test_mi_transition_uses_dt_plus_ic():
    A = np.array([[1.0, 0.0, 10.0], [0.0, 1.0, 0.0]])
    mi = MIMotion(MIParams(), SEQ)
    st = mi.init_state(np.array([[100.0, 100.0, 120.0, 160.0]]), frame(1))
    st["mean"][0, 4:] = [2.0, 0.0, 0.0, 0.0]  # moving right
    x0 = st["mean"].copy()
    mi.predict(st, frame(2, A))
    ic = intension(A, "pixels")
    assert ic > 0.5
    assert st["mean"][0, 0] == pytest.approx(x0[0, 0] + (0.15 + ic) * 2.0 + 10.0)
    mi_none = MIMotion(MIParams(ic_translation="none"), SEQ)  # no rotation/zoom: Ic = 0 -> plain dt
    st = mi_none.init_state(np.array([[100.0, 100.0, 120.0, 160.0]]), frame(1))
    st["mean"][0, 4:] = [2.0, 0.0, 0.0, 0.0]
    mi_none.predict(st, frame(2, A))
    assert st["mean"][0, 0] == pytest.approx(x0[0, 0] + 0.15 * 2.0 + 10.0)


def test_update_reuses_the_frames_innovation_inverse():
    """distance() then update() in one frame must give the same posterior as a fresh update."""
    boxes = np.array([[100.0, 200.0, 140.0, 300.0], [500.0, 100.0, 560.0, 260.0]])
    from mifkit.stages import Candidates, Detections

    a, b = KalmanMotion(KalmanParams(), SEQ), KalmanMotion(KalmanParams(), SEQ)
    sa, sb = a.init_state(boxes, frame(1)), b.init_state(boxes, frame(1))
    a.predict(sa, frame(2))
    b.predict(sb, frame(2))
    dets = Detections(boxes + 2.0, np.ones(2))
    a.distance(sa, Candidates.dense(2, 2), dets)
    a.update(sa, np.array([1]), dets.boxes[[1]], frame(2))
    b.update(sb, np.array([1]), dets.boxes[[1]], frame(2))
    np.testing.assert_allclose(sa["mean"], sb["mean"])
    np.testing.assert_allclose(sa["cov"], sb["cov"])


def run_filter(m, boxes, warps, seed):
    rng = np.random.default_rng(seed)
    st = m.init_state(boxes, frame(1))
    out = []
    from mifkit.stages import Candidates, Detections

    for f, A in enumerate(warps, start=2):
        m.predict(st, frame(f, A))
        dets = Detections(m.boxes(st) + rng.normal(0, 2.0, (len(boxes), 4)), np.ones(len(boxes)))
        d = m.distance(st, Candidates.dense(len(boxes), len(boxes)), dets)
        rows = np.flatnonzero(rng.random(len(boxes)) < 0.6)
        if len(rows):
            m.update(st, rows, dets.boxes[rows], frame(f))
        out.append((st["mean"].copy(), m.full_covariance(st).copy(), d))
    return out


@pytest.mark.parametrize("cls, params", [(KalmanMotion, KalmanParams()), (KalmanEccMotion, KalmanParams()),
                                         (MIMotion, MIParams())])
def test_compact_form_equals_the_full_filter_and_switches_on_affine_warps(cls, params):
    rng = np.random.default_rng(11)
    boxes = np.array([[100.0, 200.0, 140.0, 300.0], [500.0, 100.0, 560.0, 260.0], [900.0, 500.0, 930.0, 580.0]])
    warps = [similarity(1 + rng.normal(0, 0.01), rng.normal(0, 0.01), *rng.normal(0, 5, 2)) for _ in range(25)]
    affine = similarity(1.0, 0.01, 3.0, 1.0)
    affine[0, 1] += 0.02  # shear: not a similarity
    warps[15] = affine
    fast, full = cls(params, SEQ), cls(params, SEQ)
    full.use_full_covariance()
    a = run_filter(fast, boxes, warps, 2)
    b = run_filter(full, boxes, warps, 2)
    assert not fast.compact or cls is KalmanMotion  # kalman ignores warps: stays compact
    for (ma, pa, da), (mb, pb, db) in zip(a, b):
        np.testing.assert_allclose(ma, mb, rtol=1e-9, atol=1e-7)
        np.testing.assert_allclose(pa, pb, rtol=1e-9, atol=1e-7)
        np.testing.assert_allclose(da, db, rtol=1e-8)


def test_warped_transition_is_J_times_F():
    from mifkit_plugins.motion.warp import warped_transition

    A = np.array([[1.01, 0.02, 5.0], [-0.03, 0.98, -2.0]])
    for step in (0.15, 0.9):
        G, b = warped_transition(A, step)
        J, bj = state_warp(A)
        np.testing.assert_allclose(G, J @ transition(step), atol=1e-15)
        np.testing.assert_allclose(b, bj)
