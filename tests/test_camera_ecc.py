"""ECC camera motion: direction convention, full-resolution scaling, frame-to-frame alignment, failures, boxes."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

import mifkit_plugins.camera as ecc_module
from mifkit.geometry import warp_boxes
from mifkit_plugins.camera import EccCameraMotion, auto_downscale, is_identity, warp_points
from mifkit.camera.files import read_camera_motion

DATA = Path(__file__).parent / "data" / "camera"
H, W = 480, 640


def texture(h: int, w: int, seed: int = 0) -> np.ndarray:
    """Blurred noise (fine detail) plus a smooth component (coarse structure), 8-bit."""
    rng = np.random.default_rng(seed)
    fine = cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), 2.0)
    coarse = cv2.resize(rng.random((h // 16, w // 16)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
    x = fine / fine.std() + 0.5 * coarse / coarse.std()
    return np.round(255 * (x - x.min()) / (x.max() - x.min())).astype(np.uint8)


def bgr(gray: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)


def similarity(scale: float, deg: float, tx: float, ty: float) -> np.ndarray:
    c, s = scale * np.cos(np.radians(deg)), scale * np.sin(np.radians(deg))
    return np.array([[c, -s, tx], [s, c, ty]])


def max_corner_error(A: np.ndarray, B: np.ndarray, w: int = W, h: int = H) -> float:
    pts = np.array([[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1], [w / 2, h / 2]], dtype=float)
    return float(np.abs(warp_points(pts, A) - warp_points(pts, B)).max())


def rotation_deg(A: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(A[1, 0] - A[0, 1], A[0, 0] + A[1, 1])))


# A synthetic 640x480 pair warped by a known motion with reflected borders: ECC recovers it to ~0.01 px at
# downscale 1-2 and ~0.1 px at 4. The tolerance is a tenth of a working pixel (0.1 * downscale, full-res px):
# far below what a direction, scaling or half-pixel-convention mistake would cost, above interpolation noise.
@pytest.mark.parametrize("downscale", [1, 2, 4])
@pytest.mark.parametrize("mode, motion", [
    ("euclidean", similarity(1.0, 0.5, 6.3, -4.2)),
    ("affine", similarity(1.01, -0.4, -5.0, 3.5)),
    ("translation", similarity(1.0, 0.0, 7.4, 2.6)),
])
def test_recovers_a_known_warp(downscale, mode, motion):
    prev = texture(H, W)
    cur = cv2.warpAffine(prev, motion, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    ecc = EccCameraMotion(downscale=downscale, warp_mode=mode)
    first = ecc.estimate(bgr(prev))
    np.testing.assert_array_equal(first, np.eye(2, 3))  # no previous frame yet
    est = ecc.estimate(bgr(cur))
    assert est.shape == (2, 3) and est.dtype == np.float64
    assert ecc.failures == 0 and ecc.calls == 2
    assert max_corner_error(est, motion) < 0.1 * downscale
    assert abs(rotation_deg(est) - rotation_deg(motion)) < 0.02
    if mode == "euclidean":
        assert np.isclose(np.linalg.det(est[:, :2]), 1.0, atol=1e-6)


def crops(big: np.ndarray, step: tuple[int, int], n: int, origin=(100, 100)) -> list[np.ndarray]:
    """Frames whose content moves by `step` px per frame (an exact integer shift, no borders)."""
    frames = []
    for k in range(n):
        x0, y0 = origin[0] - k * step[0], origin[1] - k * step[1]
        frames.append(big[y0:y0 + H, x0:x0 + W])
    return frames


def test_each_frame_is_aligned_to_the_previous_one_not_the_first():
    """Constant per-step shift: every step must give the step (3, -2), never the cumulative 2x or 3x."""
    frames = crops(texture(H + 200, W + 200, seed=1), step=(3, -2), n=4)
    ecc = EccCameraMotion()
    warps = [ecc.estimate(bgr(f)) for f in frames]
    np.testing.assert_array_equal(warps[0], np.eye(2, 3))
    for k, A in enumerate(warps[1:], start=1):
        np.testing.assert_allclose(A[:, 2], [3.0, -2.0], atol=0.05, err_msg=f"step {k}")
        np.testing.assert_allclose(A[:, :2], np.eye(2), atol=1e-3)
    assert ecc.failures == 0 and ecc.calls == 4


def test_reset_and_frame_size_change_start_over():
    frames = crops(texture(H + 200, W + 200, seed=2), step=(2, 1), n=3)
    ecc = EccCameraMotion()
    ecc.estimate(frames[0])
    ecc.reset()
    assert is_identity(ecc.estimate(frames[1]))
    np.testing.assert_allclose(ecc.estimate(frames[2])[:, 2], [2, 1], atol=0.05)
    small = cv2.resize(frames[2], (320, 240))
    assert is_identity(ecc.estimate(small))  # different size: nothing to align to, not a failure
    assert ecc.failures == 0 and ecc.effective_downscale == (1.0, 1.0)


def test_grayscale_input_and_buffer_reuse():
    """Grayscale frames work, and a caller overwriting its frame buffer does not corrupt the kept template."""
    frames = crops(texture(H + 200, W + 200, seed=3), step=(-4, 3), n=2)
    ecc = EccCameraMotion(downscale=1)
    buf = frames[0].copy()
    ecc.estimate(buf)
    buf[:] = frames[1]
    np.testing.assert_allclose(ecc.estimate(buf)[:, 2], [-4, 3], atol=0.05)


def test_blank_frames_fail_to_identity_and_are_counted():
    frames = crops(texture(H + 200, W + 200, seed=4), step=(3, 3), n=3)
    blank = np.full((H, W, 3), 128, dtype=np.uint8)
    ecc = EccCameraMotion()
    ecc.estimate(bgr(frames[0]))
    assert is_identity(ecc.estimate(blank))
    assert ecc.failures == 1 and ecc.last_correlation is None
    # the blank frame is now the template, so aligning to it fails too (it was kept, frame 0 was dropped)
    assert is_identity(ecc.estimate(bgr(frames[1])))
    assert ecc.failures == 2
    np.testing.assert_allclose(ecc.estimate(bgr(frames[2]))[:, 2], [3, 3], atol=0.05)
    assert ecc.failures == 2 and ecc.calls == 4


def test_unrelated_frames_fail_to_identity():
    """ECC may 'converge' without raising on unrelated images; a low correlation counts as a failure too."""
    ecc = EccCameraMotion()
    ecc.estimate(texture(H, W, seed=5))
    assert is_identity(ecc.estimate(texture(H, W, seed=6)))
    assert ecc.failures == 1


def test_false_convergence_is_caught_by_the_correlation_check():
    """An 80 px jump on a real frame: ECC returns a wrong warp with correlation ~0.45 and no cv2.error."""
    frame = cv2.imread(str(DATA / "MOT17-05-000001.jpg"))
    jumped = cv2.warpAffine(frame, similarity(1.0, 0.0, 80, -40), (W, H), borderMode=cv2.BORDER_REFLECT)
    unchecked = EccCameraMotion(mask_boxes=False, min_correlation=0.0)
    unchecked.estimate(frame)
    wrong = unchecked.estimate(jumped)
    assert unchecked.failures == 0 and unchecked.last_correlation < 0.6
    assert np.abs(wrong[:, 2] - [80, -40]).max() > 20  # silently wrong without the check
    checked = EccCameraMotion(mask_boxes=False)
    checked.estimate(frame)
    assert is_identity(checked.estimate(jumped))
    assert checked.failures == 1 and checked.last_correlation < checked.min_correlation


def moving_person_pair():
    """Background shifting by (4, -2) with a large, high-contrast 'person' moving by (-8, 5) in front of it."""
    bg = texture(H + 200, W + 200, seed=7)
    person = cv2.equalizeHist(texture(300, 200, seed=8))
    frames, boxes = [], []
    for k, f in enumerate(crops(bg, step=(4, -2), n=2)):
        f = f.copy()
        x0, y0 = 220 - 8 * k, 90 + 5 * k
        f[y0:y0 + 300, x0:x0 + 200] = person
        frames.append(bgr(f))
        boxes.append(np.array([[x0, y0, x0 + 200, y0 + 300]], dtype=float))
    return frames, boxes


def test_masking_boxes_ignores_a_moving_person():
    frames, boxes = moving_person_pair()
    masked = EccCameraMotion(mask_boxes=True)
    masked.estimate(frames[0], boxes[0])
    A = masked.estimate(frames[1], boxes[1])
    np.testing.assert_allclose(A[:, 2], [4, -2], atol=0.1)
    assert masked.failures == 0

    unmasked = EccCameraMotion(mask_boxes=False)  # boxes are ignored: the person drags or breaks ECC
    unmasked.estimate(frames[0], boxes[0])
    B = unmasked.estimate(frames[1], boxes[1])
    assert unmasked.failures == 1 or np.abs(B[:, 2] - [4, -2]).max() > 0.5


def test_masking_without_template_mask_support(monkeypatch):
    """OpenCV < 4.12 has no template mask: only the current frame's boxes are masked, which still helps."""
    monkeypatch.setattr(ecc_module, "_HAVE_TEMPLATE_MASK", False)
    frames, boxes = moving_person_pair()
    ecc = EccCameraMotion(mask_boxes=True)
    ecc.estimate(frames[0], boxes[0])
    np.testing.assert_allclose(ecc.estimate(frames[1], boxes[1])[:, 2], [4, -2], atol=0.3)


