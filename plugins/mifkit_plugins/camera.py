"""Built-in camera-motion stages: `none` (identity), `ecc` (Enhanced Correlation Coefficient, Sec. 3.1) and `flow`
(sparse optical flow with a RANSAC fit, a departure from the paper: docs/motion.md), with the estimators they wrap
(`EccCameraMotion`, `FlowCameraMotion`, also usable on their own) and the `WarpGuard` both share.

Convention (the same as the GMC files, see `mifkit.camera.files`): a warp ``A`` (2x3, float64) maps a pixel of
the previous frame to the current one, ``x_cur = A[:, :2] @ x_prev + A[:, 2]``, in full-resolution pixel
coordinates (pixel centres at integer coordinates, as OpenCV uses them).

``findTransformECC(template, input)`` returns W with ``template(x) ~ input(W x)`` (the docs' "use
WARP_INVERSE_MAP to align input to template"). With template = previous frame and input = current frame,
content at x in the previous frame is found at W x in the current one, so W is already ``A``; no inversion.
The benchmark ``benchmarks/ecc_vs_gmc.py`` checks this against the shared GMC files on real frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np

from mifkit.errors import MifkitError
from mifkit.params import NoParams, param
from mifkit.plugins import hookimpl
from mifkit.stages import CameraStage, Detections, Frame, SequenceInfo

_WARP_MODES = {
    "translation": cv2.MOTION_TRANSLATION,
    "euclidean": cv2.MOTION_EUCLIDEAN,
    "affine": cv2.MOTION_AFFINE,
}
# OpenCV >= 4.12 can mask the template too; older versions only mask the input image.
_HAVE_TEMPLATE_MASK = hasattr(cv2, "findTransformECCWithMask")
# an identity correlation this close to 1 leaves nothing for a warp to explain: the gain over it is taken as 0
# (ECC's own correlation is measured over a slightly different region, the warp's, a difference of ~1e-4)
_IDENTITY_EXPLAINS = 1e-3


def identity_warp() -> np.ndarray:
    return np.eye(2, 3, dtype=np.float64)


def is_identity(A: np.ndarray, tol: float = 1e-6, translation_tol: float | None = None) -> bool:
    """True when the linear part is within `tol` of I and the translation within `translation_tol` pixels.

    `translation_tol` defaults to `tol`; give it separately because pixels and the unitless linear part have
    very different scales (e.g. ``tol=1e-3, translation_tol=0.1`` for "the camera did not move").
    """
    A = np.asarray(A, dtype=np.float64)
    if A.shape != (2, 3):
        raise ValueError(f"A must have shape (2, 3), got {A.shape}")
    ttol = tol if translation_tol is None else translation_tol
    return bool(np.all(np.abs(A[:, :2] - np.eye(2)) <= tol) and np.all(np.abs(A[:, 2]) <= ttol))


def warp_points(points: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Apply a 2x3 warp to (N, 2) points."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    A = np.asarray(A, dtype=np.float64)
    return points @ A[:, :2].T + A[:, 2]


def auto_downscale(width: int, max_width: int = 480) -> int:
    """The smallest integer factor that brings `width` to at most `max_width` (640 -> 2, 1920 -> 4)."""
    return max(1, math.ceil(width / max_width))


def _to_gray(frame: np.ndarray) -> np.ndarray:
    frame = np.asarray(frame)
    if frame.ndim == 3 and frame.shape[2] == 1:
        frame = frame[:, :, 0]
    if frame.ndim == 2:
        return frame
    if frame.ndim == 3 and frame.shape[2] == 3:
        return cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    if frame.ndim == 3 and frame.shape[2] == 4:
        return cv2.cvtColor(frame, cv2.COLOR_BGRA2GRAY)
    raise ValueError(f"expected an (H, W) or (H, W, 1|3|4) image, got shape {frame.shape}")


class FrameToFrameMotion:
    """What every image-based estimator shares: the working image (grayscale, shrunk by `downscale`), the
    detection mask, the previous frame, the conversion of a working-image warp to full-resolution pixels,
    the optional `WarpGuard` and the `calls` / `failures` counts. A subclass aligns two working images
    (`_align`, None on failure) and nothing else. `last_gain` is the evidence `_align` may leave for the
    guard's stillness test by evidence (ECC measures it; None where an estimator does not), passed to the
    guard with the warp.
    """

    def __init__(self, downscale: float | None = None, mask_boxes: bool = False,
                 guard: "WarpGuard | None" = None) -> None:
        if downscale is not None and not downscale >= 1:
            raise ValueError(f"downscale must be >= 1 or None (automatic), got {downscale}")
        self.downscale = downscale
        self.mask_boxes = bool(mask_boxes)
        self.guard = guard
        self.calls = 0
        self.failures = 0
        self.last_gain: float | None = None
        self.reset()

    def reset(self) -> None:
        """Forget the previous frame (start of a new sequence); the next `estimate` returns the identity."""
        self._prev: np.ndarray | None = None
        self._prev_mask: np.ndarray | None = None
        self._full_shape: tuple[int, int] | None = None
        self._small_size: tuple[int, int] | None = None  # (width, height) of the working image
        self._prev_boxes: np.ndarray | None = None  # full-resolution detections of the previous frame
        if self.guard is not None:
            self.guard.reset()

    @property
    def effective_downscale(self) -> tuple[float, float] | None:
        """(sx, sy) full-resolution pixels per working pixel, once a frame has been seen."""
        if self._full_shape is None or self._small_size is None:
            return None
        (h, w), (ws, hs) = self._full_shape, self._small_size
        return w / ws, h / hs

    def _prepare(self, frame: np.ndarray) -> np.ndarray:
        gray = _to_gray(frame)
        h, w = gray.shape
        if self._full_shape != (h, w):
            d = auto_downscale(w) if self.downscale is None else float(self.downscale)
            self._small_size = (max(1, round(w / d)), max(1, round(h / d)))
            if self._full_shape is not None:  # the frame size changed: the old frame cannot be aligned
                self._prev = None
                self._prev_mask = None
            self._full_shape = (h, w)
        if self._small_size == (w, h):
            # kept as the next template: never alias a buffer the caller may overwrite
            return gray.copy() if np.shares_memory(gray, np.asarray(frame)) else gray
        return cv2.resize(gray, self._small_size, interpolation=cv2.INTER_AREA)

    def _mask(self, boxes: np.ndarray | None) -> np.ndarray | None:
        if not self.mask_boxes or boxes is None:
            return None
        boxes = np.asarray(boxes, dtype=np.float64)
        if boxes.size == 0:
            return None
        if boxes.ndim != 2 or boxes.shape[1] != 4:
            raise ValueError(f"boxes must have shape (N, 4) as x1, y1, x2, y2, got {boxes.shape}")
        assert self._full_shape is not None and self._small_size is not None  # set by _prepare, called first
        sx, sy = self._full_shape[1] / self._small_size[0], self._full_shape[0] / self._small_size[1]
        ws, hs = self._small_size
        # full-resolution pixel x covers working pixel (x + 0.5) / sx - 0.5; round outwards
        x1 = np.clip(np.floor((boxes[:, 0] + 0.5) / sx - 0.5), 0, ws).astype(int)
        y1 = np.clip(np.floor((boxes[:, 1] + 0.5) / sy - 0.5), 0, hs).astype(int)
        x2 = np.clip(np.ceil((boxes[:, 2] + 0.5) / sx - 0.5) + 1, 0, ws).astype(int)
        y2 = np.clip(np.ceil((boxes[:, 3] + 0.5) / sy - 0.5) + 1, 0, hs).astype(int)
        mask = np.full((hs, ws), 255, dtype=np.uint8)
        for a, b, c, d in zip(x1, y1, x2, y2):
            mask[b:d, a:c] = 0
        if np.count_nonzero(mask) < 0.1 * mask.size:  # boxes cover (almost) everything: masking would starve ECC
            return None
        return mask

    def _to_full(self, W: np.ndarray) -> np.ndarray:
        """Warp between working images -> warp between full-resolution images.

        cv2.resize maps working pixel u to full pixel ``x = S u + c`` with ``c = (S - 1) / 2`` (pixel
        centres), so ``A = [S L S^-1 | S t + c - S L S^-1 c]``.
        """
        scale = self.effective_downscale
        assert scale is not None  # a frame has been seen
        S = np.array(scale)
        c = (S - 1.0) / 2.0
        L = W[:, :2] * S[:, None] / S[None, :]
        t = S * W[:, 2] + c - L @ c
        return np.concatenate([L, t[:, None]], axis=1)

    def estimate(self, frame_bgr: np.ndarray, boxes: np.ndarray | None = None) -> np.ndarray:
        """Warp (2, 3) float64 from the frame given in the previous call to this one (identity the first time).

        `boxes` are this frame's detections as (N, 4) ``x1, y1, x2, y2`` full-resolution pixels; they are
        only used with ``mask_boxes=True``.
        """
        self.calls += 1
        self._forget_last()
        small = self._prepare(frame_bgr)
        mask = self._mask(boxes)
        prev, prev_mask, prev_boxes = self._prev, self._prev_mask, self._prev_boxes
        self._prev, self._prev_mask = small, mask  # the next frame is aligned to this one, whatever happens
        self._prev_boxes = None if boxes is None else np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
        if prev is None:
            return identity_warp()
        A = self._align(prev, prev_mask, small, mask)
        if self.guard is None:
            return identity_warp() if A is None else A
        assert self._full_shape is not None
        h, w = self._full_shape
        return self.guard(A, w, h, prev_boxes, self._prev_boxes, gain=self.last_gain)

    def _forget_last(self) -> None:
        """Clear what the previous call recorded about its alignment (diagnostics a subclass keeps)."""
        self.last_gain = None

    def _align(self, prev: np.ndarray, prev_mask, small: np.ndarray, mask) -> np.ndarray | None:
        """The warp from the previous working image to this one, in full-resolution pixels; None on failure
        (counted in `failures`). The masks are None or uint8 with 0 on the detections left out."""
        raise NotImplementedError


class EccCameraMotion(FrameToFrameMotion):
    """Frame-to-frame camera motion by ECC; keeps the previous frame so each frame is aligned to the one before.

    Parameters (defaults tuned with ``benchmarks/ecc_vs_gmc.py`` on the shared MOT17 frames):

    - `downscale`: compute on the grayscale image shrunk by this factor (INTER_AREA); the warp is converted
      back to full-resolution pixels. None (default) picks ``auto_downscale(width)``: 2 for 640x480, 4 for
      1920x1080: 3-10 ms of CPU per frame at 640x480 and 8-15 ms at 1080p (one thread, this 2-core CPU).
      On the MOT17 1080p frames factor 2 instead of 4 cost ~4x the time for < 0.5 px better agreement.
    - `warp_mode`: ``"euclidean"`` (default: rotation + translation, the paper's/Tracktor's choice),
      ``"translation"`` or ``"affine"``. Euclidean has no zoom; on MOT17 it agreed better with the reference
      than affine (whose extra freedom fits parallax and shear), see the benchmark.
    - `max_iter`, `eps`: ECC termination (iterations, correlation increment); 100 / 1e-5 as in Tracktor.
      Fewer/looser changed nothing measurable on MOT17, tighter only cost time.
    - `gauss_filt_size`: the Gaussian blur ECC applies to both images (odd). 3 agreed with the reference
      0.05-0.2 px better than OpenCV's default 5 on every MOT17 sequence at the same speed (the INTER_AREA
      downscale already smooths); synthetic shifts up to 40 px (640x480) / 120 px (1080p) still converge.
    - `mask_boxes`: exclude the boxes passed to `estimate` (and those of the previous frame) from the
      alignment, so that walking people do not drag the estimate. On by default: on the static-camera
      sequences, where the truth is the identity, it cut the median error from 1.2 to 0.1 px (TUD-Campus)
      and 0.2 to 0.03 px (MOT17-02); on moving cameras it moved ECC 0-0.4 px away from the GMC reference,
      which was itself estimated without masking people. Without boxes nothing is masked.
    - `min_correlation`: a result whose final correlation coefficient is below this counts as a failure.
      ECC often "converges" to a wrong warp without raising when the motion is too large; on the MOT17 and
      TUD frames real pairs reach 0.94-0.999 while such false optima scored 0.27-0.66. 0 disables the check.

    A failure (cv2.error, a non-finite warp, or a correlation below `min_correlation`) returns the identity
    and increments `failures`; `calls` counts every `estimate` call (the first one included).

    `guard` (a `WarpGuard`, optional) also rejects warps that converged but are not a pedestrian camera's
    frame-to-frame motion, or that the detections contradict; a rejected or failed frame then returns the
    guard's fallback (the identity, or the last trusted warp) instead of the identity.

    When the guard's stillness test by evidence is on (``guard.still_gain_below > 0``), each converged frame
    also gets `last_gain`, the relative correlation gain of the warp over the identity,
    ``(cc1 - cc0) / (1 - cc0)``: cc1 is the correlation ECC returns for its warp, cc0 that of the identity,
    ``cv2.computeECC`` of the two working images blurred exactly as ECC blurs them (float32,
    ``GaussianBlur`` with a `gauss_filt_size` square kernel, sigma from the size), over the pixels both of
    ECC's masks keep, each eroded as ECC erodes it (blurred the same way, kept where >= 0.95); unmasked, the
    whole image (the identity's valid region). When cc0 is within 1e-3 of 1 the identity already explains
    the pair and the gain is 0 (ECC's cc1 is taken over the warp's valid region, which differs by a few
    border pixels; that difference must not be divided by a vanishing 1 - cc0). The gain is passed to the
    guard. It costs two blurs and one ``computeECC`` on
    the working image per frame, and nothing when the test is off (`last_gain` stays None). A static camera's
    background already aligns under the identity, so a warp dragged by walking people gains little; a real
    camera motion gains over the whole image.
    """

    def __init__(self, downscale: float | None = None, warp_mode: str = "euclidean", max_iter: int = 100,
                 eps: float = 1e-5, gauss_filt_size: int = 3, mask_boxes: bool = True,
                 min_correlation: float = 0.7, guard: "WarpGuard | None" = None) -> None:
        if warp_mode not in _WARP_MODES:
            raise ValueError(f"warp_mode must be one of {sorted(_WARP_MODES)}, got {warp_mode!r}")
        if max_iter < 1:
            raise ValueError(f"max_iter must be >= 1, got {max_iter}")
        if gauss_filt_size < 1 or gauss_filt_size % 2 == 0:
            raise ValueError(f"gauss_filt_size must be a positive odd integer, got {gauss_filt_size}")
        self.warp_mode = warp_mode
        self.max_iter = int(max_iter)
        self.eps = float(eps)
        self.gauss_filt_size = int(gauss_filt_size)
        self.min_correlation = float(min_correlation)
        self.last_correlation: float | None = None
        super().__init__(downscale=downscale, mask_boxes=mask_boxes, guard=guard)

    def _forget_last(self) -> None:
        super()._forget_last()
        self.last_correlation = None

    def _wants_gain(self) -> bool:
        """Whether `_align` computes the correlation gain over the identity (only when the guard tests it)."""
        return self.guard is not None and self.guard.still_gain_below > 0

    def _gain(self, prev: np.ndarray, prev_mask, small: np.ndarray, mask, cc: float) -> float | None:
        """The relative correlation gain of ECC's warp (correlation `cc`) over the identity; None if undefined."""
        k = (self.gauss_filt_size, self.gauss_filt_size)
        p = cv2.GaussianBlur(prev.astype(np.float32), k, 0)
        c = cv2.GaussianBlur(small.astype(np.float32), k, 0)
        both: Any = None
        for m in (prev_mask, mask):
            if m is not None:
                # as ECC erodes a mask: blurred like the images, kept where the blurred mask is >= 0.95, so that
                # the blur does not carry masked-out people into the pixels kept
                kept = cv2.GaussianBlur((m > 0).astype(np.float32), k, 0) >= 0.95
                both = kept if both is None else both & kept
        try:
            cc0 = float(cv2.computeECC(p, c, None if both is None else both.astype(np.uint8)))
        except cv2.error:
            return None
        if not math.isfinite(cc0):
            return None
        if cc0 >= 1.0 - _IDENTITY_EXPLAINS:  # the identity already explains the pair: nothing left to gain
            return 0.0
        return (cc - cc0) / (1.0 - cc0)

    def _align(self, prev: np.ndarray, prev_mask, small: np.ndarray, mask) -> np.ndarray | None:
        """ECC from the previous working image to this one, in full-resolution pixels; None on failure."""
        W: Any = np.eye(2, 3, dtype=np.float32)
        criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, self.max_iter, self.eps)
        mode = _WARP_MODES[self.warp_mode]
        try:
            if _HAVE_TEMPLATE_MASK and (mask is not None or prev_mask is not None):
                ones: Any = None
                if mask is None or prev_mask is None:
                    ones = np.full(small.shape, 255, dtype=np.uint8)
                cc, W = cv2.findTransformECCWithMask(prev, small, prev_mask if prev_mask is not None else ones,
                                                     mask if mask is not None else ones, W, mode, criteria,
                                                     self.gauss_filt_size)
            else:
                cc, W = cv2.findTransformECC(prev, small, W, mode, criteria, mask, self.gauss_filt_size)
        except cv2.error:
            self.failures += 1
            return None
        self.last_correlation = float(cc)
        W = np.asarray(W, dtype=np.float64)
        if not np.isfinite(W).all() or not math.isfinite(cc) or cc < self.min_correlation:
            self.failures += 1
            return None
        if self._wants_gain():
            self.last_gain = self._gain(prev, prev_mask, small, mask, float(cc))
        return self._to_full(W)


