"""Person crops for training and evaluating the re-identification models.

Sources
-------
* **Market-1501** folders ``<root>/{train,val}/<pid>/<pid>_c<cam>s<seq>_<frame>_<n>.jpg``.  ``train/`` and ``val/``
  are merged (``val/`` is just one image per identity set aside); identities are then split *by identity* into a
  training set and a held-out evaluation set with :func:`split_identities` (seeded, deterministic).
  Market-1501 has no visibility labels: its crops are taken as fully visible (target 1.0) and the
  training augmentation pastes synthetic occluders to give the visibility branch real supervision.
* **MOT-format sequences** (``<seq>/gt/gt.txt`` + ``<seq>/img1/*.jpg``): identity = ``<seq>:<id>``, camera = the
  sequence.  A 9-column gt is MOT16/17 (``frame,id,x,y,w,h,flag,class,visibility``): rows with flag 0 or a class other
  than 1 (pedestrian) are skipped and visibility is column 9.  A 10-column gt is MOT15
  (``frame,id,x,y,w,h,flag,wx,wy,wz``): columns 8-10 are world coordinates or -1, never a class or a
  visibility, so every row is a pedestrian and the visibility is *unknown* (stored as NaN).  Unknown visibility is
  left out of the visibility loss and of the visibility MAE (it is never silently read as 1.0).

Images are kept as BGR uint8 arrays (the colour order of a video frame from OpenCV); :func:`to_model_input`
converts a batch to the RGB, ImageNet-normalised NCHW float tensor both models expect.
"""

from __future__ import annotations

import configparser
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch

from mifkit.errors import MifkitError
from mifkit.reid.packaged import IMAGENET_MEAN, IMAGENET_STD

MARKET_NAME = re.compile(r"^(-?\d+)_c(\d+)s(\d+)_(\d+)_(\d+)\.jpg$")


# --------------------------------------------------------------------------------------------- tensors
def to_model_input(batch_bgr: np.ndarray) -> torch.Tensor:
    """(N, H, W, 3) uint8 BGR -> (N, 3, H, W) float32 RGB normalised with the ImageNet mean/std."""
    if batch_bgr.ndim != 4 or batch_bgr.shape[-1] != 3:
        raise ValueError(f"expected (N, H, W, 3) crops, got {batch_bgr.shape}")
    n, h, w, _ = batch_bgr.shape
    src = torch.from_numpy(np.ascontiguousarray(batch_bgr)).permute(0, 3, 1, 2)  # a view, BGR
    out = torch.empty((n, 3, h, w), dtype=torch.float32)
    for c in range(3):  # RGB channel c comes from BGR channel 2 - c; (x / 255 - mean) / std in one fused pass
        scale = 1.0 / (255.0 * float(IMAGENET_STD[c]))
        shift = -float(IMAGENET_MEAN[c]) / float(IMAGENET_STD[c])
        out[:, c].copy_(src[:, 2 - c]).mul_(scale).add_(shift)
    return out


def resize_crops(crops: list[np.ndarray], size: tuple[int, int], out: np.ndarray | None = None) -> np.ndarray:
    """Resize BGR crops to ``size = (height, width)`` into one (N, H, W, 3) uint8 array."""
    h, w = size
    if out is None:
        out = np.empty((len(crops), h, w, 3), dtype=np.uint8)
    for i, c in enumerate(crops):
        if c.shape[0] == h and c.shape[1] == w:
            out[i] = c
        else:
            interp = cv2.INTER_AREA if c.shape[0] > h else cv2.INTER_LINEAR
            out[i] = cv2.resize(c, (w, h), interpolation=interp)
    return out


def parse_size(text: str | tuple | list) -> tuple[int, int]:
    """Parse an input size written ``HEIGHTxWIDTH`` (e.g. ``128x64``) into ``(height, width)``."""
    if isinstance(text, (tuple, list)):
        h, w = (int(v) for v in text)
    else:
        m = re.fullmatch(r"\s*(\d+)\s*[xX,]\s*(\d+)\s*", str(text))
        if not m:
            raise MifkitError(f"input size must be HEIGHTxWIDTH, e.g. 128x64 (got {text!r})", key="input-size")
        h, w = int(m.group(1)), int(m.group(2))
    if h < 32 or w < 16 or h % 8 or w % 8:
        raise MifkitError(f"input size {h}x{w}: height >= 32, width >= 16, both multiples of 8", key="input-size")
    return h, w


