"""ECC that fails safe: warps a pedestrian camera cannot make, or that the detections contradict, are
replaced for that frame by the identity or the last trusted warp, and counted in the stats."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import ROOT
from mifkit_plugins.camera import EccCameraMotion, WarpGuard, warp_plausibility
from test_camera_ecc import bgr, similarity, texture

W, H = 640, 480
PEOPLE = np.array([[100, 200, 140, 300], [300, 180, 345, 290], [500, 220, 535, 320], [50, 50, 80, 120.0]])


def test_plausibility_measures():
    zoom, aniso, rot, shift = warp_plausibility(similarity(1.02, 1.5, 0.0, 0.0), W, H)
    assert zoom == pytest.approx(0.02) and aniso == pytest.approx(0.0, abs=1e-12)
    assert rot == pytest.approx(1.5) and shift > 0  # a rotation about the top-left corner moves the centre
    sheared = np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.0]])
    assert warp_plausibility(sheared, W, H)[1] > 0.05
    assert warp_plausibility(similarity(1, 0, 64.0, 0.0), W, H)[3] == pytest.approx(0.1)


@pytest.mark.parametrize("bad, counter", [
    (similarity(1.2, 0.0, 0.0, 0.0), "implausible"),  # 20 % zoom in one frame
    (similarity(1.0, 10.0, 0.0, 0.0), "implausible"),  # 10 degrees
    (np.array([[1.0, 0.2, 0.0], [0.0, 1.0, 0.0]]), "implausible"),  # shear
    (similarity(1.0, 0.0, 200.0, 0.0), "implausible"),  # a third of the width
    (similarity(1.0, 0.0, 45.0, 0.0), "disagreements"),  # plausible, but every box would leave its person
    (None, "failed"),  # ECC did not converge
])
@pytest.mark.parametrize("fallback", ["identity", "previous"])
def test_untrusted_warps_fall_back(bad, counter, fallback):
    guard = WarpGuard(fallback=fallback)
    good = similarity(1.0, 0.2, 3.0, -1.0)
    out = guard(good, W, H, PEOPLE, warp_boxes_of(PEOPLE, good))
    np.testing.assert_array_equal(out, good)  # trusted: returned as estimated
    out = guard(bad, W, H, PEOPLE, PEOPLE)  # the people stayed where they were
    np.testing.assert_array_equal(out, good if fallback == "previous" else np.eye(2, 3))
    assert getattr(guard, counter) == 1 and guard.fallbacks == 1


def warp_boxes_of(boxes, A):
    from mifkit.geometry import warp_boxes

    return warp_boxes(boxes, A)


def test_previous_warp_is_repeated_a_bounded_number_of_times():
    guard = WarpGuard(fallback="previous", max_repeat=2)
    pan = similarity(1.0, 0.0, 4.0, 0.0)
    guard(pan, W, H, None, None)
    outs = [guard(None, W, H, None, None) for _ in range(3)]
    np.testing.assert_array_equal(outs[0], pan)
    np.testing.assert_array_equal(outs[1], pan)
    np.testing.assert_array_equal(outs[2], np.eye(2, 3))  # after max_repeat, a still camera is assumed
    guard.reset()
    np.testing.assert_array_equal(guard(None, W, H, None, None), np.eye(2, 3))  # nothing trusted yet


def test_agreement_needs_enough_boxes_and_accepts_a_real_camera_move():
    guard = WarpGuard()
    shift = similarity(1.0, 0.0, 45.0, 0.0)
    assert not guard.agrees(shift, PEOPLE, PEOPLE)
    assert guard.agrees(shift, PEOPLE, warp_boxes_of(PEOPLE, shift))  # the boxes moved with the camera
    assert guard.agrees(shift, PEOPLE[:2], PEOPLE[:2])  # too few boxes to judge
    assert WarpGuard(max_iou_drop=1.0).agrees(shift, PEOPLE, PEOPLE)  # check disabled


def test_estimator_with_guard_rejects_a_converged_but_contradicted_warp():
    """A real 8 px pan is trusted; the same pan while the detections say nothing moved is not."""
    big = texture(H + 100, W + 100)
    prev, cur = big[50:50 + H, 50:50 + W], big[50:50 + H, 58:58 + W]  # content moves 8 px left
    true = similarity(1.0, 0.0, -8.0, 0.0)
    moved = warp_boxes_of(PEOPLE, true)
    ecc = EccCameraMotion(downscale=2, guard=WarpGuard())
    ecc.estimate(bgr(prev), PEOPLE)
    est = ecc.estimate(bgr(cur), moved)
    assert np.abs(est - true).max() < 0.3 and ecc.guard.fallbacks == 0
    ecc.reset()
    ecc.estimate(bgr(prev), PEOPLE)
    est = ecc.estimate(bgr(cur), PEOPLE)
    np.testing.assert_array_equal(est, np.eye(2, 3))
    assert ecc.guard.disagreements == 1 and ecc.guard.fallbacks == 1
    unguarded = EccCameraMotion(downscale=2)
    unguarded.estimate(bgr(prev), PEOPLE)
    assert np.abs(unguarded.estimate(bgr(cur), PEOPLE) - true).max() < 0.3  # without a guard: taken as is


def test_run_reports_the_guard_counts(cli, tmp_path):
    from test_camera_cache import FRAMES, short_sequence

    seq = short_sequence(tmp_path)
    args = ("run", ROOT / "pipelines" / "kalman_ecc.yaml", "--data", seq, "--set", "camera.use=ecc", "--quiet")
    code, out, err = cli(*args, "--out", tmp_path / "a")
    assert code == 0, err
    for key in ("ecc_implausible", "ecc_disagreements", "ecc_fallbacks"):
        assert f"camera.{key}: " in out
    assert f"camera.ecc_calls: {FRAMES}" in out
    code, _, err = cli(*args, "--set", "camera.params.fallback=sideways", "--out", tmp_path / "b")
    assert code == 2 and "camera.params.fallback" in err and len(err.strip().splitlines()) == 1


def test_sub_threshold_motion_is_taken_as_a_still_camera():
    guard = WarpGuard(still_below=1.0)
    jitter = similarity(1.0, 0.005, 0.3, -0.2)  # corners move < 0.5 px at 640x480
    np.testing.assert_array_equal(guard(jitter, W, H, None, None), np.eye(2, 3))
    pan = similarity(1.0, 0.0, 2.0, 0.0)
    np.testing.assert_array_equal(guard(pan, W, H, None, None), pan)
    assert guard.still == 1 and guard.fallbacks == 0
    np.testing.assert_array_equal(WarpGuard()(jitter, W, H, None, None), jitter)  # 0: kept as estimated
