"""Training pairs for the refine head, from sequences with images and gt.

A pair is a proposal box, the crop around it and what the head should say about it:
* jittered gt boxes (centre shift, scale and aspect noise, the size of a motion model's
  prediction error; a share of draws is `lost_gain` times wider, as after a few missed frames)
  regressed onto their gt box, person if the person is visible enough and the proposal overlaps
  it by `positive_iou`;
* heavily occluded people (gt visibility below `occluded_vis`): not a person, since a track whose
  person is hidden should stop (Tracktor's classification);
* background boxes of person-like sizes overlapping no gt box (of any class) by `negative_iou`;
* with `part_per_box` > 0, parts of people: boxes inside a gt person's box (legs, a torso, a bag's
  height) overlapping every gt box by less than `negative_iou`, not a person: a detector's box on
  a part is not a new person, and random background boxes rarely land on one;
* with `detector_per_box` > 0, the sequence's own detections (det/det.txt) of the sampled frames,
  labelled like the jittered boxes by their best gt overlap: the boxes a birth rule scores
  (Regress_and_Classify{D_t}), whose false positives random background boxes do not resemble.
Pairs in between (a proposal overlapping its person by 0.3-0.5) are neither, and train no score.
Everything is drawn from a generator seeded by (seed, sequence name): same seed, same pairs.

Training may also degrade a batch's crops (`AugmentConfig`, `augment`: off by default): the held-out
moving-camera clips (MOT16-10, -11, -13) are darker, blurred by camera motion and show smaller people
than most training footage, and a head trained without it over-fits to its few recordings.
"""

from __future__ import annotations

import re
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from mifkit.errors import MifkitError
from mifkit.geometry import iou_matrix, pair_iou
from mifkit.io.mot import DetectionTable, read_detections, read_gt, read_seqinfo
from mifkit.refine.head import RefineHeadConfig, crop_context, encode
from mifkit.reid.data import read_mot_gt

POSITIVE, NEGATIVE, IGNORE = 1, 0, -1


@dataclass(frozen=True)
class JitterConfig:
    shift_x: float = 0.10  # std of the centre shift, in box widths
    shift_y: float = 0.06  # ... in box heights (people move sideways more than up and down)
    scale: float = 0.10  # std of log scale
    aspect: float = 0.05  # std of log aspect change
    lost_prob: float = 0.25  # share of draws with every std times lost_gain
    lost_gain: float = 2.0
    per_box: int = 2  # jittered proposals per gt box
    background_per_box: float = 1.0  # background proposals per gt box
    occluded_vis: float = 0.2
    positive_iou: float = 0.5
    negative_iou: float = 0.3
    min_height: float = 20.0  # gt boxes lower than this are not sampled
    detector_per_box: float = 0.0  # detections of a frame drawn per gt box sampled there (0: off)
    part_per_box: float = 0.0  # part-of-a-person negatives drawn per gt box sampled (0: off)

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class AugmentConfig:
    """Training-time degradations of the crops, each applied to a crop with its probability (0 = off,
    the first recipe); drawn from the step's generator, so training stays seeded. The box targets are
    unchanged: none of these moves the person in the crop."""

    photometric: float = 0.0  # brightness / contrast / gamma / colour-balance change
    blur: float = 0.0  # Gaussian (defocus) or line (camera-motion) blur
    lowres: float = 0.0  # down- then up-sampling: a small, far person seen at the crop's size
    brightness: float = 0.25  # std of log brightness gain
    contrast: float = 0.25  # std of log contrast gain
    gamma: float = 0.25  # std of log gamma
    colour: float = 0.05  # std of the log per-channel gain
    max_blur: float = 9.0  # longest motion-blur line, crop pixels (Gaussian sigma up to max_blur / 6)
    max_downscale: float = 4.0  # strongest down-sampling factor of lowres

    def as_dict(self) -> dict:
        return asdict(self)

    @property
    def active(self) -> bool:
        return self.photometric > 0 or self.blur > 0 or self.lowres > 0


