"""Blocking stages: which (track, detection) pairs the association may consider at all.

Every pair left out here is an impossible match, so blocking only buys speed: the motion and
appearance distances and the assignment then work on the candidate pairs alone.

`iou` and `integral` share one notion of a track's *search region*: its predicted box grown on
every side by ``margin * height + margin_px``. A detection is an `iou` candidate of a track when
its box and the region intersect as closed sets (touching counts). `integral` (the MIFT paper,
Section 3.2) snaps the region and the detections to a ``cells_x x cells_y`` grid over the frame
first, so its candidates are a superset of `iou`'s: snapping only adds pairs. Boxes beyond the
frame are clipped into the border cells.

Boxes are float64 ``x1, y1, x2, y2``; a box with swapped corners is read as the box spanning its
corners, and a box with a NaN coordinate is never a candidate (except in `none`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mifkit.params import NoParams, param
from mifkit.plugins import hookimpl
from mifkit.stages import BlockingStage, Candidates, Detections, Frame

__all__ = ["NoBlocking", "IoUBlocking", "IntegralBlocking", "RegionParams", "IntegralParams",
           "search_regions", "register_stages"]


def _empty(n_tracks: int, n_dets: int) -> Candidates:
    return Candidates(np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp), n_tracks, n_dets)


def _extent(boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Contiguous x1, y1, x2, y2 columns with the corners put in order."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    return (np.minimum(b[:, 0], b[:, 2]), np.minimum(b[:, 1], b[:, 3]),
            np.maximum(b[:, 0], b[:, 2]), np.maximum(b[:, 1], b[:, 3]))


def search_regions(track_boxes: np.ndarray, margin: float, margin_px: float) -> tuple[np.ndarray, ...]:
    """x1, y1, x2, y2 of each track's search region: its box grown by margin*height + margin_px per side.

    The height is the scale of a pedestrian box that stays put when the person turns or is partly
    hidden (the width does not), so it sets the margin in both directions.
    """
    x1, y1, x2, y2 = _extent(track_boxes)
    pad = (y2 - y1) * margin + margin_px
    return x1 - pad, y1 - pad, x2 + pad, y2 + pad


@dataclass(frozen=True)
class RegionParams:
    margin: float = param(1.0, "search-region margin on every side of a track's predicted box, as a "
                               "fraction of the box height", ge=0.0)
    margin_px: float = param(0.0, "extra search-region margin on every side, in pixels", ge=0.0)


@dataclass(frozen=True)
class IntegralParams(RegionParams):
    cells_x: int = param(16, "grid columns over the frame width (paper: 16)", ge=1)
    cells_y: int = param(8, "grid rows over the frame height (paper: 8)", ge=1)
    share_regions: bool = param(True, "answer each distinct cell region once and share the answer between "
                                      "the tracks snapped to it, where that halves the lookups (same result)")


class NoBlocking(BlockingStage[NoParams]):
    """Every (track, detection) pair is a candidate."""

    name = "none"
    Params = NoParams
    active = False

    def candidates(self, track_boxes: np.ndarray, detections: Detections, frame: Frame) -> Candidates:
        return Candidates.dense(len(track_boxes), len(detections))


_IOU_CHUNK = 1 << 17  # pairs per chunk of the pairwise tests: a chunk's arrays stay in cache
_LOOP_MIN_DETS = 64  # integral image: numpy cumsum up to this many detections, grid-line loops above
_SHARE_MIN_PAIRS = 1 << 17  # integral: share region answers only from this many (track, det) pairs


class IoUBlocking(BlockingStage[RegionParams]):
    """Detections whose box meets the track's search region (exact test on every pair)."""

    name = "iou"
    Params = RegionParams

    def candidates(self, track_boxes: np.ndarray, detections: Detections, frame: Frame) -> Candidates:
        n_t, n_d = len(track_boxes), len(detections)
        if n_t == 0 or n_d == 0:
            return _empty(n_t, n_d)
        rx1, ry1, rx2, ry2 = search_regions(track_boxes, self.params.margin, self.params.margin_px)
        dx1, dy1, dx2, dy2 = _extent(detections.boxes)
        # Tracks in chunks whose (rows, D) masks stay cache-resident (about 2x faster than one
        # (T, D) pass at T = D = 3000). Per chunk: one boolean pass per side, combined in place; NaN
        # compares False, so a NaN box never matches. A flat nonzero + divmod is several times faster
        # than the 2-D np.nonzero and gives the same (track, detection) order.
        rows = max(1, _IOU_CHUNK // n_d)
        found = []
        for s in range(0, n_t, rows):
            e = min(n_t, s + rows)
            hit = dx1[None, :] <= rx2[s:e, None]
            hit &= dx2[None, :] >= rx1[s:e, None]
            hit &= dy1[None, :] <= ry2[s:e, None]
            hit &= dy2[None, :] >= ry1[s:e, None]
            flat = hit.ravel().nonzero()[0]
            if s:
                flat += s * n_d
            found.append(flat)
        t, d = np.divmod(found[0] if len(found) == 1 else np.concatenate(found), n_d)
        return Candidates(t, d, n_t, n_d)


def _cells(x1: np.ndarray, y1: np.ndarray, x2: np.ndarray, y2: np.ndarray, sx: float, sy: float, m_cols: int,
           n_rows: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Grid cells of box corners (monotone in the coordinate, clipped into the border cells), and
    which boxes have a NaN coordinate (their cells are 0 and must be masked by the caller)."""
    c = np.stack((x1, x2, y1, y2))
    bad = np.isnan(c).any(axis=0)
    c *= np.array([[sx], [sx], [sy], [sy]])
    np.floor(c, out=c)
    np.fmax(c, 0.0, out=c)  # fmax maps NaN to 0 too
    np.minimum(c, np.array([[m_cols - 1], [m_cols - 1], [n_rows - 1], [n_rows - 1]]), out=c)
    ci = c.astype(np.intp)
    return ci[0], ci[2], ci[1], ci[3], bad


def _count_dtype(n_cells: int) -> type:
    """Smallest unsigned dtype holding any cell count (<= n_cells): then no nonzero count wraps to 0."""
    for dt in (np.uint8, np.uint16, np.uint32):
        if n_cells <= np.iinfo(dt).max:
            return dt
    return np.uint64


class IntegralBlocking(BlockingStage[IntegralParams]):
    """MIFT's 3D integral image: detections in the grid cells that the track's search region touches."""

    name = "integral"
    Params = IntegralParams

    def candidates(self, track_boxes: np.ndarray, detections: Detections, frame: Frame) -> Candidates:
        p = self.params
        n_t, n_d = len(track_boxes), len(detections)
        if n_t == 0 or n_d == 0:
            return _empty(n_t, n_d)
        dx1, dy1, dx2, dy2 = _extent(detections.boxes)
        rx1, ry1, rx2, ry2 = search_regions(track_boxes, p.margin, p.margin_px)
        width, height = _grid_extent(frame, dx2, dy2)
        m_cols, n_rows = p.cells_x, p.cells_y
        sx, sy = m_cols / width, n_rows / height

        integral = self.integral_image(dx1, dy1, dx2, dy2, sx, sy, m_cols, n_rows)
        flat = integral.reshape(-1, n_d)  # row n * (M + 1) + m holds the D-vector I(m - 1, n - 1)

        # Each track's region in cells, inclusive; the zero border of `integral` makes index -1 read 0.
        x1, y1, x2, y2, bad = _cells(rx1, ry1, rx2, ry2, sx, sy, m_cols, n_rows)
        stride = m_cols + 1
        lo, hi = y1 * stride, (y2 + 1) * stride
        # Eq. 7 as (I(x2, y2) + I(x1-1, y1-1)) - (I(x2, y1-1) + I(x1-1, y2)): the flat rows of the
        # four corners of every region.
        corners = [hi + x2 + 1, lo + x1, lo + x2 + 1, hi + x1]
        if bad.any():
            for c in corners:
                c[bad] = 0  # I(-1, -1) is all zeros: no candidates

        share = False
        if p.share_regions and n_t * n_d >= _SHARE_MIN_PAIRS:
            # Tracks snapped to the same cells get the same answer: look each region up once, when
            # that at least halves the lookups (below that, or on small frames, spreading the
            # answers back to the tracks costs more than it saves).
            key = ((y2 * n_rows + y1) * m_cols + x2) * m_cols + x1
            key[bad] = -1
            _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
            inverse = inverse.reshape(-1)
            share = 2 * first.size <= n_t
            if share:
                corners = [c[first] for c in corners]
        if not share:
            found = [_offset(np.flatnonzero(hit), start, n_d) for start, hit in _query(flat, corners, n_d)]
            t, d = np.divmod(_cat(found), n_d)
            return Candidates(t, d, n_t, n_d)
        found = [_offset(np.flatnonzero(hit), start, n_d) for start, hit in _query(flat, corners, n_d)]
        r, d = np.divmod(_cat(found), n_d)  # (region, detection) pairs, sorted by region
        per_region = np.bincount(r, minlength=first.size)
        return _expand(d, per_region, per_region[inverse], inverse, n_t, n_d)

    @staticmethod
    def integral_image(dx1: np.ndarray, dy1: np.ndarray, dx2: np.ndarray, dy2: np.ndarray, sx: float,
                       sy: float, m_cols: int, n_rows: int) -> np.ndarray:
        """(N+1, M+1, D) integral image of the one-hot cell map, with a zero first row and column.

        f(m, n) is the D-dim indicator of the detections overlapping cell (m, n) (the paper's feature map); the
        integral image I(m, n) = sum of f(m', n') over m' <= m, n' <= n (Eq. 5) is built by two
        passes of running sums over the grid lines, the recursion of Eq. 6 taken one axis at a time.
        """
        n_d = dx1.shape[0]
        cx1, cy1, cx2, cy2, bad = _cells(dx1, dy1, dx2, dy2, sx, sy, m_cols, n_rows)
        if bad.any():
            cx1[bad], cx2[bad] = 1, 0  # an empty column range: the detection is in no cell
        gm = np.arange(m_cols)[:, None]
        gn = np.arange(n_rows)[:, None]
        in_col = (cx1 <= gm) & (gm <= cx2)  # (M, D)
        in_row = (cy1 <= gn) & (gn <= cy2)  # (N, D)
        integral: np.ndarray = np.zeros((n_rows + 1, m_cols + 1, n_d), dtype=_count_dtype(m_cols * n_rows))
        np.logical_and(in_row[:, None, :], in_col[None, :, :], out=integral[1:, 1:], casting="unsafe")
        if n_d <= _LOOP_MIN_DETS:
            np.cumsum(integral, axis=0, out=integral)
            np.cumsum(integral, axis=1, out=integral)
            return integral
        # Loops over grid lines (M + N of them), each one vector op over cells x detections:
        # numpy's cumsum along an outer axis of a small-int array is ~6x slower at D = 3000 (and
        # ~2x faster below D = 64, hence the branch above).
        for n in range(2, n_rows + 1):
            integral[n] += integral[n - 1]
        for m in range(2, m_cols + 1):
            integral[:, m] += integral[:, m - 1]
        return integral


def _grid_extent(frame: Frame, dx2: np.ndarray, dy2: np.ndarray) -> tuple[float, float]:
    """The grid spans the frame; where the frame size is unknown (<= 0), the detections' extent."""
    width, height = float(frame.sequence.width), float(frame.sequence.height)
    if width > 0 and height > 0:
        return width, height
    ok = np.isfinite(dx2) & np.isfinite(dy2)
    ext_w = float(dx2[ok].max()) if ok.any() else 1.0
    ext_h = float(dy2[ok].max()) if ok.any() else 1.0
    return (width if width > 0 else max(ext_w, 1.0)), (height if height > 0 else max(ext_h, 1.0))


def _query(flat: np.ndarray, corners: list[np.ndarray], n_d: int):
    """Eq. 7 for regions in chunks whose (rows, D) gathers stay cache-resident, as in `iou`.

    Yields (first region of the chunk, (rows, D) bool: detection d has a cell in the region).
    """
    c0, c1, c2, c3 = corners
    rows = max(1, _IOU_CHUNK // n_d)
    for s in range(0, c0.shape[0], rows):
        e = s + rows
        # Unsigned wrap-around is harmless: the true count is in [0, M*N] and the dtype holds M*N.
        a = np.take(flat, c0[s:e], axis=0)
        a += np.take(flat, c1[s:e], axis=0)
        b = np.take(flat, c2[s:e], axis=0)
        b += np.take(flat, c3[s:e], axis=0)
        yield s, a != b


def _offset(flat_idx: np.ndarray, first_row: int, n_d: int) -> np.ndarray:
    if first_row:
        flat_idx += first_row * n_d
    return flat_idx


def _cat(parts: list[np.ndarray]) -> np.ndarray:
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


def _expand(d: np.ndarray, per_region: np.ndarray, count: np.ndarray, inverse: np.ndarray, n_t: int,
            n_d: int) -> Candidates:
    """Detections d of each region (sorted by region) -> pairs (track, det) sorted by track: a ragged gather.

    `per_region` counts the detections of each region, `count` those of each track's region.
    """
    region_start = np.cumsum(per_region) - per_region
    total = int(count.sum())
    track = np.repeat(np.arange(n_t, dtype=np.intp), count)
    out_start = np.cumsum(count) - count
    # Output slot k of track t reads d[region_start[region of t] + (k - out_start[t])].
    src = np.arange(total, dtype=np.intp)
    src -= np.repeat(out_start - region_start[inverse], count)
    return Candidates(track, d[src], n_t, n_d)


@hookimpl
def register_stages():
    return [NoBlocking, IoUBlocking, IntegralBlocking]
