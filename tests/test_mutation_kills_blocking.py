"""Blocking cases the property tests (tests/test_blocking.py: small random boxes) did not reach,
each a surviving mutant of `scripts/mutation_testing.py blocking`: a region holding 256 cells of one
detection (a count that wraps to 0 in uint8), boxes that touch a region exactly at each edge, and a
frame whose width or height alone is unknown."""

from __future__ import annotations

import numpy as np

import mifkit_plugins.blocking as blocking
from test_blocking import boxes_array, dets, integral_stage, iou_stage, make_frame, pairs, ref_integral, ref_iou


def test_a_region_holding_256_cells_of_one_detection_finds_it():
    # 640 x 320 frame, 32 x 16 grid of 20 px cells (512 cells: counts need uint16). The detection covers
    # the frame; track 0's region covers 16 x 16 = 256 of its cells, a count of 0 modulo 256.
    frame = make_frame(640, 320)
    tracks = [[1.0, 1.0, 319.0, 319.0], [601.0, 301.0, 619.0, 318.0], [1.0, 1.0, 339.0, 319.0]]
    detections = [[0.0, 0.0, 640.0, 320.0], [500.0, 10.0, 510.0, 30.0]]
    got = pairs(integral_stage(cells_x=32, cells_y=16, frame=frame).candidates(boxes_array(tracks), dets(detections),
                                                                                frame))
    assert got == ref_integral(tracks, detections, 0.0, 0.0, 32, 16, 640, 320)
    assert {(0, 0), (1, 0), (2, 0)} <= got


def test_iou_blocking_boxes_touching_a_region_at_each_edge_are_candidates():
    track = [[100.0, 100.0, 140.0, 200.0]]
    touching = [[140.0, 120.0, 150.0, 130.0],  # left edge on the region's right edge
                [90.0, 120.0, 100.0, 130.0],  # right edge on its left edge
                [110.0, 200.0, 120.0, 230.0],  # top edge on its bottom edge
                [110.0, 70.0, 120.0, 100.0],  # bottom edge on its top edge
                [110.0, 60.0, 120.0, 99.5]]  # half a pixel above: apart
    got = pairs(iou_stage().candidates(boxes_array(track), dets(touching), make_frame()))
    assert got == {(0, 0), (0, 1), (0, 2), (0, 3)} == ref_iou(track, touching, 0.0, 0.0)


def test_a_frame_with_one_unknown_side_spans_the_detections_on_that_side_only():
    tracks = [[10.0, 10.0, 30.0, 60.0], [300.0, 200.0, 320.0, 260.0], [150.0, 20.0, 170.0, 70.0]]
    detections = [[12.0, 15.0, 32.0, 66.0], [290.0, 210.0, 318.0, 270.0], [600.0, 20.0, 620.0, 80.0]]
    extent_h = max(d[3] for d in detections)  # 270: the grid's height where the frame's is unknown
    extent_w = max(d[2] for d in detections)
    for width, height, grid_w, grid_h in ((640, 0, 640, extent_h), (0, 480, extent_w, 480), (0, 0, extent_w, extent_h)):
        frame = make_frame(width, height)
        got = integral_stage(cells_x=16, cells_y=8, frame=frame).candidates(boxes_array(tracks), dets(detections),
                                                                          frame)
        assert pairs(got) == ref_integral(tracks, detections, 0.0, 0.0, 16, 8, grid_w, grid_h), (width, height)


def test_unknown_frame_size_and_no_finite_detection_gives_no_candidates():
    frame = make_frame(0, 0)
    nan = np.full((2, 4), np.nan)
    for stage in (integral_stage(frame=frame), iou_stage(frame=frame)):
        got = stage.candidates(boxes_array([[1.0, 2.0, 3.0, 4.0]]), dets(nan), frame)
        assert pairs(got) == set() and (got.n_tracks, got.n_dets) == (1, 2)


def test_grid_extent_takes_each_known_side_and_the_finite_boxes_extent_for_the_other():
    dx2 = np.array([32.0, 318.0, 620.0, 900.0])
    dy2 = np.array([66.0, 270.0, 80.0, np.nan])  # the last box has a finite x2 but no y2: not in the extent
    assert blocking._grid_extent(make_frame(640, 0), dx2, dy2) == (640.0, 270.0)
    assert blocking._grid_extent(make_frame(0, 480), dx2, dy2) == (620.0, 480.0)
    assert blocking._grid_extent(make_frame(0, 0), dx2, dy2) == (620.0, 270.0)
    # a side of exactly 1 pixel is known, not unknown
    assert blocking._grid_extent(make_frame(1, 0), dx2, dy2) == (1.0, 270.0)
    assert blocking._grid_extent(make_frame(0, 1), dx2, dy2) == (620.0, 1.0)
    # detections spanning 1.5 pixels: the extent itself, not rounded up to 2
    assert blocking._grid_extent(make_frame(0, 0), np.array([1.5]), np.array([1.25])) == (1.5, 1.25)


def test_a_known_width_with_unknown_height_keeps_the_frame_grid_not_the_detections():
    # 16 cells over 640 px are 40 px wide, over the detections' 620 px 38.75 px: the track at x 39-39.5 shares
    # cell 0 with the detection at x 38-38.5 only on the frame's grid (likewise for the height, 8 cells).
    tracks = [[39.0, 10.0, 39.5, 20.0], [10.0, 60.5, 20.0, 61.0]]
    detections = [[38.0, 10.0, 38.5, 20.0], [10.0, 59.0, 20.0, 59.5], [600.0, 400.0, 620.0, 470.0]]
    for width, height, grid in ((640, 0, (640, 470)), (0, 480, (620, 480))):
        frame = make_frame(width, height)
        want = ref_integral(tracks, detections, 0.0, 0.0, 16, 8, *grid)
        other = ref_integral(tracks, detections, 0.0, 0.0, 16, 8, 620, 470)
        assert want != other  # the boxes tell the two grids apart
        got = integral_stage(cells_x=16, cells_y=8, frame=frame).candidates(boxes_array(tracks), dets(detections),
                                                                          frame)
        assert pairs(got) == want, (width, height)
