"""`hog` detector: Dalal-Triggs HOG features with OpenCV's default people SVM, in numpy.

OpenCV 5 moved `cv2.HOGDescriptor` out of its main package (it is in opencv-contrib now), so this
stage computes the descriptor itself with OpenCV's default layout (64x128 window, 16x16 blocks on
an 8-pixel grid, 2x2 cells of 8x8, 9 unsigned orientation bins, square-root gamma, Gaussian block
weighting, L2-Hys) and scores windows with the people SVM shipped in `mifkit/weights/`
(coefficients from OpenCV, licence beside them). It needs no download, so `mifkit track video.mp4`
runs out of the box. It is a weak detector (2005): expect misses and false alarms; plug in a real
one (`onnx`, or your own stage) for anything that matters.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from mifkit.errors import MifkitError
from mifkit.params import param
from mifkit.stages import Detections, DetectorStage, Frame, SequenceInfo

WIN_W, WIN_H = 64, 128
# Dalal & Triggs (2005): the 64x128 training windows hold the person with about 16 pixels of margin
# on all four sides, so the person's box is the window inset by 16/64 of its width and 16/128 of its
# height on each side (32x96 of 64x128, the aspect of MOTChallenge's pedestrian boxes)
MARGIN_X, MARGIN_Y = 16 / WIN_W, 16 / WIN_H
CELL = 8  # cell size and block stride
BLOCKS_X, BLOCKS_Y = WIN_W // CELL - 1, WIN_H // CELL - 1  # 7 x 15 blocks per window
BINS = 9
_SQRT_LUT = np.sqrt(np.arange(256, dtype=np.float32))  # gamma correction of 8-bit pixels
_DIFF_X = np.array([[-1.0, 0.0, 1.0]], dtype=np.float32)
_DIFF_Y = _DIFF_X.T.copy()


@lru_cache(maxsize=1)
def people_svm() -> tuple[np.ndarray, float]:
    """(105, 36) weights, one row per block of the window (index bx * 15 + by), and the bias."""
    from importlib.resources import files

    raw = np.load(str(files("mifkit") / "weights" / "hog_people_svm.npy")).astype(np.float64)
    return raw[:-1].reshape(BLOCKS_X * BLOCKS_Y, 4 * BINS), float(raw[-1])


@lru_cache(maxsize=1)
def block_weights() -> np.ndarray:
    """(2, 2, 8, 8, 4): weight of each pixel of each 8x8 quadrant of a block in each of its 4 cells
    (cell index cx * 2 + cy): the bilinear tent between cell centres times a Gaussian (sigma 4)."""
    pos = np.arange(2 * CELL, dtype=np.float64)
    cont = (pos + 0.5) / CELL - 0.5  # continuous cell coordinate of each pixel
    tent = np.clip(1.0 - np.abs(cont[:, None] - np.arange(2)[None, :]), 0.0, None)  # (16, 2)
    d = pos - CELL
    gauss = np.exp(-(d[:, None] ** 2 + d[None, :] ** 2) / (2.0 * 4.0 ** 2))  # (16 rows, 16 cols)
    # w[y, x, cx, cy] = gauss[y, x] * tent_x[x, cx] * tent_y[y, cy]
    w = gauss[:, :, None, None] * tent[None, :, :, None] * tent[:, None, None, :]
    w = w.reshape(2 * CELL, 2 * CELL, 4)
    return w.reshape(2, CELL, 2, CELL, 4).transpose(0, 2, 1, 3, 4).copy()


def _strongest_channel(mags: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) magnitude and angle of the channel with the largest magnitude per pixel, the first
    channel winning ties (as argmax would); strict `>` masks on split, contiguous channels and
    in-place updates, because argmax + take_along_axis over the interleaved channel axis and fresh
    arrays for every step cost several times more."""
    m, a = cv2.split(mags), cv2.split(angles)
    mag, angle = m[0], a[0]
    better = np.empty(mag.shape, dtype=bool)
    for c in range(1, len(m)):
        np.greater(m[c], mag, out=better)
        np.copyto(angle, a[c], where=better)
        np.maximum(mag, m[c], out=mag)  # equal magnitudes are equal values, so ties need no mask
    return mag, angle