_FLOW_MODELS = ("similarity", "affine")


class FlowCameraMotion(FrameToFrameMotion):
    """Frame-to-frame camera motion from sparse optical flow: corners of the previous working image
    (`cv2.goodFeaturesToTrack`), followed into this one by pyramidal Lucas-Kanade, and a warp fitted to the
    pairs by RANSAC (`cv2.estimateAffinePartial2D`: rotation, zoom and translation; or a full affine).

    Why beside ECC: ECC maximises one correlation over the whole image, so walking people pull it; a RANSAC
    fit lets each corner vote and drops the ones that do not follow the majority, the background. Here a
    pair is an inlier only within `ransac_threshold` full-resolution pixels of the fitted warp; a walking
    pedestrian moves 2-5 px per frame in 640x480 to 1080p footage at 25-30 frames/s, so a 2 px bound
    leaves them out, while Lucas-Kanade's own error on a textured corner is a fraction of a pixel.
    The corners are picked per cell of a `grid` x `grid` partition of the image, at most
    ``max_corners / grid**2`` in each and the quality relative to the cell's best corner, and at least
    `min_distance` (a fraction of the working image's width) apart: each region of the image gets an equal
    vote, so a high-contrast crowd cannot outvote the background by its corner count alone (with one cell,
    the corners of a strongly textured person can outnumber a plain background's).

    A failure (fewer than `min_inliers` pairs agreeing, or fewer than `min_inlier_ratio` of the pairs
    followed: a fit to noise, as when the frame goes blank; no corner found, a non-finite warp, cv2.error)
    returns the guard's fallback (the identity without a guard) and counts in `failures`. `last_pairs` and
    `last_inliers` hold the number of corner pairs followed and the inlier count of the last fit (None when
    there was none). Deterministic: OpenCV's RANSAC
    draws its samples from a generator seeded afresh on every call.
    """

    def __init__(self, downscale: float | None = None, model: str = "similarity", max_corners: int = 1000,
                 quality: float = 0.01, min_distance: float = 0.01, grid: int = 4, ransac_threshold: float = 2.0,
                 min_inliers: int = 10, min_inlier_ratio: float = 0.1, mask_boxes: bool = False,
                 guard: "WarpGuard | None" = None) -> None:
        if model not in _FLOW_MODELS:
            raise ValueError(f"model must be one of {list(_FLOW_MODELS)}, got {model!r}")
        if max_corners < 3:
            raise ValueError(f"max_corners must be >= 3, got {max_corners}")
        if not 0 < quality < 1:
            raise ValueError(f"quality must be > 0 and < 1, got {quality}")
        if not 0 <= min_distance < 1:
            raise ValueError(f"min_distance must be >= 0 and < 1 (a fraction of the width), got {min_distance}")
        if not ransac_threshold > 0:
            raise ValueError(f"ransac_threshold must be > 0, got {ransac_threshold}")
        if isinstance(grid, bool) or int(grid) != grid or not 1 <= grid <= 16:
            raise ValueError(f"grid must be an integer from 1 to 16, got {grid!r}")
        if min_inliers < 3:
            raise ValueError(f"min_inliers must be >= 3, got {min_inliers}")
        if not 0 <= min_inlier_ratio <= 1:
            raise ValueError(f"min_inlier_ratio must be in [0, 1], got {min_inlier_ratio}")
        self.model = model
        self.max_corners = int(max_corners)
        self.quality = float(quality)
        self.min_distance = float(min_distance)
        self.grid = int(grid)
        self.ransac_threshold = float(ransac_threshold)
        self.min_inliers = int(min_inliers)
        self.min_inlier_ratio = float(min_inlier_ratio)
        self.last_inliers: int | None = None
        self.last_pairs: int | None = None
        super().__init__(downscale=downscale, mask_boxes=mask_boxes, guard=guard)

    def _forget_last(self) -> None:
        super()._forget_last()
        self.last_inliers = None
        self.last_pairs = None

    def _corners(self, prev: np.ndarray, prev_mask) -> np.ndarray:
        """(N, 1, 2) float32 corners of the working image, picked cell by cell of the grid."""
        h, w = prev.shape
        ys = np.linspace(0, h, self.grid + 1).round().astype(int)
        xs = np.linspace(0, w, self.grid + 1).round().astype(int)
        per_cell = max(1, -(-self.max_corners // self.grid ** 2))
        distance = max(1.0, self.min_distance * w)
        found = []
        for y0, y1 in zip(ys[:-1], ys[1:]):
            for x0, x1 in zip(xs[:-1], xs[1:]):
                if y1 - y0 < 3 or x1 - x0 < 3:
                    continue
                cell_mask = None if prev_mask is None else prev_mask[y0:y1, x0:x1]
                if cell_mask is not None and not cell_mask.any():
                    continue
                pts = cv2.goodFeaturesToTrack(prev[y0:y1, x0:x1], maxCorners=per_cell, qualityLevel=self.quality,
                                              minDistance=distance, mask=cell_mask, blockSize=3)
                if pts is not None:
                    found.append(pts.reshape(-1, 2) + np.array([x0, y0], dtype=np.float32))
        if not found:
            return np.empty((0, 1, 2), dtype=np.float32)
        return np.concatenate(found).astype(np.float32).reshape(-1, 1, 2)

    def _align(self, prev: np.ndarray, prev_mask, small: np.ndarray, mask) -> np.ndarray | None:
        scale = self.effective_downscale
        assert scale is not None  # a frame has been seen
        try:
            corners = self._corners(prev, prev_mask)
            if len(corners) < self.min_inliers:
                self.failures += 1
                return None
            moved, status, _ = cv2.calcOpticalFlowPyrLK(prev, small, corners, None, winSize=(21, 21), maxLevel=3)
            found = status.ravel() == 1
            src, dst = corners[found].reshape(-1, 2), moved[found].reshape(-1, 2)
            if mask is not None and len(dst):  # pairs landing on this frame's detections are left out too
                u = np.clip(np.rint(dst[:, 0]).astype(int), 0, mask.shape[1] - 1)
                v = np.clip(np.rint(dst[:, 1]).astype(int), 0, mask.shape[0] - 1)
                keep = mask[v, u] > 0
                src, dst = src[keep], dst[keep]
            self.last_pairs = len(src)
            if len(src) < self.min_inliers:
                self.failures += 1
                return None
            fit = cv2.estimateAffinePartial2D if self.model == "similarity" else cv2.estimateAffine2D
            # the threshold is in full-resolution pixels; the fit works in working pixels
            W, inliers = fit(src, dst, method=cv2.RANSAC,
                             ransacReprojThreshold=self.ransac_threshold / float(np.mean(scale)))
        except cv2.error:
            self.failures += 1
            return None
        self.last_inliers = 0 if inliers is None else int(np.count_nonzero(inliers))
        if (W is None or self.last_inliers < self.min_inliers or self.last_inliers < self.min_inlier_ratio * len(src)
                or not np.isfinite(W).all()):
            self.failures += 1
            return None
        return self._to_full(np.asarray(W, dtype=np.float64))


def _best_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(a),) the highest IoU of each box of `a` with any box of `b` (both (N, 4) x1, y1, x2, y2)."""
    x1 = np.maximum(a[:, None, 0], b[None, :, 0])
    y1 = np.maximum(a[:, None, 1], b[None, :, 1])
    x2 = np.minimum(a[:, None, 2], b[None, :, 2])
    y2 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0).max(axis=1)


def warp_plausibility(A: np.ndarray, width: int, height: int) -> tuple[float, float, float, float]:
    """(zoom change |s - 1|, anisotropy s_max / s_min - 1, |rotation| in degrees, centre shift / width) of a warp.

    `s` is the geometric mean of the singular values of the linear part (the zoom), the anisotropy its shear
    and aspect change, and the shift is how far the image centre moves (so a rotation about the top-left
    origin is not counted as a translation): measures a
    pedestrian camera bounds frame to frame (on the MOT17/MOT20 GMC files: zoom <= 3.6 %, no shear,
    rotation <= 2.6 deg, centre shift <= 0.06 of the width, even on the hand-held and vehicle cameras).
    """
    L = A[:, :2]
    s_max, s_min = np.linalg.svd(L, compute_uv=False)
    scale = math.sqrt(max(s_max * s_min, 0.0))
    aniso = s_max / s_min - 1.0 if s_min > 0 else math.inf
    rot = abs(math.degrees(math.atan2(L[1, 0] - L[0, 1], L[0, 0] + L[1, 1])))
    centre = np.array([(width - 1) / 2.0, (height - 1) / 2.0])
    shift = float(np.linalg.norm(L @ centre + A[:, 2] - centre))
    return abs(scale - 1.0), aniso, rot, shift / width


def corner_motion(A: np.ndarray, width: int, height: int) -> float:
    """The largest displacement (px) of the four image corners under the warp."""
    corners = np.array([[0.0, 0.0], [width - 1.0, 0.0], [0.0, height - 1.0], [width - 1.0, height - 1.0]])
    return float(np.linalg.norm(corners @ A[:, :2].T + A[:, 2] - corners, axis=1).max())


class WarpGuard:
    """Decides whether a converged ECC warp can be trusted, and what a frame gets when it cannot.

    A warp is rejected when it is implausible for a pedestrian camera (zoom, shear, rotation or shift per
    frame beyond the bounds; `warp_plausibility`) or when the detections contradict it: warping the
    previous frame's detections must not move them clearly further from this frame's detections than
    leaving them in place does (the median best IoU may drop by at most `max_iou_drop`; needs at least
    `min_boxes` boxes in both frames). People move little between two frames, so a warp that throws every
    box off its person is the camera stage's error, not the scene's.

    On a rejected or failed frame, `fallback` "identity" assumes a still camera for that frame; "previous"
    repeats the last trusted warp (a camera panning smoothly), for at most `max_repeat` frames in a row,
    then the identity.

    A trusted warp that moves no image corner by `still_below` pixels or more is returned as the identity
    (counted in `still`): that is below what ECC can tell from noise (0.1-0.4 px from the reference on
    static cameras), and a motion model reading the camera's speed from the warp (MI's Ic) should see a
    still camera there, not jitter. 0 keeps every warp as estimated.

    The windowed stillness test (`still_window` N > 0) also returns the identity when the median corner
    motion of the last N trusted warps, this frame's included, is below `still_window_below` pixels
    (counted in `still` too). It is causal (only this and earlier frames; fewer than N at the start of a
    sequence) and reads the raw warps, before any deadband. A static camera whose estimate walking people
    drag by 1-2 px, with single frames above the per-frame deadband, stays still; a slow steady pan,
    whose every frame moves the corners, passes. Rejected and failed frames do not enter the window.
    0 (the default) turns the test off.

    The stillness test by evidence (`still_gain_below` > 0) returns a trusted warp as the identity when its
    relative correlation gain over the identity, ``gain = (cc1 - cc0) / (1 - cc0)`` (given by the caller,
    `EccCameraMotion`), is below `still_gain_below` (counted in `still` too). A static camera's background
    already aligns under the identity, so a warp dragged by walking people improves the correlation only on
    the few people (gain 0.01-0.15 on the static shared sequences); a real camera motion improves it over
    the whole image (median 0.35-0.83 on the moving clips). It does not look at the warp's size. A call
    without a gain (None: unknown) is not tested. 0 (the default) turns the test off.
    """

    def __init__(self, max_scale_change: float = 0.05, max_anisotropy: float = 0.05, max_rotation: float = 3.0,
                 max_translation: float = 0.1, max_iou_drop: float = 0.25, min_boxes: int = 3,
                 fallback: str = "identity", max_repeat: int = 5, still_below: float = 0.0,
                 still_window: int = 0, still_window_below: float = 2.0, still_gain_below: float = 0.0) -> None:
        if fallback not in ("identity", "previous"):
            raise ValueError(f"fallback must be 'identity' or 'previous', got {fallback!r}")
        if isinstance(still_window, bool) or int(still_window) != still_window or still_window < 0:
            raise ValueError(f"still_window must be a non-negative integer, got {still_window!r}")
        if not still_window_below >= 0:
            raise ValueError(f"still_window_below must be >= 0, got {still_window_below!r}")
        if not 0 <= still_gain_below < 1:
            raise ValueError(f"still_gain_below must be >= 0 and < 1, got {still_gain_below!r}")
        self.max_scale_change = float(max_scale_change)
        self.max_anisotropy = float(max_anisotropy)
        self.max_rotation = float(max_rotation)
        self.max_translation = float(max_translation)
        self.max_iou_drop = float(max_iou_drop)
        self.min_boxes = int(min_boxes)
        self.fallback = fallback
        self.max_repeat = int(max_repeat)
        self.still_below = float(still_below)
        self.still_window = int(still_window)
        self.still_window_below = float(still_window_below)
        self.still_gain_below = float(still_gain_below)
        self.still = 0
        self.failed = 0  # frames ECC itself failed on (counted by the estimator as failures too)
        self.implausible = 0
        self.disagreements = 0
        self.fallbacks = 0
        self.reset()

    def reset(self) -> None:
        self._last: np.ndarray | None = None
        self._repeats = 0
        # corner motions (px) of the last `still_window` trusted warps, a ring buffer; `_seen` counts them all
        self._motions = np.zeros(max(self.still_window, 1), dtype=np.float64)
        self._seen = 0

    def window_still(self, motion: float) -> bool:
        """Record this trusted warp's corner motion; True when the median over the window is below the bound."""
        if self.still_window <= 0:
            return False
        self._motions[self._seen % self.still_window] = motion
        self._seen += 1
        return bool(np.median(self._motions[:min(self._seen, self.still_window)]) < self.still_window_below)

    def plausible(self, A: np.ndarray, width: int, height: int) -> bool:
        scale, aniso, rot, shift = warp_plausibility(A, width, height)
        return (scale <= self.max_scale_change and aniso <= self.max_anisotropy and rot <= self.max_rotation
                and shift <= self.max_translation)

    def agrees(self, A: np.ndarray, prev_boxes: np.ndarray | None, boxes: np.ndarray | None) -> bool:
        if self.max_iou_drop >= 1.0 or prev_boxes is None or boxes is None:
            return True
        if len(prev_boxes) < self.min_boxes or len(boxes) < self.min_boxes:
            return True
        from mifkit.geometry import warp_boxes

        still = float(np.median(_best_iou(prev_boxes, boxes)))
        moved = float(np.median(_best_iou(warp_boxes(prev_boxes, A), boxes)))
        return moved >= still - self.max_iou_drop

    def __call__(self, A: np.ndarray | None, width: int, height: int, prev_boxes: np.ndarray | None,
                 boxes: np.ndarray | None, gain: float | None = None) -> np.ndarray:
        if A is None:
            self.failed += 1
        elif not self.plausible(A, width, height):
            self.implausible += 1
            A = None
        elif not self.agrees(A, prev_boxes, boxes):
            self.disagreements += 1
            A = None
        if A is not None:
            self._last, self._repeats = A, 0
            still = False
            if self.still_below > 0 or self.still_window > 0:
                motion = corner_motion(A, width, height)
                # the window is updated on every trusted frame, whatever the per-frame deadband says
                in_window = self.window_still(motion)
                still = motion < self.still_below or in_window
            if self.still_gain_below > 0 and gain is not None and gain < self.still_gain_below:
                still = True
            if still:
                self.still += 1
                return identity_warp()
            return A
        self.fallbacks += 1
        if self.fallback == "previous" and self._last is not None and self._repeats < self.max_repeat:
            self._repeats += 1
            return self._last.copy()
        return identity_warp()


