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


def _pan(tx: float) -> np.ndarray:
    return similarity(1.0, 0.0, tx, 0.0)  # a translation: every corner moves by |tx|


# A static camera whose estimate walking people drag by 1.2-2.6 px (TUD-Campus: median 1.8, max 2.8 px),
# with single frames above 2 px; every prefix and every 5-frame window has its median below 2 px.
DRAG = [1.4, -1.6, 2.4, 1.3, -1.8, 2.6, 1.5, -1.2, 2.2, 1.7, -1.4, 2.5, 1.6, -1.3, 1.9]
# A slow steady pan of about 2.5 px per frame, with single frames below 2 px.
PAN = [2.5, 2.7, 1.8, 2.4, 2.6, 1.9, 2.5, 2.3, 1.7, 2.6, 2.8, 2.4, 1.8, 2.5, 2.6]


def test_windowed_stillness_keeps_a_dragged_static_camera_still():
    guard = WarpGuard(still_below=1.0, still_window=5, still_window_below=2.0)
    outs = [guard(_pan(t), W, H, None, None) for t in DRAG]
    for out in outs:
        np.testing.assert_array_equal(out, np.eye(2, 3))
    assert guard.still == len(DRAG) and guard.fallbacks == 0
    # the failure the window fixes: a per-frame deadband of 2 px passes exactly the worst-dragged frames
    per_frame = WarpGuard(still_below=2.0)
    passed = [t for t in DRAG if not np.array_equal(per_frame(_pan(t), W, H, None, None), np.eye(2, 3))]
    assert passed == [2.4, 2.6, 2.2, 2.5]


def test_windowed_stillness_passes_a_slow_steady_pan():
    guard = WarpGuard(still_below=1.0, still_window=5, still_window_below=2.0)
    for t in PAN:
        np.testing.assert_array_equal(guard(_pan(t), W, H, None, None), _pan(t))  # also the 1.7-1.9 px frames
    assert guard.still == 0
    per_frame = WarpGuard(still_below=2.0)  # the per-frame deadband at the same bound zeroes the slow frames
    assert sum(np.array_equal(per_frame(_pan(t), W, H, None, None), np.eye(2, 3)) for t in PAN) == 4


def test_stillness_window_is_the_last_n_trusted_warps():
    """Still (0.3 px) for 8 frames, then a 4 px pan: with N = 5 the median flips on the 3rd pan frame
    (3 of the last 5 are pan), not before (the current frame alone would flip on the 1st, the whole
    history on the 9th); failed frames neither enter the window nor push anything out of it."""
    guard = WarpGuard(still_window=5, still_window_below=2.0)  # no per-frame deadband: the window alone
    for _ in range(8):
        np.testing.assert_array_equal(guard(_pan(0.3), W, H, None, None), np.eye(2, 3))
    outs = [guard(_pan(4.0), W, H, None, None)]
    outs.append(guard(None, W, H, None, None))  # ECC failed: the fallback, the window unchanged
    outs += [guard(_pan(4.0), W, H, None, None) for _ in range(4)]
    still = [np.array_equal(o, np.eye(2, 3)) for o in outs]
    assert still == [True, True, True, False, False, False]
    assert guard.still == 8 + 2 and guard.failed == 1 and guard.fallbacks == 1
    # back to still: the pan frames leave the window one by one
    outs = [guard(_pan(0.3), W, H, None, None) for _ in range(4)]
    assert [np.array_equal(o, np.eye(2, 3)) for o in outs] == [False, False, True, True]
    np.testing.assert_array_equal(outs[0], _pan(0.3))  # returned as estimated while the window says "moving"
    guard.reset()  # a new sequence starts with an empty window: a pan is trusted at once
    np.testing.assert_array_equal(guard(_pan(4.0), W, H, None, None), _pan(4.0))


def test_window_off_by_default_and_validated():
    guard = WarpGuard(still_below=1.0)
    assert guard.still_window == 0
    np.testing.assert_array_equal(guard(_pan(1.5), W, H, None, None), _pan(1.5))
    for bad in ({"still_window": -1}, {"still_window": 2.5}, {"still_window": True},
                {"still_window_below": -0.1}, {"still_window_below": float("nan")}):
        with pytest.raises(ValueError, match="still_window"):
            WarpGuard(**bad)


def test_ecc_stage_passes_the_window_settings_and_validates_them():
    from mifkit.errors import MifkitError
    from mifkit.params import build_params
    from mifkit.stages import SequenceInfo
    from mifkit_plugins.camera import EccCamera, EccParams

    assert EccParams().still_window == 0  # the shipped default: off
    params = build_params(EccParams, {"still_window": 7, "still_window_below": 1.5}, prefix="camera.params")
    guard = EccCamera(params, SequenceInfo("SYN", 30.0, 3, W, H)).ecc.guard
    assert guard is not None and (guard.still_window, guard.still_window_below) == (7, 1.5)
    for bad in ({"still_window": -1}, {"still_window_below": -1.0}):
        with pytest.raises(MifkitError):
            build_params(EccParams, bad, prefix="camera.params")


def test_warps_under_the_per_frame_deadband_still_enter_the_window():
    """The window reads every trusted raw warp, also those the per-frame deadband already zeroes: after
    8 still frames (0.3 px, under `still_below`) a 4 px pan needs 3 frames to outvote them, as above."""
    guard = WarpGuard(still_below=1.0, still_window=5, still_window_below=2.0)
    for _ in range(8):
        guard(_pan(0.3), W, H, None, None)
    outs = [guard(_pan(4.0), W, H, None, None) for _ in range(4)]
    assert [np.array_equal(o, np.eye(2, 3)) for o in outs] == [True, True, False, False]
    assert guard.still == 10