def tile_histograms(image: np.ndarray) -> np.ndarray:
    """(64, ny * nx * 9) per-pixel gradient magnitude split between its two nearest orientation
    bins, one row per pixel position inside its 8x8 tile and one column per tile and bin: the layout
    of the cell-weighting GEMM in `block_descriptors`, built directly so the 9-bin histogram is never
    transposed (only the magnitude and angle planes are, 2 values per pixel instead of 9).

    Gradients with [-1, 0, 1] on the square root of each channel (mirrored borders), the channel
    with the largest magnitude per pixel, orientation unsigned over 0..180 degrees."""
    img = cv2.LUT(image, _SQRT_LUT)
    h, w = img.shape[:2]
    ch = 1 if img.ndim == 2 else img.shape[2]
    dx = cv2.filter2D(img, cv2.CV_32F, _DIFF_X, borderType=cv2.BORDER_REFLECT_101)
    dy = cv2.filter2D(img, cv2.CV_32F, _DIFF_Y, borderType=cv2.BORDER_REFLECT_101)
    mags, angles = cv2.cartToPolar(dx.reshape(h, w * ch), dy.reshape(h, w * ch))
    mag, angle = _strongest_channel(mags.reshape(h, w, ch), angles.reshape(h, w, ch))
    ny, nx = h // CELL, w // CELL

    def tiled(plane: np.ndarray) -> np.ndarray:  # (H, W) -> (8, 8, ny, nx) flattened
        return plane[:ny * CELL, :nx * CELL].reshape(ny, CELL, nx, CELL).transpose(1, 3, 0, 2).reshape(-1)

    mag, angle = tiled(mag), tiled(angle)
    angle *= np.float32(BINS / np.pi)
    angle -= np.float32(0.5)
    low = np.floor(angle)
    frac = angle - low
    # bin of the lower neighbour, wrapped into 0..8 (floor is -1..17); int32 `remainder` of a value
    # made non-negative is several times cheaper than np.mod on int64
    bins = low.astype(np.int32)
    bins += BINS
    np.remainder(bins, BINS, out=bins)
    lower = np.arange(0, mag.size * BINS, BINS, dtype=np.intp)
    lower += bins
    upper = lower + 1  # the next bin, wrapping 8 -> 0 within the pixel's own 9
    upper[bins == BINS - 1] -= BINS
    # each pixel's two bins differ, so both are plain assignments into one flat view
    out = np.zeros(mag.size * BINS, dtype=np.float32)
    out[lower] = mag * (1.0 - frac)
    out[upper] = mag * frac
    return out.reshape(CELL * CELL, ny * nx * BINS)