# --------------------------------------------------------------------------------------------- samples
@dataclass
class SampleSet:
    """Crops with their identity, camera and visibility (NaN = unknown)."""

    images: list[np.ndarray] = field(default_factory=list)
    pids: list[str] = field(default_factory=list)
    cams: list[str] = field(default_factory=list)
    vis: list[float] = field(default_factory=list)
    names: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.images)

    def add(self, img: np.ndarray, pid: str, cam: str, vis: float, name: str) -> None:
        self.images.append(img)
        self.pids.append(pid)
        self.cams.append(cam)
        self.vis.append(float(vis))
        self.names.append(name)

    def extend(self, other: "SampleSet") -> "SampleSet":
        self.images += other.images
        self.pids += other.pids
        self.cams += other.cams
        self.vis += other.vis
        self.names += other.names
        return self

    def subset(self, idx) -> "SampleSet":
        s = SampleSet()
        for i in idx:
            s.add(self.images[i], self.pids[i], self.cams[i], self.vis[i], self.names[i])
        return s

    def vis_array(self) -> np.ndarray:
        return np.asarray(self.vis, dtype=np.float32)


def market_identities(root: str | Path) -> list[str]:
    """Sorted Market-1501 identity folder names found under ``root/{train,val}``."""
    root = Path(root)
    found: set[str] = set()
    for part in ("train", "val"):
        d = root / part
        if d.is_dir():
            found.update(p.name for p in d.iterdir() if p.is_dir())
    if not found:
        raise MifkitError("no Market-1501 identity folders (expected <root>/train/<pid>/*.jpg)", file=root)
    return sorted(found)


def split_identities(pids: list[str], num_eval: int, seed: int) -> tuple[list[str], list[str]]:
    """Deterministic identity-level split: ``num_eval`` identities held out, chosen by a seeded permutation.

    Returns ``(train_pids, eval_pids)``, both sorted; they never share an identity.
    """
    pids = sorted(set(pids))
    if not 0 <= num_eval < len(pids):
        raise MifkitError(f"cannot hold out {num_eval} of {len(pids)} identities", key="eval-ids")
    order = np.random.default_rng(seed).permutation(len(pids))
    held = {pids[i] for i in order[:num_eval]}
    return [p for p in pids if p not in held], [p for p in pids if p in held]


def load_market(root: str | Path, pids: list[str] | None = None) -> SampleSet:
    """Load Market-1501 crops (train/ and val/ merged) for the given identities (all when None).

    Identities are prefixed ``market:``; cameras are ``market:c<cam>``; visibility 1.0.
    """
    root = Path(root)
    wanted = set(pids) if pids is not None else None
    out = SampleSet()
    files: list[tuple[str, Path]] = []
    for part in ("train", "val"):
        d = root / part
        if not d.is_dir():
            continue
        for pdir in sorted(p for p in d.iterdir() if p.is_dir()):
            if wanted is not None and pdir.name not in wanted:
                continue
            files += [(pdir.name, f) for f in sorted(pdir.glob("*.jpg"))]
    files.sort(key=lambda t: (t[0], t[1].name))
    for pid, f in files:
        m = MARKET_NAME.match(f.name)
        if not m:
            raise MifkitError("not a Market-1501 file name <pid>_c<cam>s<seq>_<frame>_<n>.jpg", file=f)
        img = cv2.imread(str(f), cv2.IMREAD_COLOR)
        if img is None:
            raise MifkitError("cannot decode image", file=f)
        out.add(img, f"market:{pid}", f"market:c{m.group(2)}", 1.0, f"market/{f.name}")
    if not len(out):
        raise MifkitError("no Market-1501 images found", file=root)
    return out


