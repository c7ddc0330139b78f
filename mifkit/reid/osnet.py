"""OSNet x0.25 (Zhou et al., "Omni-Scale Feature Learning for Person Re-Identification", ICCV 2019).

Written from the paper and the key/shape list of the torchreid checkpoints, so that the public
`osnet_x0_25_{msmt17,market1501}.pth` state dicts load with ``strict=True``:

* stem: 7x7/2 conv (16 channels) + BN + ReLU, 3x3/2 max-pool;
* three stages of omni-scale residual bottlenecks (``OSBlock``).  Each block reduces the channels
  by 4 with a 1x1 conv, runs four streams of 1, 2, 3 and 4 cascaded *lite* 3x3 convolutions
  (1x1 pointwise + 3x3 depthwise + BN + ReLU) -- receptive fields 3, 5, 7 and 9 -- and sums them
  after a *unified aggregation gate* (one small channel-attention MLP shared by all streams),
  expands with a linear 1x1 conv and adds the (projected) input;
* stages 2 and 3 end with a transition (1x1 conv + 2x2 average pool);
* a 1x1 conv, global average pooling and ``fc`` = Linear(128, 512) + BN1d + ReLU.  The 512-d ``fc``
  output in eval mode is the embedding; ``classifier`` is the training head.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import torch
from torch import nn
from torch.nn import functional as F

from mifkit.errors import MifkitError
from mifkit.reid.packaged import (  # noqa: F401  # re-exported: where callers import them from
    INPUT_SIZE,
    PACKAGED_SHA256,
    PACKAGED_WEIGHTS,
    packaged_weights_path,
    packaged_weights_sha256,
)

#: Channel widths of OSNet x0.25 (stem, stage 2, stage 3, stage 4).
X0_25_CHANNELS = (16, 64, 96, 128)
#: File name of the checkpoint shipped inside the package (``mifkit/weights``).


class ConvLayer(nn.Module):
    """k x k convolution + BN + ReLU (used for the stem)."""

    def __init__(self, cin: int, cout: int, k: int, stride: int = 1, padding: int = 0) -> None:
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, stride=stride, padding=padding, bias=False)
        self.bn = nn.BatchNorm2d(cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.bn(self.conv(x)), inplace=True)


class Conv1x1(nn.Module):
    """1x1 convolution + BN, followed by ReLU unless ``linear``."""

    def __init__(self, cin: int, cout: int, linear: bool = False) -> None:
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, 1, bias=False)
        self.bn = nn.BatchNorm2d(cout)
        self.linear = linear

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.bn(self.conv(x))
        return x if self.linear else F.relu(x, inplace=True)


class LiteConv3x3(nn.Module):
    """Lite 3x3 convolution: pointwise 1x1, then depthwise 3x3, then BN + ReLU."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 1, bias=False)
        self.conv2 = nn.Conv2d(cout, cout, 3, padding=1, groups=cout, bias=False)
        self.bn = nn.BatchNorm2d(cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.bn(self.conv2(self.conv1(x))), inplace=True)


