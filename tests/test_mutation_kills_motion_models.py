"""Motion stages' wiring that the filter-level tests (tests/test_motion_kalman.py builds BatchKalman
itself) left open: each KalmanMotion parameter reaches its own slot of the filter, and MIMotion's
stats sum Ic over the frames that had a camera warp. Surviving mutants of scripts/mutation_testing.py
motion: a dropped constructor argument shifted the rest by one, unseen while std_position and
std_velocity share their default 1/160."""

from __future__ import annotations

import numpy as np
import pytest

from mifkit.stages import Frame, SequenceInfo
from mifkit_plugins.motion.kalman import KalmanMotion, KalmanParams, MIMotion, MIParams

SEQ = SequenceInfo("wide", 30.0, 100, 1920, 1080)
WARP = np.array([[0.98, -0.05, 24.0], [0.05, 0.98, -9.0]])


def test_every_kalman_parameter_reaches_the_filter():
    params = KalmanParams(dt=0.2, alpha=1.1, std_position=0.011, std_velocity=0.013, std_measurement=0.17,
                          std_init_velocity=0.019, init_position_factor=2.3)
    kf = KalmanMotion(params, SEQ).kf
    assert (kf.dt, kf.alpha, kf.std_position, kf.std_velocity, kf.std_measurement, kf.std_init_velocity,
            kf.init_position_factor) == (0.2, 1.1, 0.011, 0.013, 0.17, 0.019, 2.3)
    np.testing.assert_array_equal(kf.q_unit, [0.011 ** 2] * 4 + [0.013 ** 2] * 4)
    assert kf.r_unit == 0.17 ** 2


def test_mi_stats_sum_ic_over_the_frames_with_a_warp():
    motion = MIMotion(MIParams(ic_gain=0.5), SEQ)
    assert motion.stats() == {"ic_sum": 0.0, "ic_frames": 0}
    frame = Frame(1, SEQ, None)
    assert motion.prior_model(frame) == (motion.params.dt, None)  # no warp: no Ic, not counted
    ic = motion.intension(WARP)
    assert 0 < ic < 1
    for index in (2, 3, 4):
        frame = Frame(index, SEQ, None)
        frame.camera_warp = WARP * (1.0 if index < 4 else 0.0) + (0.0 if index < 4 else np.eye(2, 3))
        dt, warp = motion.prior_model(frame)
        assert warp is frame.camera_warp
        assert dt == pytest.approx(motion.params.dt + (ic if index < 4 else 0.0), abs=1e-15)
    stats = motion.stats()
    assert stats["ic_frames"] == 3
    assert stats["ic_sum"] == pytest.approx(2 * ic, rel=1e-12)  # the identity warp of frame 4 adds 0


def test_box_state_is_a_float_copy_of_the_detections():
    from mifkit_plugins.motion.boxes import EccMotion
    motion = EccMotion(EccMotion.Params(), SEQ)
    given = np.array([[1, 2, 11, 22], [5, 6, 15, 26]], dtype=np.int32)
    state = motion.init_state(given, Frame(1, SEQ, None))
    assert state["box"].dtype == np.float64
    motion.update(state, np.array([1]), np.array([[7.5, 8.0, 17.0, 28.0]]), Frame(2, SEQ, None))
    assert state["box"].tolist() == [[1, 2, 11, 22], [7.5, 8.0, 17.0, 28.0]]
    assert given.tolist() == [[1, 2, 11, 22], [5, 6, 15, 26]]  # the caller's array is not the state
    floats = given.astype(np.float64)
    state = motion.init_state(floats, Frame(1, SEQ, None))
    motion.update(state, np.array([0]), np.array([[0.0, 0.0, 1.0, 1.0]]), Frame(2, SEQ, None))
    assert floats[0].tolist() == [1, 2, 11, 22]


def test_noise_scales_with_the_squared_box_height():
    from mifkit_plugins.motion.kalman_core import BatchKalman

    kf = BatchKalman(0.15, 1.2, 0.011, 0.013, 0.17, 0.019)
    mean = np.zeros((3, 8))
    mean[:, 3] = [50.0, 0.5, 2.0]  # heights; below 1 px counts as 1
    h2 = np.array([2500.0, 1.0, 4.0])
    np.testing.assert_allclose(kf.process_noise(mean), h2[:, None, None] * kf.Q_unit, rtol=1e-15)
    np.testing.assert_allclose(kf.measurement_noise(mean), (h2 * 0.17 ** 2)[:, None, None] * np.eye(4), rtol=1e-15)


def test_a_step_other_than_dt_moves_by_that_step_in_both_backends():
    # MI predicts with dt + Ic: the transition of that step, not the filter's F of dt
    from mifkit_plugins.motion.kalman_core import BatchKalman, CompactCovariance, FullCovariance, transition

    kf = BatchKalman(0.15, 1.2, 0.011, 0.013, 0.17, 0.019)
    compact, full = CompactCovariance(kf), FullCovariance(kf)
    boxes = np.array([[10.0, 20.0, 50.0, 120.0], [200.0, 40.0, 230.0, 110.0]])
    mean_c, cov_c = compact.initiate(boxes)
    mean_f, cov_f = full.initiate(boxes)
    mean_c[:, 4:] = mean_f[:, 4:] = [[3.0, -2.0, 0.5, 1.0], [-4.0, 1.0, 0.0, -0.5]]  # velocities
    for step in (0.15, 0.4):
        expected = mean_f @ transition(step).T
        np.testing.assert_allclose(compact.predict(mean_c, cov_c, step, None)[0], expected, rtol=1e-12)
        new_mean, new_cov = full.predict(mean_f, cov_f, step, None)
        np.testing.assert_allclose(new_mean, expected, rtol=1e-12)
        np.testing.assert_allclose(new_cov, kf.predict(mean_f, cov_f, transition(step))[1], rtol=1e-12)
    assert not np.allclose(transition(0.4), kf.F)
