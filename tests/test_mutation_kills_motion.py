"""The `ego` stage's fundamental matrix on a rendered two-view scene (the unit tests had only the
featureless failure path), so the corner detection, the working-to-full-resolution scaling and the
inlier checks are judged. Written against surviving mutants of `scripts/mutation_testing.py`."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mifkit.stages import Frame, SequenceInfo
from mifkit_plugins.motion.boxes import EgoMotion, EgoParams

SEQ = SequenceInfo("SYN-01", 30.0, 10, 640, 480, image_dir=None)
K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])


def two_views():
    """(gray1, gray2, pts1, pts2): 300 textured squares at depths 4..12 m seen before and after a
    small camera rotation and translation (non-planar, so F is well defined)."""
    rng = np.random.default_rng(3)
    n = 300
    X = np.c_[rng.uniform(-6, 6, n), rng.uniform(-4, 4, n), rng.uniform(4, 12, n)]
    a = 0.01
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    t = np.array([0.12, 0.03, 0.05])

    def project(P):
        q = (K @ P.T).T
        return q[:, :2] / q[:, 2:]

    pts1, pts2 = project(X), project(X @ R.T + t)
    keep = (pts1 > 12).all(1) & (pts1 < [628, 468]).all(1) & (pts2 > 12).all(1) & (pts2 < [628, 468]).all(1)
    pts1, pts2 = pts1[keep], pts2[keep]
    shade = rng.integers(120, 255, len(pts1))
    images = []
    for pts in (pts1, pts2):
        img = np.full((480, 640), 20, dtype=np.uint8)
        for (x, y), s in zip(pts, shade):
            cv2.rectangle(img, (int(round(x)) - 3, int(round(y)) - 3), (int(round(x)) + 3, int(round(y)) + 3),
                          int(s), -1)
        images.append(img)
    return images[0], images[1], pts1, pts2


@pytest.mark.parametrize("downscale", [1, 2])
def test_fundamental_matrix_fits_the_true_correspondences_in_full_resolution(downscale):
    g1, g2, pts1, pts2 = two_views()
    if downscale > 1:
        g1, g2 = (cv2.resize(g, (640 // downscale, 480 // downscale), interpolation=cv2.INTER_AREA)
                  for g in (g1, g2))
    ego = EgoMotion(EgoParams(downscale=downscale, min_distance=4.0), SEQ)
    F = ego.fundamental(g1, g2)
    assert F is not None and F.shape == (3, 3)
    assert (ego.estimates, ego.failures) == (1, 0)
    lines = np.c_[pts1, np.ones(len(pts1))] @ F.T
    dist = np.abs(np.sum(lines * np.c_[pts2, np.ones(len(pts2))], axis=1)) / np.hypot(lines[:, 0], lines[:, 1])
    assert np.median(dist) < 1.0, np.median(dist)


def test_too_few_inliers_is_a_failure():
    g1, g2, _, _ = two_views()
    ego = EgoMotion(EgoParams(min_inliers=1000), SEQ)  # more than the corners there are
    assert ego.fundamental(g1, g2) is None
    assert (ego.estimates, ego.failures) == (1, 1)


def test_estimates_and_failures_are_counted_per_call():
    g1, g2, _, _ = two_views()
    flat = np.full_like(g1, 128)
    ego = EgoMotion(EgoParams(), SEQ)
    assert ego.fundamental(g1, g2) is not None and ego.fundamental(g1, g2) is not None
    assert (ego.estimates, ego.failures) == (2, 0)
    assert ego.fundamental(flat, flat) is None and ego.fundamental(flat, flat) is None  # no corners
    assert ego.stats() == {"fundamental_estimates": 4, "fundamental_failures": 2}
    # corners found but not followed (the second image is flat): the tracking check fails
    assert ego.fundamental(g1, flat) is None and ego.fundamental(g1, flat) is None
    assert (ego.estimates, ego.failures) == (6, 4)


def test_predict_moves_boxes_by_the_fundamental_matrix_of_consecutive_frames():
    g1, g2, _, _ = two_views()
    images = {1: cv2.cvtColor(g1, cv2.COLOR_GRAY2BGR), 2: cv2.cvtColor(g2, cv2.COLOR_GRAY2BGR),
              4: cv2.cvtColor(g1, cv2.COLOR_GRAY2BGR)}
    frames = {i: Frame(i, SEQ, images.__getitem__) for i in images}
    boxes = np.array([[100.0, 120.0, 140.0, 220.0], [400.0, 200.0, 430.0, 280.0]])
    ego = EgoMotion(EgoParams(), SEQ)
    state = ego.init_state(boxes, frames[1])
    ego.predict(state, frames[2])
    reference = EgoMotion(EgoParams(), SEQ)  # the same estimate made by hand on the working images
    small = [cv2.resize(g, (320, 240), interpolation=cv2.INTER_AREA) for g in (g1, g2)]
    F = reference.fundamental(*small)
    assert F is not None
    expected = reference.solve_boxes(boxes, F)
    np.testing.assert_array_equal(state["box"], expected)
    assert np.abs(expected - boxes).max() > 0.5  # the camera moved: so do the boxes
    assert ego.stats() == {"fundamental_estimates": 1, "fundamental_failures": 0}
    # frame 3 was not seen: no previous image for frame 4, nothing estimated, boxes stay
    before = state["box"].copy()
    ego.predict(state, frames[4])
    np.testing.assert_array_equal(state["box"], before)
    assert ego.stats()["fundamental_estimates"] == 1
    # no tracks: nothing to move, nothing estimated
    empty = {"box": np.zeros((0, 4))}
    ego.predict(empty, Frame(5, SEQ, lambda i: images[4]))
    assert ego.stats()["fundamental_estimates"] == 1 and empty["box"].shape == (0, 4)