# ---------------------------------------------------------------------------------------------- stages

class NoCameraMotion(CameraStage[NoParams]):
    """No camera motion: identity warp (static cameras, or motion stages that ignore the camera)."""

    name = "none"
    active = False

    def estimate(self, frame: Frame, detections: Detections) -> np.ndarray:
        return np.eye(2, 3)


@dataclass(frozen=True)
class GuardedCameraParams:
    """The parameters every image-based camera stage shares: its working image and its `WarpGuard`."""

    downscale: float | None = param(None, "work on the grayscale image shrunk by this factor; null = automatic "
                                          "(width brought to <= 480 px: 2 for 640x480, 4 for 1080p)", ge=1.0)
    mask_detections: bool = param(False, "leave this frame's (and the previous frame's) detections out of the "
                                         "alignment, so walking people do not drag the estimate (more accurate "
                                         "camera motion; for tracking, see docs/motion.md)")
    max_scale_change: float = param(0.05, "a warp whose zoom differs from 1 by more than this per frame is "
                                          "not trusted", ge=0.0)
    max_anisotropy: float = param(0.05, "a warp whose linear part stretches one direction more than the other "
                                        "by more than this (shear, aspect change) is not trusted", ge=0.0)
    max_rotation: float = param(3.0, "a warp rotating by more than this many degrees per frame is not trusted",
                                ge=0.0)
    max_translation: float = param(0.1, "a warp shifting the image by more than this fraction of its width per "
                                        "frame is not trusted", ge=0.0)
    max_iou_drop: float = param(0.25, "a warp that lowers the median best IoU of the previous frame's detections "
                                     "with this frame's by more than this (against no warp) is not trusted; "
                                     "1 disables the check", ge=0.0, le=1.0)
    still_below: float = param(1.0, "a trusted warp moving no image corner by this many pixels is taken as "
                                     "the identity (below the estimate's noise; 0: every warp as estimated)", ge=0.0)
    still_window: int = param(0, "windowed stillness test: a trusted warp is also taken as the identity when the "
                                 "median corner motion of the last this many trusted warps (this one included) "
                                 "is below still_window_below; 0: off", ge=0)
    still_window_below: float = param(2.0, "the windowed stillness test's bound on the median corner motion "
                                           "(px)", ge=0.0)
    fallback: Literal["identity", "previous"] = param(
        "identity", "warp of a frame whose estimate is not trusted: the identity (still camera) or the last "
                    "trusted warp (for at most 5 frames in a row)")