def read_mot_gt(path: str | Path) -> list[tuple[int, int, float, float, float, float, float]]:
    """Pedestrian rows of a MOT gt file as ``(frame, id, x, y, w, h, visibility)`` (visibility NaN = unknown).

    9 columns (MOT16/17): skip flag 0 and class != 1; visibility = column 9.  10 columns (MOT15): every row is a
    pedestrian (the class column does not exist there; a -1 in it means "no class"), visibility unknown.
    """
    path = Path(path)
    rows = []
    with open(path, encoding="utf-8") as fh:
        for lineno, line in enumerate(fh, 1):
            line = line.strip()
            if not line:
                continue
            parts = line.split(",")
            try:
                vals = [float(p) for p in parts]
            except ValueError as exc:
                raise MifkitError(f"not a number: {exc}", file=path, line=lineno) from exc
            if len(vals) < 7:
                raise MifkitError("gt rows need at least 7 columns", file=path, line=lineno)
            if vals[6] == 0:
                continue
            if len(vals) == 9:
                cls, vis = vals[7], vals[8]
                if cls not in (1, -1):
                    continue
                vis = float("nan") if vis < 0 else min(max(vis, 0.0), 1.0)
            else:
                vis = float("nan")
            rows.append((int(vals[0]), int(vals[1]), vals[2], vals[3], vals[4], vals[5], vis))
    return rows


def _seq_images(seq_dir: Path) -> tuple[Path, str]:
    ini = seq_dir / "seqinfo.ini"
    im_dir, ext = "img1", ".jpg"
    if ini.is_file():
        cp = configparser.ConfigParser()
        cp.read(ini)
        if cp.has_section("Sequence"):
            im_dir = cp.get("Sequence", "imDir", fallback=im_dir)
            ext = cp.get("Sequence", "imExt", fallback=ext)
    return seq_dir / im_dir, ext


def crop_box(frame: np.ndarray, x1: float, y1: float, x2: float, y2: float) -> np.ndarray | None:
    """The part of ``frame`` inside a box, clipped to the image; None when nothing is left."""
    H, W = frame.shape[:2]
    if not all(math.isfinite(v) for v in (x1, y1, x2, y2)):
        return None
    a, b = int(math.floor(max(x1, 0.0))), int(math.floor(max(y1, 0.0)))
    c, d = int(math.ceil(min(x2, W))), int(math.ceil(min(y2, H)))
    if c - a < 1 or d - b < 1:
        return None
    return frame[b:d, a:c]


def load_mot_sequence(seq_dir: str | Path, frame_stride: int = 1, min_height: float = 24.0,
                      max_height: int = 256) -> SampleSet:
    """Crops of every pedestrian gt box in the frames of ``seq_dir/img1`` that exist.

    ``frame_stride`` keeps every k-th frame; boxes lower than ``min_height`` pixels, or less than half inside the
    image, are skipped; crops taller than ``max_height`` are downscaled (they are resized for the model anyway).
    """
    seq_dir = Path(seq_dir)
    gt = seq_dir / "gt" / "gt.txt"
    if not gt.is_file():
        raise MifkitError("MOT sequence has no gt/gt.txt", file=seq_dir)
    im_dir, ext = _seq_images(seq_dir)
    if not im_dir.is_dir():
        raise MifkitError("MOT sequence has no image folder", file=im_dir)
    seq = seq_dir.name
    by_frame: dict[int, list] = {}
    for r in read_mot_gt(gt):
        by_frame.setdefault(r[0], []).append(r)
    out = SampleSet()
    frames = sorted(f for f in by_frame if (f - 1) % max(frame_stride, 1) == 0)
    for f in frames:
        path = im_dir / f"{f:06d}{ext}"
        if not path.is_file():
            continue
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise MifkitError("cannot decode image", file=path)
        for (_, tid, x, y, w, h, vis) in by_frame[f]:
            if h < min_height or w < 4:
                continue
            crop = crop_box(img, x, y, x + w, y + h)
            if crop is None or crop.shape[0] * crop.shape[1] < 0.5 * w * h:
                continue
            if crop.shape[0] > max_height:
                s = max_height / crop.shape[0]
                crop = cv2.resize(crop, (max(int(round(crop.shape[1] * s)), 1), max_height),
                                  interpolation=cv2.INTER_AREA)
            else:
                crop = crop.copy()
            out.add(crop, f"{seq}:{tid}", f"{seq}", vis, f"{seq}/{f:06d}/{tid}")
    return out