def test_boxes_covering_the_frame_or_empty_are_not_masked():
    frames = crops(texture(H + 200, W + 200, seed=9), step=(2, -3), n=3)
    ecc = EccCameraMotion(mask_boxes=True)
    ecc.estimate(frames[0], np.empty((0, 4)))
    everything = np.array([[-10, -10, W + 10, H + 10]], dtype=float)
    np.testing.assert_allclose(ecc.estimate(frames[1], everything)[:, 2], [2, -3], atol=0.05)
    with pytest.raises(ValueError):
        ecc.estimate(frames[2], np.zeros((2, 5)))


def test_real_pair_agrees_with_the_gmc_reference():
    """MOT17-05 frames 1 -> 2 (walking camera) against the shared keypoint-based GMC estimate.

    Measured: the image centre moves within 0.9 px of the reference, rotation within 0.05 deg. The reference
    is itself an estimate and has a 0.47 % zoom that euclidean ECC cannot express (up to ~1.9 px at the
    corners), hence 1.5 px at the centre, 3 px mean over the image and 0.15 deg. Inverting the warp or
    dropping the downscale factor would put the centre ~6 px / ~2 px off.
    """
    ecc = EccCameraMotion(mask_boxes=False)  # as the reference was estimated
    A, ref, centre_error, mean_error = against_gmc_reference(ecc)
    assert centre_error < 1.5 and mean_error < 3.0
    assert abs(rotation_deg(A) - rotation_deg(ref)) < 0.15