def augment(crops: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """Degraded copies of uint8 crops (N, H, W, 3). With every probability 0 the crops come back
    unchanged and `rng` is not drawn from. Each crop draws the same number of values whether or not it
    is degraded (photometric, then blur, then lowres), so the draws of crop i depend only on i."""
    if not cfg.active:
        return crops
    out = crops.copy()
    n, h, w = crops.shape[:3]
    for i in range(n):
        u = rng.random(3)
        g = rng.normal(0, 1, 6)
        blur_kind, blur_size, blur_angle, down = rng.random(), rng.random(), rng.uniform(0, np.pi), rng.random()
        img = out[i]
        if u[0] < cfg.photometric:
            x = img.astype(np.float32) / 255.0
            x = x ** float(np.exp(g[0] * cfg.gamma))
            mean = x.mean()
            x = (x - mean) * float(np.exp(g[1] * cfg.contrast)) + mean
            x = x * float(np.exp(g[2] * cfg.brightness)) * np.exp(g[3:6] * cfg.colour).astype(np.float32)
            img = np.clip(x * 255.0 + 0.5, 0, 255).astype(np.uint8)
        if u[1] < cfg.blur:
            if blur_kind < 0.5:  # defocus
                sigma = 0.5 + blur_size * (cfg.max_blur / 6 - 0.5)
                img = cv2.GaussianBlur(img, (0, 0), sigmaX=max(sigma, 0.3))
            else:  # camera motion: a line of length 3..max_blur at a random angle
                length = 3 + blur_size * (cfg.max_blur - 3)
                k = int(np.ceil(length)) | 1
                kernel = np.zeros((k, k), np.float32)
                c, r = k // 2, length / 2
                dx, dy = np.cos(blur_angle) * r, np.sin(blur_angle) * r
                cv2.line(kernel, (int(round(c - dx)), int(round(c - dy))), (int(round(c + dx)), int(round(c + dy))),
                         1.0, 1)
                img = cv2.filter2D(img, -1, kernel / kernel.sum(), borderType=cv2.BORDER_REFLECT)
        if u[2] < cfg.lowres:
            f = 1.5 + down * (cfg.max_downscale - 1.5)
            small = cv2.resize(img, (max(2, int(round(w / f))), max(2, int(round(h / f)))),
                               interpolation=cv2.INTER_AREA)
            img = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
        out[i] = img
    return out


@dataclass
class Pairs:
    """Proposals of one or more sequences with their crops and targets."""

    crops: np.ndarray  # (N, H, W, 3) uint8
    proposals: np.ndarray  # (N, 4) float64
    gt: np.ndarray  # (N, 4) float64 (the proposal itself for background)
    label: np.ndarray  # (N,) int8 POSITIVE / NEGATIVE / IGNORE
    regress: np.ndarray  # (N,) bool: train the box deltas on this pair
    sequence: np.ndarray  # (N,) int16 index into `names`
    names: list[str] = field(default_factory=list)
    detector: np.ndarray | None = None  # (N,) bool: the proposal is one of the detector's boxes (None: none is)

    def __post_init__(self) -> None:
        if self.detector is None:
            self.detector = np.zeros(len(self.label), dtype=bool)

    def __len__(self) -> int:
        return len(self.label)

    @property
    def targets(self) -> np.ndarray:
        return encode(self.proposals, self.gt)

    @classmethod
    def concat(cls, parts: list["Pairs"]) -> "Pairs":
        names: list[str] = []
        seq = []
        for p in parts:
            seq.append(p.sequence + len(names))
            names.extend(p.names)
        cat = np.concatenate
        return cls(cat([p.crops for p in parts]), cat([p.proposals for p in parts]), cat([p.gt for p in parts]),
                   cat([p.label for p in parts]), cat([p.regress for p in parts]), cat(seq).astype(np.int16), names,
                   cat([p.detector for p in parts]))


def footage(name: str) -> str:
    """The recording a sequence comes from: MOT16-05-30 and MOT17-05-FRCNN share one, so a fold that
    holds one out must hold out the other from training too."""
    m = re.match(r"MOT(?:16|17|20)-(\d+)", name)
    return f"MOT-{m.group(1)}" if m else name


def jitter(boxes: np.ndarray, cfg: JitterConfig, rng: np.random.Generator) -> np.ndarray:
    """One noisy copy of each box (N, 4)."""
    n = len(boxes)
    gain = np.where(rng.random(n) < cfg.lost_prob, cfg.lost_gain, 1.0)
    w, h = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
    cx = (boxes[:, 0] + boxes[:, 2]) / 2 + rng.normal(0, 1, n) * cfg.shift_x * gain * w
    cy = (boxes[:, 1] + boxes[:, 3]) / 2 + rng.normal(0, 1, n) * cfg.shift_y * gain * h
    s = np.exp(rng.normal(0, 1, n) * cfg.scale * gain)
    a = np.exp(rng.normal(0, 1, n) * cfg.aspect * gain)
    nw, nh = w * s * a, h * s / a
    return np.stack([cx - nw / 2, cy - nh / 2, cx + nw / 2, cy + nh / 2], axis=1)


def _gt_rows(seq_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """(people, every box): people rows are frame, x1, y1, x2, y2, visibility (NaN = unknown)."""
    gt_path = seq_dir / "gt" / "gt.txt"
    if not gt_path.is_file():
        raise MifkitError("refine training needs gt: file not found", file=gt_path)
    rows = read_gt(gt_path)  # every box, people or not, for the background draw
    every = np.column_stack([rows[:, 0], rows[:, 2], rows[:, 3], rows[:, 2] + rows[:, 4], rows[:, 3] + rows[:, 5]])
    people = np.array(read_mot_gt(gt_path), dtype=np.float64).reshape(-1, 7)  # MOT15 and MOT16/17 columns
    boxes = np.column_stack([people[:, 0], people[:, 2], people[:, 3], people[:, 2] + people[:, 4],
                             people[:, 3] + people[:, 5]])
    return np.column_stack([boxes, people[:, 6]]), every


def sequence_pairs(seq_dir: str | Path, head: RefineHeadConfig, cfg: JitterConfig, *, seed: int,
                   max_boxes: int, frame_stride: int = 1) -> Pairs:
    """Pairs from one sequence: up to `max_boxes` gt people of frames that have images."""
    seq_dir = Path(seq_dir)
    seq = read_seqinfo(seq_dir)
    if seq.image_dir is None:
        raise MifkitError(f"sequence '{seq.name}' has no images (refine training crops them)", file=seq_dir)
    people, every = _gt_rows(seq_dir)
    det = _detector_boxes(seq_dir, cfg)
    rng = np.random.default_rng([seed, zlib.crc32(seq.name.encode())])
    det_rng = np.random.default_rng([seed, zlib.crc32(seq.name.encode()), 1])  # the other pairs stay as without
    part_rng = np.random.default_rng([seed, zlib.crc32(seq.name.encode()), 2])
    frames = np.unique(people[:, 0]).astype(np.int64)
    frames = frames[(frames - 1) % frame_stride == 0]
    frames = np.array([f for f in frames if (seq.image_dir / f"{f:06d}{seq.image_ext}").is_file()], dtype=np.int64)
    sel = np.isin(people[:, 0], frames) & (people[:, 4] - people[:, 2] >= cfg.min_height)
    idx = sel.nonzero()[0]
    if len(idx) > max_boxes:
        idx = np.sort(rng.choice(idx, max_boxes, replace=False))
    out_props, out_gt, out_label, out_reg, out_crops, out_det = [], [], [], [], [], []
    for f in np.unique(people[idx, 0]).astype(np.int64).tolist():
        rows = idx[people[idx, 0] == f]
        path = seq.image_dir / f"{f:06d}{seq.image_ext}"
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            raise MifkitError("cannot read image", file=path)
        gt = people[rows, 1:5]
        vis = people[rows, 5]
        props = np.concatenate([jitter(gt, cfg, rng) for _ in range(cfg.per_box)])
        pgt = np.tile(gt, (cfg.per_box, 1))
        pvis = np.tile(vis, cfg.per_box)
        iou = pair_iou(props, pgt)
        visible = ~(pvis < cfg.occluded_vis)  # NaN (unknown) counts as visible
        label = np.full(len(props), IGNORE, dtype=np.int8)
        label[visible & (iou >= cfg.positive_iou)] = POSITIVE
        label[~visible] = NEGATIVE
        regress = visible & (iou >= cfg.negative_iou)
        frame_every = every[every[:, 0] == f, 1:]
        # (proposals, gt, label, regress, from the detector) blocks, in draw order
        blocks = [(props, pgt, label, regress, False),
                  _negatives(_background(gt, frame_every, image.shape, cfg, rng))]
        if det is not None:
            want = int(round(len(rows) * cfg.detector_per_box))
            blocks.append((*_label_detections(det.boxes[det.frames == f], want, people[people[:, 0] == f],
                                              frame_every, cfg, det_rng), True))
        if cfg.part_per_box > 0:
            blocks.append(_negatives(_parts(gt, frame_every, cfg, part_rng)))
        props = np.concatenate([b[0] for b in blocks])
        out_gt.append(np.concatenate([b[1] for b in blocks]))
        out_label.append(np.concatenate([b[2] for b in blocks]))
        out_reg.append(np.concatenate([b[3] for b in blocks]))
        out_det.append(np.concatenate([np.full(len(b[0]), b[4]) for b in blocks]))
        out_props.append(props)
        out_crops.append(crop_context(image, props, head))
    if not out_props:
        raise MifkitError(f"sequence '{seq.name}': no gt person with an image to train on", file=seq_dir)
    n = sum(len(p) for p in out_props)
    return Pairs(np.concatenate(out_crops), np.concatenate(out_props), np.concatenate(out_gt),
                 np.concatenate(out_label), np.concatenate(out_reg), np.zeros(n, dtype=np.int16), [seq.name],
                 np.concatenate(out_det))


def _negatives(boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """A block of not-a-person pairs: each box is its own gt, with no box target."""
    return boxes, boxes, np.full(len(boxes), NEGATIVE, dtype=np.int8), np.zeros(len(boxes), dtype=bool), False


def _parts(gt: np.ndarray, every: np.ndarray, cfg: JitterConfig, rng: np.random.Generator,
           tries: int = 4) -> np.ndarray:
    """Boxes inside the people's boxes `gt` (20-50 % of the height, 40-100 % of the width, anywhere
    inside) that overlap no gt box by negative_iou; up to round(part_per_box * len(gt))."""
    want = int(round(len(gt) * cfg.part_per_box))
    if want == 0:
        return np.zeros((0, 4))
    k = want * tries
    src = gt[rng.integers(len(gt), size=k)]
    w, h = src[:, 2] - src[:, 0], src[:, 3] - src[:, 1]
    pw, ph = w * rng.uniform(0.4, 1.0, k), h * rng.uniform(0.2, 0.5, k)
    x1 = src[:, 0] + (w - pw) * rng.random(k)
    y1 = src[:, 1] + (h - ph) * rng.random(k)
    cand = np.stack([x1, y1, x1 + pw, y1 + ph], axis=1)
    keep = _clear(cand, every, cfg)  # a part as large as its person is the person
    return cand[keep][:want]


def _detector_boxes(seq_dir: Path, cfg: JitterConfig) -> DetectionTable | None:
    """The sequence's det/det.txt boxes at least min_height tall; None when detector pairs are off."""
    if cfg.detector_per_box <= 0:
        return None
    path = seq_dir / "det" / "det.txt"
    if not path.is_file():
        raise MifkitError("detector pairs (--detector-per-box) need the sequence's detections: file not found",
                          file=path)
    det = read_detections(path)
    return det.select(det.boxes[:, 3] - det.boxes[:, 1] >= cfg.min_height)


def _label_detections(boxes: np.ndarray, want: int, people: np.ndarray, every: np.ndarray, cfg: JitterConfig,
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Up to `want` of a frame's detections drawn without replacement, labelled by their best gt person:
    a person if visible and overlapped by positive_iou (regressed onto it), not one if that person is
    occluded or if no gt box of any class overlaps by negative_iou, neither in between."""
    k = min(want, len(boxes))
    if k == 0:
        return np.zeros((0, 4)), np.zeros((0, 4)), np.zeros(0, dtype=np.int8), np.zeros(0, dtype=bool)
    props = boxes[np.sort(rng.choice(len(boxes), k, replace=False))]
    label = np.full(k, IGNORE, dtype=np.int8)
    target = props.copy()
    regress = np.zeros(k, dtype=bool)
    if len(people):
        iou = iou_matrix(props, people[:, 1:5])
        best = iou.argmax(axis=1)
        best_iou = iou[np.arange(k), best]
        visible = ~(people[best, 5] < cfg.occluded_vis)
        label[visible & (best_iou >= cfg.positive_iou)] = POSITIVE
        label[~visible & (best_iou >= cfg.positive_iou)] = NEGATIVE
        regress = visible & (best_iou >= cfg.negative_iou)
        target[regress] = people[best[regress], 1:5]
    label[_clear(props, every, cfg)] = NEGATIVE
    return props, target, label, regress


def _background(gt: np.ndarray, every: np.ndarray, shape: tuple, cfg: JitterConfig,
                rng: np.random.Generator, tries: int = 8) -> np.ndarray:
    """Person-sized boxes (sizes of this frame's people) that overlap no gt box by negative_iou."""
    height, width = shape[:2]
    want = int(round(len(gt) * cfg.background_per_box))
    if want == 0:
        return np.zeros((0, 4))
    k = want * tries
    src = gt[rng.integers(len(gt), size=k)]
    s = np.exp(rng.normal(0, 0.3, k))
    w, h = (src[:, 2] - src[:, 0]) * s, (src[:, 3] - src[:, 1]) * s
    cx, cy = rng.uniform(0, width, k), rng.uniform(0, height, k)
    cand = np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1)
    return cand[_clear(cand, every, cfg)][:want]


def _clear(boxes: np.ndarray, every: np.ndarray, cfg: JitterConfig) -> np.ndarray:
    """Which boxes overlap no gt box of the frame (any class) by negative_iou: negatives."""
    if len(every) == 0:
        return np.ones(len(boxes), dtype=bool)
    return iou_matrix(boxes, every).max(axis=1) < cfg.negative_iou