def _guard(params: GuardedCameraParams, still_gain_below: float = 0.0) -> WarpGuard:
    return WarpGuard(max_scale_change=params.max_scale_change, max_anisotropy=params.max_anisotropy,
                     max_rotation=params.max_rotation, max_translation=params.max_translation,
                     max_iou_drop=params.max_iou_drop, fallback=params.fallback, still_below=params.still_below,
                     still_window=params.still_window, still_window_below=params.still_window_below,
                     still_gain_below=still_gain_below)


def _guard_stats(prefix: str, estimator: FrameToFrameMotion, failures: str) -> dict[str, float | int]:
    guard = estimator.guard
    assert guard is not None  # the stages always build their estimator with a guard
    return {f"{prefix}_calls": estimator.calls, f"{prefix}_{failures}": estimator.failures,
            f"{prefix}_implausible": guard.implausible, f"{prefix}_disagreements": guard.disagreements,
            f"{prefix}_fallbacks": guard.fallbacks, f"{prefix}_still": guard.still}


@dataclass(frozen=True)
class EccParams(GuardedCameraParams):
    warp_mode: Literal["translation", "euclidean", "affine"] = param(
        "euclidean", "ECC motion model: translation, euclidean (rotation + translation) or affine")
    max_iter: int = param(100, "ECC termination: maximum iterations", ge=1)
    eps: float = param(1e-5, "ECC termination: minimum correlation increment", gt=0.0)
    gauss_filt_size: int = param(5, "Gaussian blur applied by ECC to both images (odd); the estimator class "
                                    "defaults to 3 (see docs/motion.md, camera motion from images)", ge=1)
    min_correlation: float = param(0.7, "a final correlation below this counts as a non-convergence "
                                        "(the fallback warp is used); 0 disables the check", ge=0.0, le=1.0)
    still_gain_below: float = param(0.0, "stillness test by evidence: a trusted warp whose relative correlation "
                                         "gain over the identity, (cc1 - cc0) / (1 - cc0) on ECC's blurred "
                                         "working images, is below this is taken as the identity (a static "
                                         "camera's background already aligns; walking people drag the warp "
                                         "but gain little); 0: off", ge=0.0, lt=1.0)