# --------------------------------------------------------------------------------------------- augmentation
@dataclass
class AugmentConfig:
    """Multi-scale augmentation and synthetic occlusion (see ``docs/reid.md``)."""

    crop_area: tuple[float, float] = (0.80, 1.0)   # random crop: kept fraction of the area
    crop_aspect: tuple[float, float] = (0.85, 1.15)  # random crop: aspect jitter
    rescale_p: float = 0.5                         # probability of a down-then-up rescale
    rescale: tuple[float, float] = (0.3, 1.0)       # its scale factor (a far, low-resolution pedestrian)
    flip_p: float = 0.5
    occlude_p: float = 0.5                         # probability of a synthetic occluder
    occlude_frac: tuple[float, float] = (0.1, 0.6)  # occluded fraction of the crop
    occlude_sides: tuple[float, float, float, float] = (0.5, 0.1, 0.2, 0.2)  # bottom, top, left, right

    def as_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self.__dict__.items()}

    @classmethod
    def from_dict(cls, d: dict) -> "AugmentConfig":
        values: dict = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**values)


def augment(img: np.ndarray, size: tuple[int, int], cfg: AugmentConfig, rng: np.random.Generator,
            donor: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """One augmented view of a BGR crop, resized to ``size``; returns ``(view, visible_fraction_factor)``.

    The factor is 1 - (occluded fraction) when a synthetic occluder (a strip of another crop, or a flat colour
    when no donor is given) covers the bottom, top, left or right of the view, else 1.
    """
    H, W = size
    ih, iw = img.shape[:2]
    # random crop (area + aspect jitter), kept inside the image
    area = rng.uniform(*cfg.crop_area)
    aspect = math.exp(rng.uniform(math.log(cfg.crop_aspect[0]), math.log(cfg.crop_aspect[1])))
    cw = min(iw, max(1, int(round(iw * math.sqrt(area * aspect)))))
    ch = min(ih, max(1, int(round(ih * math.sqrt(area / aspect)))))
    x0 = int(rng.integers(0, iw - cw + 1))
    y0 = int(rng.integers(0, ih - ch + 1))
    view = cv2.resize(img[y0:y0 + ch, x0:x0 + cw], (W, H), interpolation=cv2.INTER_LINEAR)
    # multi-scale: simulate a smaller, lower-resolution pedestrian
    if rng.random() < cfg.rescale_p:
        s = rng.uniform(*cfg.rescale)
        small = cv2.resize(view, (max(int(W * s), 4), max(int(H * s), 8)), interpolation=cv2.INTER_AREA)
        view = cv2.resize(small, (W, H), interpolation=cv2.INTER_LINEAR)
    if rng.random() < cfg.flip_p:
        view = view[:, ::-1]
    view = np.ascontiguousarray(view)
    factor = 1.0
    if rng.random() < cfg.occlude_p:
        frac = rng.uniform(*cfg.occlude_frac)
        side = int(rng.choice(4, p=np.asarray(cfg.occlude_sides) / np.sum(cfg.occlude_sides)))
        if side < 2:
            n = int(round(frac * H))
            ys = slice(H - n, H) if side == 0 else slice(0, n)
            xs = slice(0, W)
            factor = 1.0 - n / H
        else:
            n = int(round(frac * W))
            xs = slice(0, n) if side == 2 else slice(W - n, W)
            ys = slice(0, H)
            factor = 1.0 - n / W
        rh, rw = view[ys, xs].shape[:2]
        if rh > 0 and rw > 0:
            if donor is not None:
                d = cv2.resize(donor, (W, H), interpolation=cv2.INTER_LINEAR)
                oy = int(rng.integers(0, H - rh + 1))
                ox = int(rng.integers(0, W - rw + 1))
                view[ys, xs] = d[oy:oy + rh, ox:ox + rw]
            else:
                view[ys, xs] = rng.integers(0, 256, size=3, dtype=np.uint8)
    return view, factor
