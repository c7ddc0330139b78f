"""RefineHead: a crop with context around a predicted box -> 4 box deltas + a person logit.

The paper's Tracktor baseline regresses each track's box with the ROI head of a Faster R-CNN. No such
detector's weights can be had here, so this head is trained here (`mifkit refine train`) on jittered
gt boxes. It sees the box enlarged by `context` (a drifted prediction still shows most of the
person), resized to `input_size` (height, width); deltas are coded Faster R-CNN style and scaled by
DELTA_STD so the four targets have similar spread.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np
import torch
from torch import nn

from mifkit.reid.data import to_model_input

DELTA_STD = np.array([0.1, 0.1, 0.2, 0.2], dtype=np.float32)  # dx, dy (box units), log dw, log dh
MAX_LOG_SCALE = 1.0  # a regression never changes a side by more than e^1
MIN_SIDE = 2.0  # pixels: a thinner box cannot be cropped meaningfully
PAD_VALUE = (114, 114, 114)  # grey outside the image, as the usual detector letterbox


@dataclass(frozen=True)
class RefineHeadConfig:
    input_size: tuple[int, int] = (96, 48)  # height, width of the context crop
    context: float = 1.4  # the crop covers the box scaled by this about its centre
    channels: tuple[int, ...] = (16, 32, 48, 64)
    hidden: int = 128

    def as_dict(self) -> dict:
        d = asdict(self)
        d["input_size"] = list(self.input_size)
        d["channels"] = list(self.channels)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "RefineHeadConfig":
        h, w = (int(v) for v in d["input_size"])
        return cls(input_size=(h, w), context=float(d["context"]),
                   channels=tuple(int(v) for v in d["channels"]), hidden=int(d["hidden"]))


def _block(cin: int, cout: int, depth: int) -> nn.Sequential:
    layers: list[nn.Module] = [nn.Conv2d(cin, cout, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(cout),
                               nn.ReLU(inplace=True)]
    for _ in range(depth - 1):
        layers += [nn.Conv2d(cout, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)]
    return nn.Sequential(*layers)


class RefineHead(nn.Module):
    """Four stride-2 conv blocks (the first a single conv: at full crop resolution it is the costly
    one), then a fully connected layer that keeps the spatial layout (where
    the person sits in the crop is the whole point), then 4 deltas + 1 logit."""

    def __init__(self, config: RefineHeadConfig | None = None) -> None:
        super().__init__()
        config = config or RefineHeadConfig()
        self.config = config
        layers, cin = [], 3
        for i, c in enumerate(config.channels):
            layers.append(_block(cin, c, 1 if i == 0 else 2))
            cin = c
        self.features = nn.Sequential(*layers)
        h, w = config.input_size
        for _ in config.channels:
            h, w = (h + 1) // 2, (w + 1) // 2
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(cin * h * w, config.hidden), nn.ReLU(inplace=True))
        self.out = nn.Linear(config.hidden, 5)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N, 3, H, W) normalised crops -> (N, 5): scaled deltas dx, dy, dw, dh and the person logit."""
        return self.out(self.fc(self.features(x)))


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


# ----------------------------------------------------------------------------------- boxes and crops
def encode(boxes: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """(N, 4) deltas that move `boxes` onto `targets` (both x1, y1, x2, y2), divided by DELTA_STD."""
    w, h = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
    tw, th = targets[:, 2] - targets[:, 0], targets[:, 3] - targets[:, 1]
    d = np.stack([((targets[:, 0] + targets[:, 2]) - (boxes[:, 0] + boxes[:, 2])) / (2 * w),
                  ((targets[:, 1] + targets[:, 3]) - (boxes[:, 1] + boxes[:, 3])) / (2 * h),
                  np.log(tw / w), np.log(th / h)], axis=1)
    return (d / DELTA_STD).astype(np.float32)


def decode(boxes: np.ndarray, deltas: np.ndarray) -> np.ndarray:
    """Apply scaled deltas (N, 4) to `boxes` (N, 4); side changes are clamped to e^+-MAX_LOG_SCALE."""
    d = np.asarray(deltas, dtype=np.float64) * DELTA_STD
    w, h = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
    cx = (boxes[:, 0] + boxes[:, 2]) / 2 + d[:, 0] * w
    cy = (boxes[:, 1] + boxes[:, 3]) / 2 + d[:, 1] * h
    nw = w * np.exp(np.clip(d[:, 2], -MAX_LOG_SCALE, MAX_LOG_SCALE))
    nh = h * np.exp(np.clip(d[:, 3], -MAX_LOG_SCALE, MAX_LOG_SCALE))
    return np.stack([cx - nw / 2, cy - nh / 2, cx + nw / 2, cy + nh / 2], axis=1)


def valid_boxes(boxes: np.ndarray) -> np.ndarray:
    """(N,) bool: finite boxes with both sides >= MIN_SIDE (the others are not cropped)."""
    size = boxes[:, 2:] - boxes[:, :2]
    return np.isfinite(boxes).all(axis=1) & (size >= MIN_SIDE).all(axis=1)


def crop_context(image: np.ndarray, boxes: np.ndarray, config: RefineHeadConfig,
                 out: np.ndarray | None = None) -> np.ndarray:
    """(N, H, W, 3) uint8 crops of each box enlarged by `config.context`; outside the image is grey.

    One affine warp per box straight from the full frame to the crop size: a box partly outside the
    frame needs no clipping, and a 1080p frame is never copied."""
    h_out, w_out = config.input_size
    if out is None:
        out = np.empty((len(boxes), h_out, w_out, 3), dtype=np.uint8)
    ctx = config.context
    for i, (x1, y1, x2, y2) in enumerate(np.asarray(boxes, dtype=np.float64).tolist()):
        cw, ch = (x2 - x1) * ctx, (y2 - y1) * ctx
        sx, sy = w_out / cw, h_out / ch
        m = np.array([[sx, 0.0, -(x1 + x2 - cw) / 2 * sx], [0.0, sy, -(y1 + y2 - ch) / 2 * sy]])
        out[i] = cv2.warpAffine(image, m, (w_out, h_out), flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=PAD_VALUE)
    return out


class HeadRunner:
    """A RefineHead in eval mode with its crop settings: `refine(image, boxes) -> (boxes, scores)`."""

    def __init__(self, model: RefineHead, *, device: str = "cpu", batch_size: int = 26) -> None:
        self.model = model.eval().to(device)
        self.device = torch.device(device)
        self.config = model.config
        self.batch_size = int(batch_size)

    @torch.inference_mode()
    def refine(self, image: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Refined boxes (N, 4) and person probabilities (N,); invalid boxes come back unchanged with 0."""
        boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
        refined = boxes.copy()
        scores = np.zeros(len(boxes))
        ok = valid_boxes(boxes).nonzero()[0]
        for start in range(0, len(ok), self.batch_size):
            rows = ok[start:start + self.batch_size]
            crops = crop_context(image, boxes[rows], self.config)
            pred = self.model(to_model_input(crops).to(self.device)).float().cpu().numpy()
            refined[rows] = decode(boxes[rows], pred[:, :4])
            scores[rows] = 1.0 / (1.0 + np.exp(-pred[:, 4].astype(np.float64)))
        return refined, scores
