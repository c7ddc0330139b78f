"""The `hog` detector's `window_scores` pipeline as it was before it was made faster (a29ad3f):
the baseline that `hog_speed.py` times the current one against, in the same process.

Kept here, frozen, only as a speed and correctness reference: argmax + take_along_axis for the
channel choice, int64 np.mod for the bins, two fancy-index scatters into a (pixels, 9) histogram,
then a transposing copy of that histogram into the (64 pixels, tiles x bins) layout of the cell
GEMM. The model (SVM, block weights) and constants are the current module's, which did not change.
"""

from __future__ import annotations

import cv2
import numpy as np

from mifkit_plugins.hog import _DIFF_X, _DIFF_Y, _SQRT_LUT, BINS, BLOCKS_X, BLOCKS_Y, CELL, block_weights, people_svm


def pixel_histograms(image: np.ndarray) -> np.ndarray:
    """(H, W, 9) per-pixel gradient magnitude split between its two nearest orientation bins."""
    img = cv2.LUT(image, _SQRT_LUT)
    if img.ndim == 2:
        img = img[:, :, None]
    h, w, ch = img.shape
    dx = cv2.filter2D(img, cv2.CV_32F, _DIFF_X, borderType=cv2.BORDER_REFLECT_101).reshape(h, w, ch)
    dy = cv2.filter2D(img, cv2.CV_32F, _DIFF_Y, borderType=cv2.BORDER_REFLECT_101).reshape(h, w, ch)
    mags, angles = cv2.cartToPolar(dx.reshape(h, w * ch), dy.reshape(h, w * ch))
    mags, angles = mags.reshape(h, w, ch), angles.reshape(h, w, ch)
    best = np.argmax(mags, axis=2)[:, :, None]  # first channel wins ties
    mag = np.take_along_axis(mags, best, axis=2)[:, :, 0]
    angle = np.take_along_axis(angles, best, axis=2)[:, :, 0] * np.float32(BINS / np.pi) - np.float32(0.5)
    low = np.floor(angle)
    frac = angle - low
    low = np.mod(low.astype(np.int64), BINS)
    high = np.mod(low + 1, BINS)
    out = np.zeros((h * w, BINS), dtype=np.float32)
    flat = np.arange(h * w)
    out[flat, low.ravel()] = (mag * (1.0 - frac)).ravel()
    out[flat, high.ravel()] += (mag * frac).ravel()
    return out.reshape(h, w, BINS)


def block_descriptors(image: np.ndarray) -> np.ndarray:
    """(BY, BX, 36) L2-Hys normalised block histograms on the 8-pixel grid of `image`."""
    hist = pixel_histograms(image)
    ny, nx = image.shape[0] // CELL, image.shape[1] // CELL
    tiles = hist[:ny * CELL, :nx * CELL].reshape(ny, CELL, nx, CELL, BINS).transpose(1, 3, 0, 2, 4)
    tiles = tiles.reshape(CELL * CELL, ny * nx * BINS)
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
    blocks = block_descriptors(image)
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