class ChannelGate(nn.Module):
    """Unified aggregation gate: GAP -> 1x1 (C -> C/16) -> ReLU -> 1x1 (C/16 -> C) -> sigmoid."""

    def __init__(self, channels: int, reduction: int = 16) -> None:
        super().__init__()
        hidden = max(channels // reduction, 1)
        self.fc1 = nn.Conv2d(channels, hidden, 1, bias=True)
        self.fc2 = nn.Conv2d(hidden, channels, 1, bias=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        w = F.adaptive_avg_pool2d(x, 1)
        w = torch.sigmoid(self.fc2(F.relu(self.fc1(w), inplace=True)))
        return x * w


class OSBlock(nn.Module):
    """Omni-scale residual bottleneck with four streams of 1..4 cascaded lite 3x3 convs."""

    def __init__(self, cin: int, cout: int, reduction: int = 4) -> None:
        super().__init__()
        mid = cout // reduction
        self.conv1 = Conv1x1(cin, mid)
        self.conv2a = LiteConv3x3(mid, mid)
        self.conv2b = nn.Sequential(*[LiteConv3x3(mid, mid) for _ in range(2)])
        self.conv2c = nn.Sequential(*[LiteConv3x3(mid, mid) for _ in range(3)])
        self.conv2d = nn.Sequential(*[LiteConv3x3(mid, mid) for _ in range(4)])
        self.gate = ChannelGate(mid)
        self.conv3 = Conv1x1(mid, cout, linear=True)
        self.downsample = Conv1x1(cin, cout, linear=True) if cin != cout else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        h = self.conv1(x)
        h = (self.gate(self.conv2a(h)) + self.gate(self.conv2b(h))
             + self.gate(self.conv2c(h)) + self.gate(self.conv2d(h)))
        return F.relu(self.conv3(h) + identity, inplace=True)


def _stage(cin: int, cout: int, blocks: int, transition: bool) -> nn.Sequential:
    layers: list[nn.Module] = [OSBlock(cin, cout)]
    layers += [OSBlock(cout, cout) for _ in range(blocks - 1)]
    if transition:
        layers.append(nn.Sequential(Conv1x1(cout, cout), nn.AvgPool2d(2, stride=2)))
    return nn.Sequential(*layers)


class OSNet(nn.Module):
    """OSNet with torchreid's module names. ``forward`` returns the 512-d ``fc`` output in eval
    mode and ``(logits, features)`` in training mode."""

    def __init__(self, num_classes: int = 1041, channels: tuple[int, int, int, int] = X0_25_CHANNELS,
                 feature_dim: int = 512) -> None:
        super().__init__()
        c0, c1, c2, c3 = channels
        self.conv1 = ConvLayer(3, c0, 7, stride=2, padding=3)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        self.conv2 = _stage(c0, c1, 2, transition=True)
        self.conv3 = _stage(c1, c2, 2, transition=True)
        self.conv4 = _stage(c2, c3, 2, transition=False)
        self.conv5 = Conv1x1(c3, c3)
        self.fc = nn.Sequential(nn.Linear(c3, feature_dim), nn.BatchNorm1d(feature_dim), nn.ReLU(inplace=True))
        self.classifier = nn.Linear(feature_dim, num_classes)
        self.feature_dim = feature_dim
        self._init_weights()

    def _init_weights(self) -> None:
        init_weights(self)

    def featuremaps(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.conv1(x))
        return self.conv5(self.conv4(self.conv3(self.conv2(x))))

    def forward(self, x: torch.Tensor):
        v = F.adaptive_avg_pool2d(self.featuremaps(x), 1).flatten(1)
        v = self.fc(v)
        if not self.training:
            return v
        return self.classifier(v), v


def _read_state_dict(path: str | Path | None) -> dict[str, torch.Tensor]:
    if path is None:
        ref = packaged_weights_path()
        if not ref.is_file():
            raise MifkitError(f"the packaged OSNet weights are missing ({PACKAGED_WEIGHTS})", file=str(ref))
        with resources.as_file(ref) as real:
            return torch.load(real, map_location="cpu", weights_only=True)
    p = Path(path)
    if not p.is_file():
        raise MifkitError("OSNet weights file not found", file=p)
    try:
        return torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated or foreign file
        raise MifkitError(f"cannot read OSNet weights: {exc}", file=p) from exc


def load_osnet(path: str | Path | None = None) -> OSNet:
    """Build OSNet x0.25 and load a torchreid state dict with ``strict=True`` (eval mode).

    ``path=None`` loads the MSMT17 checkpoint shipped inside the package via ``importlib.resources``.
    The classifier size is taken from the checkpoint (1041 for MSMT17, 751 for Market-1501).
    """
    state = _read_state_dict(path)
    if "classifier.weight" not in state:
        raise MifkitError("not an OSNet state dict (no classifier.weight)", file=str(path or PACKAGED_WEIGHTS))
    model = OSNet(num_classes=int(state["classifier.weight"].shape[0]))
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise MifkitError(f"weights do not match OSNet x0.25: {exc}", file=str(path or PACKAGED_WEIGHTS)) from exc
    return model.eval()


def init_weights(model: nn.Module) -> None:
    """The usual ReID initialisation (He for convolutions, unit BN, small linear layers), shared by
    OSNet and the paper's model so that a random-init baseline means the same for both."""
    for m in model.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, (nn.BatchNorm2d, nn.BatchNorm1d)):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)
        elif isinstance(m, nn.Linear):
            nn.init.normal_(m.weight, 0, 0.01)
            nn.init.zeros_(m.bias)
