"""The stillness test by evidence (`still_gain_below`): a warp that raises ECC's correlation over the identity
only on a few moving people is a static camera dragged by them; a real camera motion raises it everywhere."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mifkit_plugins.camera import EccCameraMotion, WarpGuard, corner_motion
from test_camera_ecc import bgr, texture

W, H = 640, 480
BACKGROUND = texture(H, W)
PERSON = texture(H, W, seed=3)[:300, :300]  # a large, textured walker that drags ECC on a static camera


def _static_scene(x: int) -> np.ndarray:
    im = BACKGROUND.copy()
    im[100:400, x:x + 300] = PERSON
    return im


def _pair(guard: WarpGuard | None, first: np.ndarray, second: np.ndarray) -> tuple[np.ndarray, EccCameraMotion]:
    est = EccCameraMotion(gauss_filt_size=5, mask_boxes=False, guard=guard)
    est.estimate(bgr(first))
    return est.estimate(bgr(second)), est


def test_a_static_camera_dragged_by_a_walker_gains_little_and_is_taken_as_still():
    raw, _ = _pair(WarpGuard(still_below=0.0), _static_scene(200), _static_scene(208))
    # the walker drags the estimate by more than the 1 px deadband: a magnitude test would let it through
    assert corner_motion(raw, W, H) > 1.0
    out, est = _pair(WarpGuard(still_below=0.0, still_gain_below=0.2), _static_scene(200), _static_scene(208))
    assert est.last_gain is not None and 0.0 <= est.last_gain < 0.1
    np.testing.assert_array_equal(out, np.eye(2, 3))
    assert est.guard is not None and est.guard.still == 1 and est.guard.fallbacks == 0


def test_a_real_camera_shift_gains_a_lot_and_is_kept():
    shift = np.array([[1.0, 0.0, 4.0], [0.0, 1.0, -2.0]])
    moved = cv2.warpAffine(BACKGROUND, shift, (W, H), borderMode=cv2.BORDER_REFLECT)
    out, est = _pair(WarpGuard(still_below=0.0, still_gain_below=0.3), BACKGROUND, moved)
    assert est.last_gain is not None and est.last_gain > 0.9
    assert est.guard is not None and est.guard.still == 0
    np.testing.assert_allclose(out, shift, atol=0.05)


def test_off_by_default_the_gain_is_not_computed_and_warps_are_unchanged(monkeypatch):
    from mifkit_plugins.camera import EccParams

    assert EccParams().still_gain_below == 0.0 and WarpGuard().still_gain_below == 0.0
    reference, _ = _pair(WarpGuard(still_below=0.0), _static_scene(200), _static_scene(208))

    def no_compute_ecc(*args, **kwargs):
        raise AssertionError("computeECC called with the gain test off")

    monkeypatch.setattr(cv2, "computeECC", no_compute_ecc)
    out, est = _pair(WarpGuard(still_below=0.0), _static_scene(200), _static_scene(208))
    assert est.last_gain is None
    np.testing.assert_array_equal(out, reference)
    assert not np.array_equal(out, np.eye(2, 3))  # the dragged warp, as estimated


def test_gain_is_passed_to_the_guard_only_where_known():
    pan = np.array([[1.0, 0.0, 3.0], [0.0, 1.0, 0.0]])
    guard = WarpGuard(still_gain_below=0.2)
    np.testing.assert_array_equal(guard(pan, W, H, None, None), pan)  # gain unknown: not tested
    np.testing.assert_array_equal(guard(pan, W, H, None, None, gain=0.5), pan)
    np.testing.assert_array_equal(guard(pan, W, H, None, None, gain=0.19), np.eye(2, 3))
    np.testing.assert_array_equal(guard(pan, W, H, None, None, gain=-0.05), np.eye(2, 3))
    assert guard.still == 2
    off = WarpGuard()
    np.testing.assert_array_equal(off(pan, W, H, None, None, gain=0.0), pan)  # 0: the test is off


def test_gain_uses_the_masks_ecc_used():
    """With `mask_boxes`, cc0 is taken over the pixels both masks keep: the masked walker cannot lower it."""
    boxes = np.array([[200.0, 100.0, 508.0, 400.0]] * 3)
    est = EccCameraMotion(gauss_filt_size=5, mask_boxes=True, guard=WarpGuard(still_gain_below=0.2))
    est.estimate(bgr(_static_scene(200)), boxes)
    out = est.estimate(bgr(_static_scene(208)), boxes)
    # masked, the background is all ECC sees: cc0 is 1 up to rounding, the gain (near) 0, the frame still
    # (without eroding the masks as ECC does, the blur carries the walker into the kept pixels: gain 1.0002)
    assert est.last_gain is not None and abs(est.last_gain) < 0.05
    np.testing.assert_array_equal(out, np.eye(2, 3))  # masked, ECC itself finds the identity here


@pytest.mark.parametrize("bad", [-0.1, 1.0, 1.5, float("nan")])
def test_still_gain_below_is_validated(bad):
    from mifkit.errors import MifkitError
    from mifkit.params import build_params
    from mifkit_plugins.camera import EccParams

    with pytest.raises(ValueError, match="still_gain_below"):
        WarpGuard(still_gain_below=bad)
    if bad == bad:  # NaN is refused by the guard; the parameter parser has its own message for it
        with pytest.raises(MifkitError):
            build_params(EccParams, {"still_gain_below": bad}, prefix="camera.params")


def test_ecc_stage_passes_still_gain_below():
    from mifkit.params import build_params
    from mifkit.stages import SequenceInfo
    from mifkit_plugins.camera import EccCamera, EccParams

    params = build_params(EccParams, {"still_gain_below": 0.15}, prefix="camera.params")
    guard = EccCamera(params, SequenceInfo("SYN", 30.0, 3, W, H)).ecc.guard
    assert guard is not None and guard.still_gain_below == 0.15
