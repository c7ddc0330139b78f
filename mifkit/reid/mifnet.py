"""The MIFT paper's occlusion-aware appearance model (Section 3.3, Fig. 3), as built here.

* **Appearance branch**: a light stem (3x3/2 conv + BN + ReLU, 3x3/2 max-pool) and three *multi-scale residual
  inception blocks*.  A block reduces its input with a 1x1 conv to ``m`` channels, then runs a cascade of
  ``depth`` 3x3 convolutions where each one feeds the next, so the taps after 1, 2, 3 convs see receptive fields of
  3, 5 and 7 pixels on the block's grid; the taps are concatenated (inception-style), fused by a linear 1x1 conv to
  the output width and added to the (projected) input before a ReLU.  Blocks 1 and 2 are followed by 2x2 average
  pooling.  Global average pooling, ``Linear(C, 512)`` and ``BatchNorm1d`` give the 512-d embedding (L2-normalised
  by its users); a linear identity classifier sits on top of it for training.
* **Visibility branch**, after the first block as in the paper: a 1x1 conv, average pooling of each horizontal
  band (``vis_rows`` bands, so the head knows *where* along the body the evidence is), two linear layers and a
  sigmoid -> the visible fraction of the person in [0, 1].

All convolutions are dense (no depthwise convs): at these widths a pointwise + depthwise variant was not clearly
faster on the CPU in a quick comparison, so the simpler form was kept.

The multi-task loss (paper Eq. 9; L_a is Eq. 8) is :func:`mifnet_loss`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import torch
from torch import nn
from torch.nn import functional as F


@dataclass
class MIFNetConfig:
    """Every hyper-parameter needed to rebuild the network (stored in checkpoints)."""

    num_classes: int = 1
    input_size: tuple[int, int] = (128, 64)          # (height, width) of the input crop
    widths: tuple[int, int, int, int] = (32, 64, 128, 256)  # stem, block 1, block 2, block 3
    cascade_depth: int = 3                              # cascaded 3x3 convs per block (receptive fields 3, 5, 7)
    mid_ratio: float = 0.5                              # cascade width = ratio * block output width
    feature_dim: int = 512
    vis_channels: int = 16
    vis_rows: int = 8
    vis_hidden: int = 64

    def as_dict(self) -> dict:
        d = asdict(self)
        d["input_size"] = list(self.input_size)
        d["widths"] = list(self.widths)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "MIFNetConfig":
        d = dict(d)
        d["input_size"] = tuple(d["input_size"])
        d["widths"] = tuple(d["widths"])
        return cls(**d)


def _cbr(cin: int, cout: int, k: int = 3, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, k, stride, k // 2, bias=False), nn.BatchNorm2d(cout),
                         nn.ReLU(inplace=True))


class MultiScaleResidualInception(nn.Module):
    """1x1 reduce -> cascade of 3x3 convs (each tap a larger receptive field) -> concat -> 1x1 fuse, + residual."""

    def __init__(self, cin: int, cout: int, mid: int, depth: int = 3) -> None:
        super().__init__()
        self.reduce = _cbr(cin, mid, 1)
        self.cascade = nn.ModuleList([_cbr(mid, mid, 3) for _ in range(depth)])
        self.fuse = nn.Sequential(nn.Conv2d(mid * depth, cout, 1, bias=False), nn.BatchNorm2d(cout))
        self.project = None if cin == cout else nn.Sequential(nn.Conv2d(cin, cout, 1, bias=False),
                                                              nn.BatchNorm2d(cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.reduce(x)
        taps = []
        for conv in self.cascade:
            h = conv(h)
            taps.append(h)
        y = self.fuse(torch.cat(taps, 1))
        return F.relu(y + (x if self.project is None else self.project(x)), inplace=True)


class VisibilityHead(nn.Module):
    def __init__(self, cin: int, channels: int, rows: int, hidden: int) -> None:
        super().__init__()
        self.conv = _cbr(cin, channels, 1)
        self.rows = rows
        self.fc1 = nn.Linear(channels * rows, hidden)
        self.fc2 = nn.Linear(hidden, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = F.adaptive_avg_pool2d(self.conv(x), (self.rows, 1)).flatten(1)
        return torch.sigmoid(self.fc2(F.relu(self.fc1(h), inplace=True))).squeeze(1)


class MIFNet(nn.Module):
    """``forward(x)`` returns ``(embedding (N, 512), visibility (N,))`` in eval mode and
    ``(logits, embedding, visibility)`` in training mode.  The embedding is not normalised."""

    def __init__(self, config: MIFNetConfig) -> None:
        super().__init__()
        self.config = config
        w0, w1, w2, w3 = config.widths
        d, r = config.cascade_depth, config.mid_ratio
        self.stem = nn.Sequential(_cbr(3, w0, 3, 2), nn.MaxPool2d(3, 2, 1))
        self.block1 = MultiScaleResidualInception(w0, w1, max(int(w1 * r), 8), d)
        self.block2 = MultiScaleResidualInception(w1, w2, max(int(w2 * r), 8), d)
        self.block3 = MultiScaleResidualInception(w2, w3, max(int(w3 * r), 8), d)
        self.visibility = VisibilityHead(w1, config.vis_channels, config.vis_rows, config.vis_hidden)
        self.embed = nn.Linear(w3, config.feature_dim)
        self.embed_bn = nn.BatchNorm1d(config.feature_dim)
        self.classifier = nn.Linear(config.feature_dim, config.num_classes)
        self._init_weights()

    def _init_weights(self) -> None:
        from mifkit.reid.osnet import init_weights

        init_weights(self)
        # zero-init the last BN of each residual branch: every block starts as (projected) identity
        for blk in (self.block1, self.block2, self.block3):
            nn.init.zeros_(blk.fuse[1].weight)  # type: ignore[arg-type]  # a BatchNorm weight

    def forward(self, x: torch.Tensor):
        x = self.stem(x)
        x = self.block1(x)
        vis = self.visibility(x)
        x = self.block2(F.avg_pool2d(x, 2))
        x = self.block3(F.avg_pool2d(x, 2))
        emb = self.embed_bn(self.embed(F.adaptive_avg_pool2d(x, 1).flatten(1)))
        if not self.training:
            return emb, vis
        return self.classifier(emb), emb, vis


@dataclass
class LossTerms:
    total: torch.Tensor
    identity: torch.Tensor
    visibility: torch.Tensor
    distill: torch.Tensor = field(default_factory=lambda: torch.zeros(()))


def mifnet_loss(logits: torch.Tensor, labels: torch.Tensor, vis_pred: torch.Tensor, vis_target: torch.Tensor,
                phi: float, vis_weight: torch.Tensor | None = None, label_smoothing: float = 0.0,
                embedding: torch.Tensor | None = None, teacher: torch.Tensor | None = None,
                distill_weight: float = 0.0) -> LossTerms:
    """Paper Eq. 9, ``L = L_a + (phi / N) * sum_i w_i (v_i - v*_i)^2``, plus an optional distillation term.

    * ``L_a``: softmax cross-entropy over identities (mean over the batch; optional label smoothing).
    * visibility: ``N`` counts the samples with a known target (NaN targets are left out); ``w_i`` are optional
      per-sample weights (all 1 by default; see ``visibility_rarity_weights``).
    * distillation (when ``teacher`` is given): ``distill_weight * mean_i (1 - cos(e_i, t_i))`` between the student
      embedding and the teacher's feature.
    """
    la = F.cross_entropy(logits, labels, label_smoothing=label_smoothing)
    known = torch.isfinite(vis_target)
    if vis_weight is None:
        vis_weight = torch.ones_like(vis_target)
    n = known.sum()
    if n > 0:
        diff = torch.where(known, vis_pred - torch.nan_to_num(vis_target), torch.zeros_like(vis_pred))
        lv = (vis_weight * diff.pow(2)).sum() / n
    else:
        lv = vis_pred.sum() * 0.0
    total = la + phi * lv
    ld = torch.zeros((), dtype=la.dtype)
    if teacher is not None and embedding is not None and distill_weight > 0:
        ld = (1.0 - F.cosine_similarity(embedding, teacher, dim=1)).mean()
        total = total + distill_weight * ld
    return LossTerms(total=total, identity=la, visibility=lv, distill=ld)


def visibility_rarity_weights(targets, bins: int = 10, clip: float = 10.0) -> "torch.Tensor":
    """Inverse-frequency weights over ``bins`` visibility bins, normalised to mean 1 over known targets.

    Counters the imbalance the paper mentions (most pedestrians fully visible) without a hand-tuned phi.
    NaN targets get weight 0.
    """
    t = torch.as_tensor(targets, dtype=torch.float32)
    known = torch.isfinite(t)
    w = torch.zeros_like(t)
    if known.any():
        idx = torch.clamp((torch.nan_to_num(t) * bins).long(), 0, bins - 1)
        counts = torch.bincount(idx[known], minlength=bins).float()
        inv = torch.where(counts > 0, counts.sum() / (bins * counts.clamp(min=1)), torch.zeros_like(counts))
        w = torch.where(known, inv[idx].clamp(max=clip), torch.zeros_like(t))
        w = w / w[known].mean()
    return w


def count_parameters(model: nn.Module, exclude_classifier: bool = True) -> int:
    return sum(p.numel() for n, p in model.named_parameters()
               if not (exclude_classifier and n.startswith("classifier")))
