"""Appearance-feature extraction for a tracker: crop boxes out of a frame, embed them in fixed-size batches.

    ex = ReidExtractor("mifnet")                  # or "osnet"; weights default to the ones shipped in the package
    features, visibility = ex.embed(frame_bgr, boxes_tlbr)

* ``frame_bgr``: (H, W, 3) uint8, OpenCV colour order.  ``boxes_tlbr``: (N, 4) float ``x1, y1, x2, y2`` in pixels.
* Boxes are clipped to the image.  A box with nothing left inside the image (or a non-finite coordinate) is
  *degenerate*: its feature row is all zeros (cosine similarity 0 to anything, so it never looks like a match) and
  its visibility 0; :attr:`ReidExtractor.last_valid` tells which rows were real.  Every other row is unit-norm.
* Crops are embedded in batches of ``batch_size`` (default 26, the paper's).  The last, partial batch is **not**
  padded by default: the models run in eval mode (BatchNorm uses its running statistics), so a crop's feature does
  not depend on what else is in its batch, and padding would only burn CPU.  ``pad_last=True`` pads it with zeros to
  the full batch size, the paper's literal fixed-batch behaviour (same features, constant per-batch latency).
* ``features`` is (N, 512) float32; ``visibility`` is (N,) float32 in [0, 1] for the paper model and ``None`` for
  OSNet.  ``num_threads`` calls ``torch.set_num_threads`` (a process-wide torch setting).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch
from torch.nn import functional as F

from mifkit.errors import MifkitError
from mifkit.reid.data import to_model_input


def _clip_boxes(boxes: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Integer crop windows (x1, y1, x2, y2) clipped to the image, and a validity mask."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    finite = np.asarray(np.isfinite(b).all(axis=1))
    b = np.where(finite[:, None], b, 0.0)
    x1 = np.floor(np.clip(b[:, 0], 0, width)).astype(np.int64)
    y1 = np.floor(np.clip(b[:, 1], 0, height)).astype(np.int64)
    x2 = np.ceil(np.clip(b[:, 2], 0, width)).astype(np.int64)
    y2 = np.ceil(np.clip(b[:, 3], 0, height)).astype(np.int64)
    valid = finite & (x2 - x1 >= 1) & (y2 - y1 >= 1)
    return np.stack([x1, y1, x2, y2], axis=1), valid


class ReidExtractor:
    """Embeds person boxes with OSNet x0.25 (``"osnet"``) or the paper's model (``"mifnet"``)."""

    def __init__(self, model: str = "mifnet", weights: str | Path | None = None, *, device: str = "cpu",
                 batch_size: int = 26, num_threads: int | None = None, pad_last: bool = False) -> None:
        if batch_size < 1:
            raise MifkitError("batch size must be >= 1", key="batch_size")
        if num_threads is not None:
            if num_threads < 1:
                raise MifkitError("num_threads must be >= 1", key="num_threads")
            torch.set_num_threads(int(num_threads))
        if device.startswith("cuda") and not torch.cuda.is_available():
            raise MifkitError("CUDA requested but not available", key="device")
        self.kind = model
        self.device = torch.device(device)
        self.batch_size = int(batch_size)
        self.pad_last = bool(pad_last)
        self.model: torch.nn.Module
        self.input_size: tuple[int, ...]
        if model == "osnet":
            from mifkit.reid.osnet import INPUT_SIZE, load_osnet
            self.model = load_osnet(weights)
            self.input_size = INPUT_SIZE
            self.has_visibility = False
        elif model == "mifnet":
            from mifkit.reid.checkpoint import load_mifnet
            self.model, self.checkpoint = load_mifnet(weights)
            self.input_size = tuple(self.model.config.input_size)
            self.has_visibility = True
        else:
            raise MifkitError(f"unknown re-id model {model!r} (osnet or mifnet)", key="model")
        self.model.to(self.device).eval()
        self.feature_dim = 512
        self.last_valid = np.zeros(0, dtype=bool)

    @classmethod
    def from_model(cls, model: torch.nn.Module, input_size: tuple[int, int], has_visibility: bool, *,
                   device: str = "cpu", batch_size: int = 26, pad_last: bool = False) -> "ReidExtractor":
        """Wrap an in-memory model (e.g. during training or evaluation)."""
        self = cls.__new__(cls)
        self.kind = "custom"
        self.device = torch.device(device)
        self.batch_size = int(batch_size)
        self.pad_last = bool(pad_last)
        self.model = model.to(self.device).eval()
        self.input_size = tuple(input_size)
        self.has_visibility = has_visibility
        self.feature_dim = 512
        self.last_valid = np.zeros(0, dtype=bool)
        return self

    # ------------------------------------------------------------------ core
    def _forward(self, batch: np.ndarray) -> tuple[torch.Tensor, torch.Tensor | None]:
        x = to_model_input(batch).to(self.device)
        out = self.model(x)
        if self.has_visibility:
            emb, vis = out
        else:
            emb, vis = out, None
        return F.normalize(emb.float(), dim=1), vis

    @torch.inference_mode()
    def embed_resized(self, crops: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Embed crops already resized to the model input: (N, H, W, 3) uint8 BGR."""
        n = crops.shape[0]
        feats = np.zeros((n, self.feature_dim), dtype=np.float32)
        vis = np.zeros(n, dtype=np.float32) if self.has_visibility else None
        bs = self.batch_size
        for start in range(0, n, bs):
            chunk = crops[start:start + bs]
            m = chunk.shape[0]
            if self.pad_last and m < bs:
                chunk = np.concatenate([chunk, np.zeros((bs - m,) + chunk.shape[1:], dtype=chunk.dtype)])
            f, v = self._forward(chunk)
            feats[start:start + m] = f[:m].cpu().numpy()
            if vis is not None and v is not None:
                vis[start:start + m] = v[:m].float().cpu().numpy()
        return feats, vis

    def resize(self, crops: list[np.ndarray]) -> np.ndarray:
        h, w = self.input_size
        out = np.empty((len(crops), h, w, 3), dtype=np.uint8)
        for i, c in enumerate(crops):
            interp = cv2.INTER_AREA if c.shape[0] > h else cv2.INTER_LINEAR
            out[i] = cv2.resize(c, (w, h), interpolation=interp)
        return out

    def embed_crops(self, crops: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray | None]:
        """Embed a list of BGR crops of any size."""
        return self.embed_resized(self.resize(crops))

    def embed(self, frame_bgr: np.ndarray, boxes_tlbr) -> tuple[np.ndarray, np.ndarray | None]:
        """Features (N, 512) float32 and visibility (N,) float32 (None for OSNet) of the boxes in a frame."""
        frame = np.asarray(frame_bgr)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise MifkitError(f"frame must be (H, W, 3) uint8 BGR, got {frame.shape} {frame.dtype}", key="frame")
        boxes = np.asarray(boxes_tlbr, dtype=np.float64)
        if boxes.size == 0:
            self.last_valid = np.zeros(0, dtype=bool)
            return (np.zeros((0, self.feature_dim), np.float32),
                    np.zeros(0, np.float32) if self.has_visibility else None)
        if boxes.ndim != 2 or boxes.shape[1] != 4:
            raise MifkitError(f"boxes must be (N, 4) x1,y1,x2,y2, got {boxes.shape}", key="boxes")
        H, W = frame.shape[:2]
        win, valid = _clip_boxes(boxes, W, H)
        n = len(boxes)
        feats = np.zeros((n, self.feature_dim), dtype=np.float32)
        vis = np.zeros(n, dtype=np.float32) if self.has_visibility else None
        idx = np.flatnonzero(valid)
        if idx.size:
            crops = [frame[win[i, 1]:win[i, 3], win[i, 0]:win[i, 2]] for i in idx]
            f, v = self.embed_crops(crops)
            feats[idx] = f
            if vis is not None:
                vis[idx] = v
        self.last_valid = valid
        return feats, vis


def batched_embed(model: torch.nn.Module, crops: list[np.ndarray], input_size: tuple[int, int],
                  has_visibility: bool, batch_size: int = 64, device: str = "cpu", flip_average: bool = False,
                  progress: bool = False, desc: str = "embed") -> tuple[np.ndarray, np.ndarray | None]:
    """Embed many crops (evaluation, teacher features): optional horizontal-flip averaging, tqdm bar."""
    ex = ReidExtractor.from_model(model, input_size, has_visibility, device=device, batch_size=batch_size)
    n = len(crops)
    feats = np.zeros((n, 512), dtype=np.float32)
    vis = np.zeros(n, dtype=np.float32) if has_visibility else None
    chunk = max(batch_size * 8, 256)
    rng = range(0, n, chunk)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n, desc=desc, unit="crop", leave=False, mininterval=2.0)
    for s in rng:
        resized = ex.resize(crops[s:s + chunk])
        f, v = ex.embed_resized(resized)
        if flip_average:
            f2, v2 = ex.embed_resized(np.ascontiguousarray(resized[:, :, ::-1]))
            f = f + f2
            f /= np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-12)
            if v is not None:
                v = 0.5 * (v + v2)
        feats[s:s + len(f)] = f
        if vis is not None:
            vis[s:s + len(f)] = v
        if bar is not None:
            bar.update(len(f))
    if bar is not None:
        bar.close()
    return feats, vis

