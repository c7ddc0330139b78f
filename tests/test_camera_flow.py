"""The `flow` camera stage (sparse optical flow + RANSAC): known warps, walking people left out as outliers
where ECC is dragged, failures, determinism, the stage's parameters and stats, and a real moving-camera pair."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from mifkit.errors import MifkitError
from mifkit.params import build_params
from mifkit_plugins.camera import EccCameraMotion, FlowCamera, FlowCameraMotion, FlowParams, WarpGuard, is_identity
from test_camera_ecc import (H, W, against_gmc_reference, bgr, crops, max_corner_error, moving_person_pair,
                             rotation_deg, similarity, texture)

DATA = Path(__file__).parent / "data" / "camera"


# A 640x480 textured pair warped by a known similarity: the fit recovers it to a few hundredths of a pixel at
# downscale 1-2 (Lucas-Kanade is sub-pixel); the bound is a tenth of a working pixel, far below what a
# direction or scaling mistake would cost (the warp's own size: 5-8 px).
@pytest.mark.parametrize("downscale", [1, 2])
@pytest.mark.parametrize("model, motion", [
    ("similarity", similarity(1.0, 0.5, 6.3, -4.2)),
    ("similarity", similarity(1.01, -0.4, -5.0, 3.5)),
    ("affine", similarity(1.01, -0.4, -5.0, 3.5)),
])
def test_recovers_a_known_warp(downscale, model, motion):
    prev = texture(H, W)
    cur = cv2.warpAffine(prev, motion, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    flow = FlowCameraMotion(downscale=downscale, model=model)
    np.testing.assert_array_equal(flow.estimate(bgr(prev)), np.eye(2, 3))  # no previous frame yet
    est = flow.estimate(bgr(cur))
    assert est.shape == (2, 3) and est.dtype == np.float64
    assert flow.failures == 0 and flow.calls == 2 and flow.last_inliers >= 100
    assert max_corner_error(est, motion) < 0.1 * downscale
    assert abs(rotation_deg(est) - rotation_deg(motion)) < 0.02


def test_each_frame_is_aligned_to_the_previous_one():
    frames = crops(texture(H + 200, W + 200, seed=1), step=(3, -2), n=4)
    flow = FlowCameraMotion()
    warps = [flow.estimate(bgr(f)) for f in frames]
    for k, A in enumerate(warps[1:], start=1):
        np.testing.assert_allclose(A[:, 2], [3.0, -2.0], atol=0.05, err_msg=f"step {k}")
        np.testing.assert_allclose(A[:, :2], np.eye(2), atol=1e-3)


def test_a_walking_person_is_an_outlier_without_any_mask():
    """The person moves (-8, 5) over a background moving (4, -2): RANSAC keeps the background's corners, with
    no mask, where unmasked ECC is dragged or fails (tests/test_camera_ecc.py)."""
    frames, boxes = moving_person_pair()
    flow = FlowCameraMotion(mask_boxes=False)
    flow.estimate(frames[0], boxes[0])
    A = flow.estimate(frames[1], boxes[1])
    np.testing.assert_allclose(A[:, 2], [4, -2], atol=0.05)
    np.testing.assert_allclose(A[:, :2], np.eye(2), atol=1e-3)
    ecc = EccCameraMotion(mask_boxes=False)
    ecc.estimate(frames[0], boxes[0])
    B = ecc.estimate(frames[1], boxes[1])
    assert ecc.failures == 1 or np.abs(B[:, 2] - [4, -2]).max() > 0.5
    masked = FlowCameraMotion(mask_boxes=True)  # masking the person's box gives the same answer
    masked.estimate(frames[0], boxes[0])
    np.testing.assert_allclose(masked.estimate(frames[1], boxes[1])[:, 2], [4, -2], atol=0.05)


def test_a_static_camera_with_a_walking_person_stays_the_identity():
    bg = texture(H, W, seed=11)
    person = cv2.equalizeHist(texture(300, 200, seed=12))
    frames = []
    for k in range(2):
        f = bg.copy()
        f[90 + 4 * k:390 + 4 * k, 220 + 6 * k:420 + 6 * k] = person
        frames.append(bgr(f))
    flow = FlowCameraMotion()
    flow.estimate(frames[0])
    assert is_identity(flow.estimate(frames[1]), tol=1e-3, translation_tol=0.05)


def test_blank_and_unrelated_frames_fail_to_the_identity_and_are_counted():
    frames = crops(texture(H + 200, W + 200, seed=4), step=(3, 3), n=2)
    blank = np.full((H, W, 3), 128, dtype=np.uint8)
    flow = FlowCameraMotion()
    flow.estimate(bgr(frames[0]))
    assert is_identity(flow.estimate(blank)) and flow.failures == 1
    assert is_identity(flow.estimate(bgr(frames[1]))) and flow.failures == 2  # no corner on the blank template
    unrelated = FlowCameraMotion()
    unrelated.estimate(texture(H, W, seed=5))
    assert is_identity(unrelated.estimate(texture(H, W, seed=6)))
    # a few chance agreements among ~900 pairs (21 measured), far under the 10 % a real pair reaches (32-95 %)
    assert unrelated.failures == 1 and unrelated.last_inliers < unrelated.min_inlier_ratio * unrelated.last_pairs
    loose = FlowCameraMotion(min_inlier_ratio=0.0)  # without the ratio the chance fit would be taken
    loose.estimate(texture(H, W, seed=5))
    assert not is_identity(loose.estimate(texture(H, W, seed=6))) and loose.failures == 0


@pytest.mark.parametrize("shape", [(1, 1), (5, 5), (16, 12), (3, 200), (200, 3)])
def test_frames_too_small_for_corners_fail_to_the_identity(shape):
    """Grid cells under 3 px are skipped, so a tiny or sliver frame finds too few corners: a counted failure,
    not an OpenCV error."""
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 255, shape, dtype=np.uint8)
    flow = FlowCameraMotion(guard=WarpGuard())
    flow.estimate(frame)
    np.testing.assert_array_equal(flow.estimate(np.roll(frame, 1, axis=1)), np.eye(2, 3))
    assert flow.failures == 1 and flow.guard.failed == 1


def test_a_failed_frame_gets_the_guards_fallback():
    frames = crops(texture(H + 200, W + 200, seed=4), step=(3, 3), n=2)
    guard = WarpGuard(fallback="previous")
    flow = FlowCameraMotion(guard=guard)
    flow.estimate(bgr(frames[0]))
    A = flow.estimate(bgr(frames[1]))
    np.testing.assert_array_equal(flow.estimate(np.full((H, W, 3), 128, dtype=np.uint8)), A)
    assert guard.failed == 1 and guard.fallbacks == 1


def test_the_same_frames_give_the_same_bytes_on_any_thread_count():
    frames, boxes = moving_person_pair()
    runs = []
    threads = cv2.getNumThreads()
    try:
        for n in (1, 2, 4, 1):
            cv2.setNumThreads(n)
            flow = FlowCameraMotion()
            runs.append([flow.estimate(f, b).tobytes() for f, b in zip(frames, boxes)])
    finally:
        cv2.setNumThreads(threads)
    assert all(r == runs[0] for r in runs)


def test_real_pair_agrees_with_the_gmc_reference():
    """MOT17-05 frames 1 -> 2 (walking camera) against the shared keypoint-based GMC estimate (see the ECC
    test). Measured: 0.36 px at the image centre and 0.66 px mean over the image (ECC: 0.76 and 1.30); inverting
    the warp or dropping the downscale factor would put the centre ~6 px / ~2 px off."""
    _, _, centre_error, mean_error = against_gmc_reference(FlowCameraMotion())
    assert centre_error < 1.0 and mean_error < 1.5


@pytest.mark.parametrize("bad", [{"model": "perspective"}, {"max_corners": 2}, {"quality": 0.0}, {"quality": 1.0},
                                 {"min_distance": 1.0}, {"ransac_threshold": 0.0}, {"min_inliers": 2}])
def test_bad_parameters_are_refused(bad):
    with pytest.raises(ValueError):
        FlowCameraMotion(**bad)
    with pytest.raises(MifkitError) as e:
        build_params(FlowParams, bad, prefix="camera.params")
    assert f"camera.params.{next(iter(bad))}" in str(e.value)


def test_stage_counts_and_guard(tmp_path):
    from mifkit.stages import SequenceInfo

    seq = SequenceInfo(name="s", frame_rate=30.0, width=W, height=H, length=3)
    stage = FlowCamera(build_params(FlowParams, {"downscale": 1.0}, prefix="camera.params"), seq)
    assert stage.flow.guard is not None and stage.flow.guard.still_below == 0.5  # its own default, not ECC's 1 px
    frames = crops(texture(H + 200, W + 200, seed=4), step=(3, 3), n=2)
    stage.flow.estimate(bgr(frames[0]))
    stage.flow.estimate(bgr(frames[1]))
    stage.flow.estimate(np.full((H, W, 3), 128, dtype=np.uint8))
    assert stage.stats() == {"flow_calls": 3, "flow_failures": 1, "flow_implausible": 0, "flow_disagreements": 0,
                             "flow_fallbacks": 1, "flow_still": 0}


def test_run_with_the_flow_stage_reports_its_counts_and_caches_its_warps(cli, tmp_path):
    from test_camera_cache import FRAMES, short_sequence

    root = Path(__file__).resolve().parents[1]
    seq = short_sequence(tmp_path)
    (tmp_path / "cache").mkdir()
    args = ("run", root / "pipelines" / "mi.yaml", "--data", seq, "--set", "camera.use=flow", "--quiet")
    code, out, err = cli(*args, "--out", tmp_path / "a", "--camera-motion", tmp_path / "cache")
    assert code == 0, err
    assert f"camera.flow_calls: {FRAMES}" in out and "camera.flow_failures: 0" in out
    code, out, err = cli(*args, "--out", tmp_path / "b", "--camera-motion", tmp_path / "cache")
    assert code == 0 and ("camera.flow_calls" not in out or "camera.flow_calls: 0" in out)  # read from the cache
    a, b = sorted((tmp_path / "a").glob("*.txt")), sorted((tmp_path / "b").glob("*.txt"))
    assert a and [p.read_bytes() for p in a] == [p.read_bytes() for p in b]
    code, _, err = cli(*args, "--set", "camera.params.ransac_treshold=2", "--out", tmp_path / "c")
    assert code == 2 and "ransac_threshold" in err and len(err.strip().splitlines()) == 1