class EccCamera(CameraStage[EccParams]):
    """Frame-to-frame camera warp by ECC maximisation (cv2.findTransformECC); a warp it cannot trust
    (`WarpGuard`) is replaced by the fallback for that frame."""

    name = "ecc"
    Params = EccParams
    needs_images = True

    @classmethod
    def check(cls, params: EccParams) -> None:
        if params.gauss_filt_size % 2 == 0:
            raise MifkitError(f"expected an odd number, got {params.gauss_filt_size}", key="gauss_filt_size")

    def __init__(self, params: EccParams, sequence: SequenceInfo) -> None:
        super().__init__(params, sequence)
        self.ecc = EccCameraMotion(downscale=params.downscale, warp_mode=params.warp_mode,
                                   max_iter=params.max_iter, eps=params.eps,
                                   gauss_filt_size=params.gauss_filt_size, mask_boxes=params.mask_detections,
                                   min_correlation=params.min_correlation,
                                   guard=_guard(params, still_gain_below=params.still_gain_below))

    def estimate(self, frame: Frame, detections: Detections) -> np.ndarray:
        return self.ecc.estimate(frame.image(), detections.boxes)

    def stats(self) -> dict[str, float | int]:
        return _guard_stats("ecc", self.ecc, "nonconvergences")


@dataclass(frozen=True)
class FlowParams(GuardedCameraParams):
    model: Literal["similarity", "affine"] = param(
        "similarity", "warp fitted to the corner pairs: similarity (rotation, zoom, translation) or affine")
    max_corners: int = param(1000, "at most this many corners of the previous frame are followed", ge=3)
    quality: float = param(0.01, "corner quality, relative to the best corner of the frame (goodFeaturesToTrack)",
                           gt=0.0, lt=1.0)
    min_distance: float = param(0.01, "least distance between two corners, as a fraction of the working image's "
                                      "width (spreads them over the image)", ge=0.0, lt=1.0)
    grid: int = param(4, "corners are picked in each cell of a grid x grid partition of the image, an equal share "
                         "per cell (so a textured crowd cannot outvote the background)", ge=1, le=16)
    ransac_threshold: float = param(2.0, "a corner pair is an inlier within this many full-resolution pixels of "
                                         "the fitted warp (below a walking person's motion per frame)", gt=0.0)
    min_inliers: int = param(10, "a fit with fewer inliers counts as a failure (the fallback warp is used)", ge=3)
    min_inlier_ratio: float = param(0.1, "a fit whose inliers are fewer than this fraction of the corners followed "
                                         "counts as a failure (a fit to noise)", ge=0.0, le=1.0)
    # the deadband's default for this stage, chosen by leave-one-sequence-out (docs/results.md, "Camera motion
    # from sparse flow"): 0.5 px in 21 of 22 folds; ECC's 1 px was chosen for ECC's noise
    still_below: float = param(0.5, "a trusted warp moving no image corner by this many pixels is taken as "
                                     "the identity (below the estimate's noise; 0: every warp as estimated)", ge=0.0)


class FlowCamera(CameraStage[FlowParams]):
    """Frame-to-frame camera warp from sparse optical flow and a RANSAC fit (walking people are outliers); a
    warp it cannot trust (`WarpGuard`) is replaced by the fallback for that frame. Not the paper's ECC:
    docs/motion.md."""

    name = "flow"
    Params = FlowParams
    needs_images = True

    def __init__(self, params: FlowParams, sequence: SequenceInfo) -> None:
        super().__init__(params, sequence)
        self.flow = FlowCameraMotion(downscale=params.downscale, model=params.model,
                                     max_corners=params.max_corners, quality=params.quality,
                                     min_distance=params.min_distance, grid=params.grid,
                                     ransac_threshold=params.ransac_threshold, min_inliers=params.min_inliers,
                                     min_inlier_ratio=params.min_inlier_ratio, mask_boxes=params.mask_detections,
                                     guard=_guard(params))

    def estimate(self, frame: Frame, detections: Detections) -> np.ndarray:
        return self.flow.estimate(frame.image(), detections.boxes)

    def stats(self) -> dict[str, float | int]:
        return _guard_stats("flow", self.flow, "failures")


@hookimpl
def register_stages():
    return [NoCameraMotion, EccCamera, FlowCamera]
