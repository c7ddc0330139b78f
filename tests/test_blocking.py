"""Blocking stages: exact semantics against brute-force references, the superset relation between
`integral` and `iou`, and the edge cases (borders, outside the frame, degenerate boxes, empty)."""

from __future__ import annotations

import contextlib
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import mifkit_plugins.blocking as blocking
from mifkit.errors import MifkitError
from mifkit.params import build_params
from mifkit.plugins import build_registry
from mifkit.stages import Candidates, Detections, Frame, SequenceInfo
from mifkit_plugins.blocking import IntegralBlocking, IntegralParams, IoUBlocking, NoBlocking, RegionParams

W, H = 1920, 1080


def make_frame(width: int = W, height: int = H) -> Frame:
    return Frame(1, SequenceInfo(name="s", frame_rate=30, length=10, width=width, height=height), None)


def dets(boxes) -> Detections:
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    return Detections(b, np.ones(len(b)))


def boxes_array(boxes) -> np.ndarray:
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 4)


def iou_stage(margin=0.0, margin_px=0.0, frame=None):
    return IoUBlocking(RegionParams(margin=margin, margin_px=margin_px), (frame or make_frame()).sequence)


def integral_stage(margin=0.0, margin_px=0.0, cells_x=16, cells_y=8, share=True, frame=None):
    return IntegralBlocking(IntegralParams(margin=margin, margin_px=margin_px, cells_x=cells_x, cells_y=cells_y,
                                           share_regions=share), (frame or make_frame()).sequence)


@contextlib.contextmanager
def tuning(chunk: int, share_min: int):
    """Small chunks and sharing at any size, so that tiny cases run the multi-chunk and shared paths."""
    old = blocking._IOU_CHUNK, blocking._SHARE_MIN_PAIRS
    blocking._IOU_CHUNK, blocking._SHARE_MIN_PAIRS = chunk, share_min
    try:
        yield
    finally:
        blocking._IOU_CHUNK, blocking._SHARE_MIN_PAIRS = old


tunings = st.sampled_from([(1 << 17, 1 << 17), (5, 0), (1, 0)])


def pairs(c: Candidates) -> set[tuple[int, int]]:
    return set(zip(c.track_idx.tolist(), c.det_idx.tolist()))


def check_well_formed(c: Candidates, n_t: int, n_d: int) -> None:
    assert c.n_tracks == n_t and c.n_dets == n_d
    assert c.track_idx.dtype == np.intp and c.det_idx.dtype == np.intp
    assert c.track_idx.shape == c.det_idx.shape
    if len(c):
        assert c.track_idx.min() >= 0 and c.track_idx.max() < n_t
        assert c.det_idx.min() >= 0 and c.det_idx.max() < n_d
        key = c.track_idx * n_d + c.det_idx
        assert np.all(np.diff(key) > 0), "not sorted by (track, detection) or has duplicates"


# ------------------------------------------------------------------------------------ references

def ref_region(box, margin, margin_px):
    x1, x2 = sorted((box[0], box[2]))
    y1, y2 = sorted((box[1], box[3]))
    pad = (y2 - y1) * margin + margin_px
    return x1 - pad, y1 - pad, x2 + pad, y2 + pad


def ref_iou(tracks, detections, margin, margin_px):
    """Pair by pair: the detection box meets the region as closed sets."""
    out = set()
    for t, tb in enumerate(tracks):
        rx1, ry1, rx2, ry2 = ref_region(tb, margin, margin_px)
        for d, db in enumerate(detections):
            dx1, dx2 = sorted((db[0], db[2]))
            dy1, dy2 = sorted((db[1], db[3]))
            if dx1 <= rx2 and dx2 >= rx1 and dy1 <= ry2 and dy2 >= ry1:
                out.add((t, d))
    return out


def ref_cell(v, size, n):
    c = math.floor(v * (n / size))
    return min(max(c, 0), n - 1)


