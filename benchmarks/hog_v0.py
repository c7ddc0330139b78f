"""The `hog` detector's `window_scores` pipeline as it was before it was made faster (a29ad3f):
the baseline that `hog_speed.py` times the current one against, in the same process.

Kept here, frozen, only as a speed and correctness reference: argmax + take_along_axis for the
channel choice, int64 np.mod for the bins, two fancy-index scatters into a (pixels, 9) histogram,
then a transposing copy of that histogram into the (64 pixels, tiles x bins) layout of the cell
GEMM. What follows the tile histograms (cell GEMM, block normalisation, SVM sums), the model and
the constants are the current module's, which 6b23dac did not change.
"""

from __future__ import annotations

import cv2
import numpy as np

from mifkit_plugins.hog import _DIFF_X, _DIFF_Y, _SQRT_LUT, BINS, CELL, blocks_from_tiles, scores_from_blocks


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


def window_scores(image: np.ndarray) -> np.ndarray:
    """(WY, WX) SVM window scores through the old histogram and its transposing copy; the block
    normalisation and the SVM sums are the current module's, which did not change."""
    hist = pixel_histograms(image)
    ny, nx = image.shape[0] // CELL, image.shape[1] // CELL
    tiles = hist[:ny * CELL, :nx * CELL].reshape(ny, CELL, nx, CELL, BINS).transpose(1, 3, 0, 2, 4)
    return scores_from_blocks(blocks_from_tiles(tiles.reshape(CELL * CELL, ny * nx * BINS), ny, nx))