def against_gmc_reference(estimator) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The estimator's warp for MOT17-05 frames 1 -> 2, the reference, and the distance between them at
    the image centre and on average over a 9x9 grid (px); the estimator must work at downscale 2."""
    ref = read_camera_motion(DATA / "GMC-MOT17-05.txt", n_frames=2)[1]
    f1 = cv2.imread(str(DATA / "MOT17-05-000001.jpg"))
    f2 = cv2.imread(str(DATA / "MOT17-05-000002.jpg"))
    assert f1.shape == (480, 640, 3)
    estimator.estimate(f1)
    A = estimator.estimate(f2)
    assert estimator.failures == 0 and estimator.effective_downscale == (2.0, 2.0)
    centre = np.array([[319.5, 239.5]])
    xs, ys = np.meshgrid(np.linspace(0, 639, 9), np.linspace(0, 479, 9))
    grid = np.column_stack([xs.ravel(), ys.ravel()])
    return (A, ref, float(np.linalg.norm(warp_points(centre, A) - warp_points(centre, ref))),
            float(np.linalg.norm(warp_points(grid, A) - warp_points(grid, ref), axis=1).mean()))


def test_warp_boxes_hand_computed():
    boxes = np.array([[0, 0, 2, 4], [10, 20, 30, 60]], dtype=float)
    np.testing.assert_array_equal(warp_boxes(boxes, np.eye(2, 3)), boxes)
    shift = np.array([[1, 0, 5], [0, 1, -3]], dtype=float)
    np.testing.assert_array_equal(warp_boxes(boxes, shift), [[5, -3, 7, 1], [15, 17, 35, 57]])
    # zoom x2 about the origin: centre (20, 40) -> (40, 80), size 20x40 -> 40x80
    zoom = np.array([[2, 0, 0], [0, 2, 0]], dtype=float)
    np.testing.assert_array_equal(warp_boxes(boxes[1:], zoom), [[20, 40, 60, 120]])
    # 90 deg rotation: centre (1, 2) -> (-2, 1); the box stays upright with its size 2x4
    rot90 = np.array([[0, -1, 0], [1, 0, 0]], dtype=float)
    np.testing.assert_allclose(warp_boxes(boxes[:1], rot90), [[-3, -1, -1, 3]], atol=1e-12)
    # anisotropic affine: x stretched 3x, y 0.5x, plus a shift: centre (20, 40) -> (61, 19)
    aniso = np.array([[3, 0, 1], [0, 0.5, -1]], dtype=float)
    np.testing.assert_allclose(warp_boxes(boxes[1:], aniso), [[31, 9, 91, 29]])
    # a similarity (zoom 1.1, rotation 5 deg): the centre follows warp_points, the size scales by 1.1
    A = similarity(1.1, 5.0, 3.0, -2.0)
    out = warp_boxes(boxes, A)
    np.testing.assert_allclose(0.5 * (out[:, :2] + out[:, 2:]), warp_points([[1, 2], [20, 40]], A))
    np.testing.assert_allclose(out[:, 2:] - out[:, :2], 1.1 * (boxes[:, 2:] - boxes[:, :2]))


def test_warp_boxes_edge_cases():
    assert warp_boxes(np.empty((0, 4)), np.eye(2, 3)).shape == (0, 4)
    with pytest.raises(ValueError):
        warp_boxes(np.zeros((3, 5)), np.eye(2, 3))
    with pytest.raises(ValueError):
        warp_boxes(np.zeros((3, 4)), np.eye(3))
    ints = np.array([[1, 2, 3, 4]])
    assert warp_boxes(ints, np.eye(2, 3)).dtype == np.float64


def test_is_identity():
    assert is_identity(np.eye(2, 3))
    assert is_identity(np.eye(2, 3) + 1e-7)
    assert not is_identity(np.eye(2, 3) + 1e-5)
    nearly = np.array([[1.0005, 0, 0.05], [0, 1, -0.08]])
    assert not is_identity(nearly, tol=1e-3)  # 0.05 px > 1e-3
    assert is_identity(nearly, tol=1e-3, translation_tol=0.1)
    assert not is_identity(nearly, tol=1e-4, translation_tol=0.1)
    with pytest.raises(ValueError):
        is_identity(np.eye(3))


def test_auto_downscale_and_parameter_validation():
    assert [auto_downscale(w) for w in (320, 480, 640, 1280, 1920)] == [1, 1, 2, 3, 4]
    for kwargs in ({"warp_mode": "homography"}, {"downscale": 0.5}, {"max_iter": 0}, {"gauss_filt_size": 4}):
        with pytest.raises(ValueError):
            EccCameraMotion(**kwargs)
    with pytest.raises(ValueError):
        EccCameraMotion().estimate(np.zeros((4, 4, 2), dtype=np.uint8))