def ref_integral(tracks, detections, margin, margin_px, cells_x, cells_y, width=W, height=H):
    """Pair by pair: the cell ranges of region and detection share a cell (borders clip)."""
    out = set()
    for t, tb in enumerate(tracks):
        r = ref_region(tb, margin, margin_px)
        if any(math.isnan(v) for v in r):
            continue
        rx = ref_cell(r[0], width, cells_x), ref_cell(r[2], width, cells_x)
        ry = ref_cell(r[1], height, cells_y), ref_cell(r[3], height, cells_y)
        for d, db in enumerate(detections):
            if any(math.isnan(v) for v in db):
                continue
            dx1, dx2 = sorted((db[0], db[2]))
            dy1, dy2 = sorted((db[1], db[3]))
            cx = ref_cell(dx1, width, cells_x), ref_cell(dx2, width, cells_x)
            cy = ref_cell(dy1, height, cells_y), ref_cell(dy2, height, cells_y)
            if cx[0] <= rx[1] and cx[1] >= rx[0] and cy[0] <= ry[1] and cy[1] >= ry[0]:
                out.add((t, d))
    return out


# ------------------------------------------------------------------------------------ strategies

# Coordinates mix free floats with exact cell borders (multiples of 120 px and 135 px), the frame
# edges and points well outside the frame, so snapping and clipping are hit on both sides.
coord_x = st.one_of(st.floats(-400, W + 400, allow_nan=False),
                    st.integers(-2, 18).map(lambda k: k * 120.0),
                    st.sampled_from([0.0, float(W), -1e-9, W + 1e-9, -5000.0, 9000.0]))
coord_y = st.one_of(st.floats(-400, H + 400, allow_nan=False),
                    st.integers(-2, 10).map(lambda k: k * 135.0),
                    st.sampled_from([0.0, float(H), -1e-9, H + 1e-9, -5000.0, 9000.0]))


@st.composite
def box(draw, x=coord_x, y=coord_y):
    x1 = draw(x)
    y1 = draw(y)
    shape = draw(st.sampled_from(["free", "zero", "tiny"]))
    if shape == "free":
        return [x1, y1, draw(x), draw(y)]  # corners may come swapped
    if shape == "zero":
        return [x1, y1, x1, y1]
    return [x1, y1, x1 + draw(st.floats(0, 20)), y1 + draw(st.floats(0, 20))]


box_lists = st.lists(box(), min_size=0, max_size=9)
margins = st.sampled_from([0.0, 0.25, 1.0, 2.5])
margins_px = st.sampled_from([0.0, 1.0, 60.0])
grids = st.sampled_from([(16, 8), (1, 1), (3, 7), (32, 16)])  # 32 x 16 = 512 cells: the uint16 path

