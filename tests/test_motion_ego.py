"""The `ego` motion stage (Eq. 1) on synthetic geometry, and the `ecc` camera stage wiring."""

from __future__ import annotations

import numpy as np
import pytest

from mifkit.errors import MifkitError
from mifkit.stages import Frame, SequenceInfo
from mifkit_plugins.camera import EccCamera, EccParams
from mifkit_plugins.motion.boxes import EgoMotion, EgoParams

SEQ = SequenceInfo("SYN-01", 30.0, 10, 640, 480, image_dir=None)


def skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def camera_pair():
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    a = 0.02
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    t = np.array([0.3, 0.05, 0.1])
    F = np.linalg.inv(K).T @ skew(t) @ R @ np.linalg.inv(K)
    return K, R, t, F


def test_solution_lies_on_the_epipolar_lines_and_keeps_the_shape():
    K, R, t, F = camera_pair()
    ego = EgoMotion(EgoParams(stay_weight=1e-4), SEQ)
    boxes = np.array([[100.0, 120.0, 140.0, 220.0], [400.0, 200.0, 430.0, 290.0], [250.0, 50.0, 300.0, 180.0]])
    out = ego.solve_boxes(boxes, F)
    for old, new in zip(boxes, out):
        x1, y1, x2, y2 = old
        nx1, ny1, nx2, ny2 = new
        for (u, v), (nu, nv) in zip([(x1, y1), (x2, y1), (x2, y2), (x1, y2)],
                                    [(nx1, ny1), (nx2, ny1), (nx2, ny2), (nx1, ny2)]):
            line = F @ np.array([u, v, 1.0])
            dist = abs(line @ np.array([nu, nv, 1.0])) / np.hypot(line[0], line[1])
            assert dist < 1.5  # 4 corners, 4 unknowns and a shape term: nearly on every line
        np.testing.assert_allclose([nx2 - nx1, ny2 - ny1], [x2 - x1, y2 - y1], atol=2.0)
    assert np.abs(out - boxes).max() > 1.0  # the boxes did move with the camera


def test_degenerate_lines_keep_the_box_in_place():
    # horizontal epipolar lines through every point: y must stay, x is free -> the stay term keeps it
    F = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    ego = EgoMotion(EgoParams(), SEQ)
    boxes = np.array([[100.0, 120.0, 140.0, 220.0]])
    np.testing.assert_allclose(ego.solve_boxes(boxes, F), boxes, atol=1e-6)


def test_featureless_frames_leave_boxes_and_count_a_failure():
    img = np.full((480, 640, 3), 128, dtype=np.uint8)
    ego = EgoMotion(EgoParams(), SEQ)
    boxes = np.array([[100.0, 120.0, 140.0, 220.0]])
    st = ego.init_state(boxes, Frame(1, SEQ, lambda i: img))
    ego.predict(st, Frame(2, SEQ, lambda i: img))
    np.testing.assert_allclose(ego.boxes(st), boxes)
    assert ego.stats() == {"fundamental_estimates": 1, "fundamental_failures": 1}


def test_ego_without_images_is_a_user_error():
    ego = EgoMotion(EgoParams(), SEQ)
    with pytest.raises(MifkitError, match="no images"):
        ego.init_state(np.array([[0.0, 0.0, 10.0, 30.0]]), Frame(1, SEQ, None))


def test_ecc_camera_stage_recovers_a_shift_and_counts_failures():
    rng = np.random.default_rng(0)
    import cv2

    base = cv2.GaussianBlur((rng.random((240, 320)) * 255).astype(np.uint8), (0, 0), 3)
    shift = np.float32([[1, 0, 4.0], [0, 1, -2.0]])
    moved = cv2.warpAffine(base, shift, (320, 240), borderMode=cv2.BORDER_REFLECT)
    seq = SequenceInfo("SYN-02", 30.0, 3, 320, 240)
    imgs = {1: base, 2: moved, 3: np.zeros_like(base)}
    cam = EccCamera(EccParams(downscale=1.0, warp_mode="translation"), seq)
    from mifkit.stages import Detections

    none = Detections(np.zeros((0, 4)), np.zeros(0))
    np.testing.assert_allclose(cam.estimate(Frame(1, seq, imgs.get), none), np.eye(2, 3))
    A = cam.estimate(Frame(2, seq, imgs.get), none)
    np.testing.assert_allclose(A[:, 2], [4.0, -2.0], atol=0.1)
    cam.estimate(Frame(3, seq, imgs.get), none)  # a black frame cannot be aligned
    assert cam.stats() == {"ecc_calls": 3, "ecc_nonconvergences": 1, "ecc_implausible": 0, "ecc_disagreements": 0,
                           "ecc_fallbacks": 1, "ecc_still": 0}
    assert EccCamera.needs_images