def block_descriptors(image: np.ndarray) -> np.ndarray:
    """(BY, BX, 36) L2-Hys normalised block histograms on the 8-pixel grid of `image`."""
    return blocks_from_tiles(tile_histograms(image), image.shape[0] // CELL, image.shape[1] // CELL)


def blocks_from_tiles(tiles: np.ndarray, ny: int, nx: int) -> np.ndarray:
    """`block_descriptors` from the (64 pixels, ny * nx * 9) tile histograms: one column per tile and
    bin, so each quadrant's cell weights are one GEMM."""
    weights = block_weights().reshape(4, CELL * CELL, 4).transpose(0, 2, 1).reshape(16, CELL * CELL)
    cells = (weights.astype(np.float32) @ tiles).reshape(2, 2, 4, ny, nx, BINS)  # (qy, qx, cell, y, x, bin)
    by, bx = ny - 1, nx - 1
    blocks = np.zeros((4, by, bx, BINS), dtype=np.float32)
    for qy in range(2):
        for qx in range(2):
            blocks += cells[qy, qx, :, qy:qy + by, qx:qx + bx]
    blocks = blocks.transpose(1, 2, 0, 3)
    blocks = blocks.reshape(by, bx, 4 * BINS)
    norm = np.sqrt((blocks * blocks).sum(axis=2, keepdims=True)) + 0.1 * 4 * BINS
    blocks = np.minimum(blocks / norm, 0.2)
    return blocks / (np.sqrt((blocks * blocks).sum(axis=2, keepdims=True)) + 1e-3)


def window_scores(image: np.ndarray) -> np.ndarray:
    """(WY, WX) SVM score of every 64x128 window at 8-pixel steps (window (i, j) at x = 8j, y = 8i)."""
    return scores_from_blocks(block_descriptors(image))


def scores_from_blocks(blocks: np.ndarray) -> np.ndarray:
    """`window_scores` from the (BY, BX, 36) block descriptors."""
    weights, bias = people_svm()
    by, bx = blocks.shape[:2]
    wy, wx = by - BLOCKS_Y + 1, bx - BLOCKS_X + 1
    if wy < 1 or wx < 1:
        return np.zeros((0, 0))
    per_block = blocks.astype(np.float64) @ weights.T  # (BY, BX, 105): each block against each window slot
    scores = np.full((wy, wx), bias)
    for sx in range(BLOCKS_X):
        for sy in range(BLOCKS_Y):
            scores += per_block[sy:sy + wy, sx:sx + wx, sx * BLOCKS_Y + sy]
    return scores


def group_boxes(boxes: np.ndarray, scores: np.ndarray, min_members: int,
                eps: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """Merge windows that fire on the same person: clusters of similar boxes (every edge within
    eps x the mean of the two sizes), kept when they have more than `min_members` windows, as the
    mean box with the best member's score; a kept box inside a better-supported one is dropped."""
    if len(boxes) == 0:
        return boxes.reshape(0, 4), scores
    if min_members == 0:
        return boxes, scores
    w = boxes[:, 2] - boxes[:, 0]
    h = boxes[:, 3] - boxes[:, 1]
    delta = eps * 0.5 * (np.minimum(w[:, None], w[None, :]) + np.minimum(h[:, None], h[None, :]))
    close = (np.abs(boxes[:, None, :] - boxes[None, :, :]) <= delta[:, :, None]).all(axis=2)
    n, labels = connected_components(coo_matrix(close), directed=False)
    counts = np.bincount(labels, minlength=n)
    sums = np.zeros((n, 4))
    np.add.at(sums, labels, boxes)
    means = sums / counts[:, None]
    best = np.full(n, -np.inf)
    np.maximum.at(best, labels, scores)
    kept = np.flatnonzero(counts > min_members)
    means, best, counts = means[kept], best[kept], counts[kept]
    mw, mh = means[:, 2] - means[:, 0], means[:, 3] - means[:, 1]
    slack = np.stack([-eps * mw, -eps * mh, eps * mw, eps * mh], axis=1)  # outer box j grown by eps
    outer = means + slack
    inside = ((means[:, None, 0] >= outer[None, :, 0]) & (means[:, None, 1] >= outer[None, :, 1])
              & (means[:, None, 2] <= outer[None, :, 2]) & (means[:, None, 3] <= outer[None, :, 3]))
    stronger = (counts[None, :] > np.maximum(3, counts[:, None])) | (counts[:, None] < 3)
    np.fill_diagonal(inside, False)
    drop = np.asarray((inside & stronger).any(axis=1))
    order = np.lexsort((means[:, 0], -best))[~drop[np.lexsort((means[:, 0], -best))]]
    return means[order], best[order]


@dataclass(frozen=True)
class HogParams:
    win_stride: int = param(8, "window step in pixels, a multiple of 8; larger is faster and misses more", ge=8)
    scale: float = param(1.05, "image pyramid factor between levels; larger is faster and coarser", gt=1.0)
    hit_threshold: float = param(0.0, "minimum SVM score of a window (the raw score scale)")
    group_threshold: int = param(2, "a person needs more than this many overlapping windows; 0 keeps every "
                                    "window ungrouped", ge=0)
    downscale: float = param(1.0, "shrink the image by this factor first: faster, but people under "
                                  "128 x downscale pixels tall are missed", ge=1.0)
    upscale: float = param(1.0, "enlarge the image by this factor first, to find people under 128 pixels "
                                "tall (slower)", ge=1.0)
    max_levels: int = param(64, "at most this many pyramid levels", ge=1)
    box: Literal["person", "window"] = param(
        "person", "person: the detection window inset by its training margin (16 px of 64x128 on each side), "
                  "the person's own box as trackers and ground truth draw it; window: the whole 64x128 "
                  "window, as OpenCV's detectMultiScale returns it (twice the person's width)")


class HogDetector(DetectorStage[HogParams]):
    """HOG + linear SVM people detector (OpenCV's default people model); weak, needs no weights."""

    name = "hog"
    Params = HogParams
    needs_images = True

    def __init__(self, params: HogParams, sequence: SequenceInfo) -> None:
        super().__init__(params, sequence)
        if params.win_stride % CELL:
            raise MifkitError(f"expected a multiple of {CELL}, got {params.win_stride}",
                              key="detector.params.win_stride")
        if params.downscale != 1.0 and params.upscale != 1.0:
            raise MifkitError("set downscale or upscale, not both", key="detector.params.upscale")
        self.windows = 0

    def detect(self, frame: Frame) -> Detections:
        image = frame.image()
        factor = self.params.upscale / self.params.downscale
        height, width = image.shape[:2]
        boxes, scores = [], []
        step = self.params.win_stride // CELL
        level_scale = 1.0
        for _ in range(self.params.max_levels):
            size = (int(round(width * factor / level_scale)), int(round(height * factor / level_scale)))
            if size[0] < WIN_W or size[1] < WIN_H:
                break
            level = image if size == (width, height) else cv2.resize(image, size, interpolation=cv2.INTER_LINEAR)
            grid = window_scores(level)[::step, ::step]
            self.windows += grid.size
            iy, ix = np.nonzero(grid >= self.params.hit_threshold)
            if len(iy):
                # window corners in level pixels -> original pixels (per-axis, exact for the resize)
                sx, sy = width / size[0], height / size[1]
                x0, y0 = ix * self.params.win_stride, iy * self.params.win_stride
                boxes.append(np.column_stack([x0 * sx, y0 * sy, (x0 + WIN_W) * sx, (y0 + WIN_H) * sy]))
                scores.append(grid[iy, ix])
            level_scale *= self.params.scale
        if not boxes:
            return Detections(np.zeros((0, 4)), np.zeros(0))
        all_boxes, all_scores = np.concatenate(boxes), np.concatenate(scores)
        out_boxes, out_scores = group_boxes(all_boxes, all_scores, self.params.group_threshold)
        if self.params.box == "person":  # after grouping, so the windows group exactly as OpenCV's
            inset = (out_boxes[:, 2:] - out_boxes[:, :2]) * np.array([MARGIN_X, MARGIN_Y])
            out_boxes = np.concatenate([out_boxes[:, :2] + inset, out_boxes[:, 2:] - inset], axis=1)
        np.clip(out_boxes[:, 0::2], 0.0, float(width), out=out_boxes[:, 0::2])
        np.clip(out_boxes[:, 1::2], 0.0, float(height), out=out_boxes[:, 1::2])
        return Detections(out_boxes.astype(np.float64), out_scores.astype(np.float64))

    def stats(self) -> dict[str, float | int]:
        return {"hog_windows": self.windows}