# scripts/mutation_testing.py sets MIFKIT_HYPOTHESIS_EXAMPLES: each of ~600 mutants then runs the
# properties with that many fixed (derandomised) examples instead of 150 random ones (docs/testing.md).
_EXAMPLES = os.environ.get("MIFKIT_HYPOTHESIS_EXAMPLES")
SETTINGS = settings(max_examples=int(_EXAMPLES) if _EXAMPLES else 150, derandomize=bool(_EXAMPLES), deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


# ------------------------------------------------------------------------------------ properties

@SETTINGS
@given(box_lists, box_lists, margins, margins_px, tunings)
def test_iou_matches_pairwise_reference(tracks, detections, margin, margin_px, tune):
    with tuning(*tune):
        c = iou_stage(margin, margin_px).candidates(boxes_array(tracks), dets(detections), make_frame())
    check_well_formed(c, len(tracks), len(detections))
    assert pairs(c) == ref_iou(tracks, detections, margin, margin_px)


@SETTINGS
@given(box_lists, box_lists, margins, margins_px, grids, st.booleans(), tunings)
def test_integral_matches_cell_reference_and_contains_iou(tracks, detections, margin, margin_px, grid, share,
                                                          tune):
    frame = make_frame()
    with tuning(*tune):
        integral = integral_stage(margin, margin_px, *grid, share=share).candidates(
            boxes_array(tracks), dets(detections), frame)
    iou = iou_stage(margin, margin_px).candidates(boxes_array(tracks), dets(detections), frame)
    check_well_formed(integral, len(tracks), len(detections))
    got = pairs(integral)
    assert got == ref_integral(tracks, detections, margin, margin_px, *grid)
    assert pairs(iou) <= got  # cell snapping only adds


@SETTINGS
@given(box_lists, box_lists, margins, grids, st.sampled_from([5, 1 << 17]))
def test_sharing_regions_changes_nothing(tracks, detections, margin, grid, chunk):
    # Many tracks on few distinct cell regions: duplicate the track list so regions repeat.
    tb = boxes_array(tracks + tracks[::-1])
    with tuning(chunk, 0):
        a = integral_stage(margin, 0.0, *grid, share=True).candidates(tb, dets(detections), make_frame())
        b = integral_stage(margin, 0.0, *grid, share=False).candidates(tb, dets(detections), make_frame())
    assert np.array_equal(a.track_idx, b.track_idx) and np.array_equal(a.det_idx, b.det_idx)


inside_x = st.floats(0, W, allow_nan=False)
inside_y = st.floats(0, H, allow_nan=False)


@SETTINGS
@given(st.lists(box(inside_x, inside_y), min_size=1, max_size=9), grids)
def test_region_covering_the_frame_gives_every_detection(detections, grid):
    frame = make_frame()
    tracks = np.array([[0.0, 0.0, W, H], [-10.0, -10.0, W + 10.0, H + 10.0], [W / 2, H / 2, W / 2, H / 2]])
    # Track 2 is a point at the centre: with a margin of a frame, its region covers the frame too.
    stages = [NoBlocking(None, frame.sequence), iou_stage(0.0, float(W), frame),
              integral_stage(0.0, float(W), *grid, frame=frame)]
    full = {(t, d) for t in range(3) for d in range(len(detections))}
    for stage in stages:
        c = stage.candidates(tracks, dets(detections), frame)
        check_well_formed(c, 3, len(detections))
        assert pairs(c) == full, stage.name


@SETTINGS
@given(box_lists, box_lists)
def test_one_cell_makes_every_pair_a_candidate(tracks, detections):
    c = integral_stage(0.0, 0.0, 1, 1).candidates(boxes_array(tracks), dets(detections), make_frame())
    assert pairs(c) == {(t, d) for t in range(len(tracks)) for d in range(len(detections))}


@SETTINGS
@given(box_lists, box_lists, margins)
def test_unknown_frame_size_falls_back_to_the_detections_extent(tracks, detections, margin):
    frame = make_frame(0, 0)
    integral = integral_stage(margin, frame=frame).candidates(boxes_array(tracks), dets(detections), frame)
    iou = iou_stage(margin, frame=frame).candidates(boxes_array(tracks), dets(detections), frame)
    check_well_formed(integral, len(tracks), len(detections))
    assert pairs(iou) <= pairs(integral)


# ------------------------------------------------------------------------------------ hand-checked cases

def test_small_grid_by_hand():
    # 160 x 80 frame, 16 x 8 grid: cells of 10 x 10 px. Track 0 sits in cell (0, 0).
    frame = make_frame(160, 80)
    tracks = np.array([[0.0, 0.0, 5.0, 5.0],
                       [150.0, 70.0, 200.0, 90.0]])  # crosses the bottom-right corner: cells (15, 7)
    d = dets([[9.0, 9.0, 9.5, 9.5],     # 0: same cell as track 0, no overlap
              [10.0, 0.0, 12.0, 2.0],   # 1: cell (1, 0): on a cell border, not track 0's cell
              [5.0, 5.0, 6.0, 6.0],     # 2: touches track 0's corner: a candidate for both
              [300.0, 100.0, 310.0, 120.0],  # 3: entirely outside: clipped into cell (15, 7)
              [140.0, 60.0, 149.0, 69.0]])   # 4: cell (14, 6): next to track 1's cell, no overlap
    iou = iou_stage(frame=frame).candidates(tracks, d, frame)
    integral = integral_stage(frame=frame).candidates(tracks, d, frame)
    assert pairs(iou) == {(0, 2)}
    assert pairs(integral) == {(0, 0), (0, 2), (1, 3)}
    assert integral.track_idx.tolist() == [0, 0, 1] and integral.det_idx.tolist() == [0, 2, 3]
    # A margin of one height (5 px) reaches detection 1's cell and its box (x1 = 10 = 5 + 5).
    assert pairs(iou_stage(1.0, frame=frame).candidates(tracks, d, frame)) == {(0, 0), (0, 1), (0, 2), (1, 4)}


def test_margin_grows_with_height_on_every_side():
    frame = make_frame()
    track = np.array([[100.0, 100.0, 140.0, 200.0]])  # height 100
    left = dets([[0.0, 140.0, 39.0, 150.0]])  # 61 px left of the box
    below = dets([[110.0, 261.0, 120.0, 270.0]])  # 61 px below
    for d in (left, below):
        assert len(iou_stage(0.6).candidates(track, d, frame)) == 0
        assert len(iou_stage(0.61).candidates(track, d, frame)) == 1
        assert len(iou_stage(0.0, 61.0).candidates(track, d, frame)) == 1


def test_integral_image_values_by_hand():
    # 2 x 2 grid over a 20 x 20 frame; det 0 covers cell (0, 0), det 1 covers the right column.
    dx1, dy1, dx2, dy2 = (np.array(v, dtype=float) for v in ([1.0, 12.0], [1.0, 0.0], [3.0, 19.0], [3.0, 19.0]))
    integral = IntegralBlocking.integral_image(dx1, dy1, dx2, dy2, 2 / 20, 2 / 20, 2, 2)
    assert integral.dtype == np.uint8 and integral.shape == (3, 3, 2)
    assert np.all(integral[0] == 0) and np.all(integral[:, 0] == 0)  # zero border
    # I(m, n) at integral[n + 1, m + 1]: det 0 -> 1 everywhere past (0, 0); det 1 -> n + 1 for m = 1.
    assert integral[1:, 1:, 0].tolist() == [[1, 1], [1, 1]]
    assert integral[1:, 1:, 1].tolist() == [[0, 1], [0, 2]]


@settings(max_examples=min(60, int(_EXAMPLES)) if _EXAMPLES else 60, derandomize=bool(_EXAMPLES),
          deadline=None)
@given(st.integers(1, 6), st.integers(1, 6), st.lists(st.tuples(st.integers(0, 5), st.integers(0, 5),
                                                                   st.integers(0, 5), st.integers(0, 5)),
                                                         min_size=1, max_size=6))
def test_integral_image_follows_the_recursion_of_eq6(m_cols, n_rows, cells):
    # Detections given directly in cell units (cell size 1): box [a, b + 0.5] spans cells a..b.
    c = np.array([(min(a, b) % m_cols, min(e, f) % n_rows, max(a, b) % m_cols, max(e, f) % n_rows)
                  for a, e, b, f in cells], dtype=float)
    c[:, 2] = np.maximum(c[:, 2], c[:, 0])
    c[:, 3] = np.maximum(c[:, 3], c[:, 1])
    dx1, dy1, dx2, dy2 = c[:, 0], c[:, 1], c[:, 2] + 0.5, c[:, 3] + 0.5
    got = IntegralBlocking.integral_image(dx1, dy1, dx2, dy2, 1.0, 1.0, m_cols, n_rows).astype(int)
    # f(m, n)[d]: the one-hot map; then Eq. 6 cell by cell.
    f = np.zeros((n_rows, m_cols, len(c)), dtype=int)
    for d, (x1, y1, x2, y2) in enumerate(c.astype(int)):
        f[y1:y2 + 1, x1:x2 + 1, d] = 1
    ref = np.zeros((n_rows + 1, m_cols + 1, len(c)), dtype=int)
    for n in range(1, n_rows + 1):
        for m in range(1, m_cols + 1):
            ref[n, m] = ref[n, m - 1] + ref[n - 1, m] - ref[n - 1, m - 1] + f[n - 1, m - 1]
    assert np.array_equal(got, ref)


@pytest.mark.parametrize("n_d", [5, 64, 65, 300])  # both ways of summing (cumsum / grid-line loops)
@pytest.mark.parametrize("grid", [(16, 8), (5, 3), (32, 16)])
def test_integral_image_counts_cells_of_each_detection(n_d, grid):
    # I(m, n)[d] = number of cells of detection d in [0..m] x [0..n] = (columns <= m) * (rows <= n).
    m_cols, n_rows = grid
    rng = np.random.default_rng(n_d)
    a = rng.uniform(-100, 2000, (n_d, 2))
    b = a + rng.uniform(0, 600, (n_d, 2))
    sx, sy = m_cols / W, n_rows / H
    got = IntegralBlocking.integral_image(a[:, 0], a[:, 1], b[:, 0], b[:, 1], sx, sy, m_cols, n_rows)
    cx1 = np.clip(np.floor(a[:, 0] * sx), 0, m_cols - 1)
    cx2 = np.clip(np.floor(b[:, 0] * sx), 0, m_cols - 1)
    cy1 = np.clip(np.floor(a[:, 1] * sy), 0, n_rows - 1)
    cy2 = np.clip(np.floor(b[:, 1] * sy), 0, n_rows - 1)
    cols = np.clip(np.arange(m_cols)[:, None] - cx1 + 1, 0, cx2 - cx1 + 1)  # (M, D)
    rows = np.clip(np.arange(n_rows)[:, None] - cy1 + 1, 0, cy2 - cy1 + 1)  # (N, D)
    assert np.array_equal(got[1:, 1:].astype(int), (rows[:, None, :] * cols[None, :, :]).astype(int))
    assert not got[0].any() and not got[:, 0].any()


def test_nan_boxes_are_never_candidates():
    frame = make_frame()
    tracks = np.array([[100.0, 100.0, 200.0, 300.0], [np.nan, 100.0, 200.0, 300.0]])
    d = dets([[110.0, 110.0, 150.0, 250.0], [110.0, np.nan, 150.0, 250.0]])
    for stage in (iou_stage(1.0), integral_stage(1.0), integral_stage(1.0, share=False)):
        assert pairs(stage.candidates(tracks, d, frame)) == {(0, 0)}, stage.name


def test_swapped_corners_read_as_the_spanning_box():
    frame = make_frame()
    tracks = np.array([[200.0, 300.0, 100.0, 100.0]])
    d = dets([[150.0, 250.0, 160.0, 260.0], [500.0, 500.0, 510.0, 510.0]])
    for stage in (iou_stage(), integral_stage()):
        assert pairs(stage.candidates(tracks, d, frame)) == {(0, 0)}


@pytest.mark.parametrize("n_t,n_d", [(0, 0), (0, 3), (4, 0)])
def test_no_tracks_or_no_detections(n_t, n_d):
    frame = make_frame()
    tracks = np.tile([[10.0, 10.0, 50.0, 90.0]], (n_t, 1))
    d = dets(np.tile([[10.0, 10.0, 50.0, 90.0]], (n_d, 1)))
    for stage in (NoBlocking(None, frame.sequence), iou_stage(), integral_stage()):
        c = stage.candidates(tracks, d, frame)
        check_well_formed(c, n_t, n_d)
        assert len(c) == 0


def test_none_is_dense():
    frame = make_frame()
    c = NoBlocking(None, frame.sequence).candidates(np.zeros((3, 4)), dets(np.zeros((2, 4))), frame)
    check_well_formed(c, 3, 2)
    assert pairs(c) == {(t, d) for t in range(3) for d in range(2)}


def test_many_tracks_share_few_regions():
    # 2000 tracks on a handful of distinct cell regions: the shared answer expands correctly.
    rng = np.random.default_rng(3)
    frame = make_frame()
    centres = rng.uniform([0, 0], [W, H], (2000, 2))
    tracks = np.c_[centres - [20, 50], centres + [20, 50]]
    detections = np.c_[rng.uniform([0, 0], [W, H], (500, 2)), np.zeros((500, 2))]
    detections[:, 2:] = detections[:, :2] + rng.uniform(5, 80, (500, 2))
    a = integral_stage(0.5).candidates(tracks, dets(detections), frame)
    b = integral_stage(0.5, share=False).candidates(tracks, dets(detections), frame)
    check_well_formed(a, 2000, 500)
    assert np.array_equal(a.track_idx, b.track_idx) and np.array_equal(a.det_idx, b.det_idx)
    assert pairs(iou_stage(0.5).candidates(tracks, dets(detections), frame)) <= pairs(a)


def test_count_dtype_never_wraps_a_count_to_zero():
    assert blocking._count_dtype(16 * 8) is np.uint8
    assert blocking._count_dtype(255) is np.uint8
    assert blocking._count_dtype(256) is np.uint16
    assert blocking._count_dtype(70000) is np.uint32


# ------------------------------------------------------------------------------------ registration

def test_registered_through_the_plugin_hook():
    registry = build_registry([blocking], use_entry_points=False)
    assert registry.names("blocking") == ["integral", "iou", "none"]
    assert registry.get("blocking", "integral").cls is IntegralBlocking


def test_parameters_are_declared_and_validated():
    p = build_params(IntegralParams, {"cells_x": 32, "margin": 0.5}, prefix="blocking.params")
    assert (p.cells_x, p.cells_y, p.margin, p.margin_px) == (32, 8, 0.5, 0.0)
    with pytest.raises(MifkitError):
        build_params(IntegralParams, {"cells_x": 0}, prefix="blocking.params")
    with pytest.raises(MifkitError):
        build_params(RegionParams, {"margin": -0.1}, prefix="blocking.params")
