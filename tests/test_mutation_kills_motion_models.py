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


def test_similarity_scale_reads_the_linear_part_not_the_translation():
    from mifkit_plugins.motion.kalman_core import similarity_scale
    c, s = 2.0 * np.cos(0.5), 2.0 * np.sin(0.5)
    assert similarity_scale(np.array([[c, -s, 7.0], [s, c, -3.0], [0, 0, 1]])) == pytest.approx(2.0, abs=1e-12)
    # a shear whose translation a02 happens to equal -a10: not a similarity
    assert similarity_scale(np.array([[1.0, 0.3, -0.2], [0.2, 1.0, 4.0], [0, 0, 1]])) is None


def test_intension_at_a_warp_vector_of_norm_one_and_zero_and_an_unknown_mode():
    from mifkit_plugins.motion.warp import intension
    one = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # |W| = 1 exactly: Ic = 1 - 1 / sqrt(2)
    assert intension(one, "pixels") == 1.0 - 1.0 / np.sqrt(2.0)
    assert intension(np.zeros((2, 3)), "pixels") == 1.0  # no warp vector at all: orthogonal to R by convention
    with pytest.raises(ValueError) as info:
        intension(WARP, "metres")
    assert str(info.value) == "unknown translation scaling 'metres'"


def _ego(**kwargs):
    from mifkit_plugins.motion.boxes import EgoMotion, EgoParams
    return EgoMotion(EgoParams(**kwargs), SequenceInfo("S", 30.0, 10, 640, 480))


def test_solve_boxes_against_the_closed_form_for_horizontal_epipolar_lines():
    # F maps (x, y) to the line -y' + y + c = 0 (normal (0, -1), already of unit length): the corners move down
    # by c. x stays; y1', y2' shift by d minimising 4 (d - c)^2 + 2 stay d^2 (the shape term is 0 at
    # equal shifts), d = 2c / (2 + stay). A scale on F changes nothing: the lines are normalised.
    c, stay = 6.0, 0.01
    F = 7.5 * np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, c]])
    boxes = np.array([[10.0, 100.0, 20.0, 200.0], [300.0, 50.0, 380.0, 90.0]])
    d = 2.0 * c / (2.0 + stay)
    np.testing.assert_allclose(_ego(stay_weight=stay).solve_boxes(boxes, F), boxes + [0.0, d, 0.0, d], atol=1e-9)


def test_solve_boxes_keeps_the_old_box_where_the_solution_is_degenerate():
    shift = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 6.0]])  # y' = y + 6
    d = 12.0 / 2.01
    boxes = np.array([[10.0, 100.0, 20.0, 200.0],  # x2 below y1: an ordinary box, it moves
                      [50.0, 50.0, 50.0, 90.0],  # zero width: x2' = x1', kept
                      [30.0, 100.0, 70.0, 100.0],  # zero height: y2' = y1', kept
                      [np.nan, 1.0, 2.0, 3.0]])  # no finite solution: kept (NaN), the others still move
    # without the shape term the normal equations are diagonal: equal corners solve to bitwise equal sides
    out = _ego(shape_weight=0.0).solve_boxes(boxes, shift)
    np.testing.assert_allclose(out[0], boxes[0] + [0.0, d, 0.0, d], atol=1e-9)
    np.testing.assert_array_equal(out[1:], boxes[1:])
    # lines x' = 300 - x with no shape term: x1' and x2' cross (only x is degenerate), so the box stays
    mirror = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [1.0, 0.0, -300.0]])
    flipped = np.array([[100.0, 100.0, 120.0, 200.0]])
    np.testing.assert_array_equal(_ego(shape_weight=0.0).solve_boxes(flipped, mirror), flipped)


class _FakeCv2:
    """Stand-in for cv2 in `EgoMotion.fundamental`: N corners, `tracked` of them followed, `inliers` of them
    RANSAC inliers, and a record of the arguments, so each check's boundary is set exactly (OpenCV's own
    results on rendered images only reach them by chance)."""

    FM_RANSAC = 8

    def __init__(self, n=20, tracked=20, inliers=20, F_shape=(3, 3)):
        self.n, self.tracked, self.inliers, self.F_shape = n, tracked, inliers, F_shape
        self.calls = {}

    def goodFeaturesToTrack(self, image, maxCorners, qualityLevel, minDistance, blockSize=3):  # noqa: N802, N803
        self.calls["gftt"] = (maxCorners, qualityLevel, minDistance, blockSize)
        return np.arange(2 * self.n, dtype=np.float32).reshape(-1, 1, 2)

    def calcOpticalFlowPyrLK(self, prev, cur, pts, nxt):  # noqa: N802
        status = (np.arange(len(pts)) < self.tracked).astype(np.uint8).reshape(-1, 1)
        return pts + np.float32(1.0), status, None

    def findFundamentalMat(self, p0, p1, method, threshold, confidence=0.99):  # noqa: N802
        self.calls["fm"] = (p0, p1, method, threshold, confidence)
        mask = (np.arange(len(p0)) < self.inliers).astype(np.uint8).reshape(-1, 1)
        return (None if self.F_shape is None else np.ones(self.F_shape)), mask


def _fundamental_with(monkeypatch, fake, **params):
    import mifkit_plugins.motion.boxes as boxes_module
    monkeypatch.setattr(boxes_module, "cv2", fake)
    ego = _ego(**params)
    gray = np.zeros((8, 8), np.uint8)
    first, second = ego.fundamental(gray, gray), ego.fundamental(gray, gray)  # twice: the counters add up
    assert (first is None) == (second is None)
    return first, (ego.estimates, ego.failures)


@pytest.mark.parametrize("counts, ok", [
    (dict(n=20), True),  # exactly min_inliers corners, all followed, all inliers: enough
    (dict(n=19, tracked=19, inliers=19), False),  # one corner short
    (dict(tracked=19), False),  # one followed corner short
    (dict(inliers=19), False),  # one inlier short
    (dict(F_shape=(9, 3)), False),  # three solutions (7-point): not one F
    (dict(F_shape=None), False),  # no F
])
def test_fundamental_min_inliers_boundaries_and_failure_count(monkeypatch, counts, ok):
    fake = _FakeCv2(**counts)
    F, counted = _fundamental_with(monkeypatch, fake, min_inliers=20)
    assert (F is not None) == ok
    assert counted == (2, 0 if ok else 2)


def test_fundamental_passes_its_parameters_and_scales_points_by_pixel_centres(monkeypatch):
    fake = _FakeCv2(n=10, tracked=10, inliers=10)
    _fundamental_with(monkeypatch, fake, min_inliers=8, downscale=2, max_corners=77, quality_level=0.05,
                      min_distance=3.0, ransac_threshold=1.5)
    assert fake.calls["gftt"] == (77, 0.05, 3.0, 3)
    p0, p1, method, threshold, confidence = fake.calls["fm"]
    assert (method, threshold, confidence) == (_FakeCv2.FM_RANSAC, 1.5, 0.99)
    working = np.arange(20, dtype=np.float64).reshape(-1, 2)
    # a working pixel's centre (u + 0.5) is full-resolution pixel centre 2 (u + 0.5) - 0.5
    np.testing.assert_array_equal(p0, 2.0 * working + 0.5)
    np.testing.assert_array_equal(p1, 2.0 * (working + 1.0) + 0.5)
    assert p0.dtype == np.float64 and p1.dtype == np.float64
