"""The paper's model: shapes, visibility range, the loss formula, a training step, checkpoint round trip."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from mifkit.errors import MifkitError
from mifkit.reid.checkpoint import load_mifnet, read_checkpoint, save_checkpoint
from mifkit.reid.mifnet import MIFNet, MIFNetConfig, mifnet_loss, visibility_rarity_weights


pytestmark = pytest.mark.usefixtures("torch_one_thread")


SMALL = dict(widths=(8, 16, 16, 32), input_size=(64, 32), vis_channels=4, vis_hidden=8)


def small_model(num_classes=5, seed=0) -> MIFNet:
    torch.manual_seed(seed)
    return MIFNet(MIFNetConfig(num_classes=num_classes, **SMALL))


def test_forward_shapes_and_visibility_range():
    m = small_model()
    x = torch.randn(7, 3, 64, 32) * 3
    m.train()
    logits, emb, vis = m(x)
    assert logits.shape == (7, 5) and emb.shape == (7, 512) and vis.shape == (7,)
    m.eval()
    with torch.no_grad():
        emb2, vis2 = m(x)
    assert emb2.shape == (7, 512) and vis2.shape == (7,)
    assert torch.all((vis2 >= 0) & (vis2 <= 1))
    # the default (shipped) configuration at its default input size
    full = MIFNet(MIFNetConfig(num_classes=3)).eval()
    with torch.no_grad():
        e, v = full(torch.zeros(2, 3, 128, 64))
    assert e.shape == (2, 512) and v.shape == (2,)


def test_loss_matches_hand_computation():
    logits = torch.tensor([[2.0, 0.0, -1.0], [0.5, 0.5, 0.0]])
    labels = torch.tensor([0, 2])
    vis_pred = torch.tensor([0.9, 0.4, 0.7])[:2]
    vis_t = torch.tensor([1.0, 0.2])
    phi = 3.0

    def ce(row, y):
        return -(row[y] - math.log(sum(math.exp(v) for v in row)))

    la = (ce([2.0, 0.0, -1.0], 0) + ce([0.5, 0.5, 0.0], 2)) / 2
    lv = ((0.9 - 1.0) ** 2 + (0.4 - 0.2) ** 2) / 2
    t = mifnet_loss(logits, labels, vis_pred, vis_t, phi)
    assert float(t.identity) == pytest.approx(la, rel=1e-6)
    assert float(t.visibility) == pytest.approx(lv, rel=1e-6)
    assert float(t.total) == pytest.approx(la + phi * lv, rel=1e-6)
    # unknown targets (NaN) leave the visibility term, N counts known ones only; weights multiply
    t2 = mifnet_loss(logits, labels, vis_pred, torch.tensor([float("nan"), 0.2]), phi,
                     vis_weight=torch.tensor([5.0, 2.0]))
    assert float(t2.visibility) == pytest.approx(2.0 * (0.4 - 0.2) ** 2 / 1, rel=1e-6)
    # distillation: lambda * mean(1 - cos)
    e = torch.tensor([[1.0, 0.0], [0.0, 2.0]])
    tt = torch.tensor([[1.0, 1.0], [0.0, 1.0]])
    t3 = mifnet_loss(logits, labels, vis_pred, vis_t, phi, embedding=e, teacher=tt, distill_weight=4.0)
    kd = ((1 - 1 / math.sqrt(2)) + 0.0) / 2
    assert float(t3.distill) == pytest.approx(kd, rel=1e-6)
    assert float(t3.total) == pytest.approx(la + phi * lv + 4.0 * kd, rel=1e-6)


def test_rarity_weights_favour_rare_visibility():
    w = visibility_rarity_weights([1.0] * 8 + [0.35, float("nan")])
    assert float(w[9]) == 0.0
    assert float(w[8]) > float(w[0])
    assert float(w[:9].mean()) == pytest.approx(1.0)


def test_a_few_training_steps_reduce_the_loss():
    torch.manual_seed(1)
    m = small_model(num_classes=4, seed=1)
    x = torch.randn(16, 3, 64, 32)
    y = torch.arange(16) % 4
    v = torch.linspace(0.3, 1.0, 16)
    opt = torch.optim.Adam(m.parameters(), lr=3e-3)
    m.train()
    losses = []
    for _ in range(6):
        logits, emb, vis = m(x)
        loss = mifnet_loss(logits, y, vis, v, phi=5.0).total
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < losses[0]


def test_checkpoint_round_trip_rebuilds_the_model(tmp_path):
    m = small_model(num_classes=6, seed=3)
    m.train()
    m(torch.randn(8, 3, 64, 32))  # move the BN running stats away from their defaults
    m.eval()
    p = save_checkpoint(tmp_path / "ck.pt", m, train_args={"lr": 0.003}, data={"split_seed": 7}, epoch=2)
    assert not list(tmp_path.glob("*.part"))
    m2, ck = load_mifnet(p)
    assert ck["model_config"]["input_size"] == [64, 32] and ck["data"]["split_seed"] == 7
    assert m2.config == m.config
    x = torch.randn(3, 3, 64, 32)
    with torch.no_grad():
        a, va = m(x)
        b, vb = m2(x)
    assert torch.equal(a, b) and torch.equal(va, vb)


def test_bad_checkpoints_are_user_errors(tmp_path):
    with pytest.raises(MifkitError):
        read_checkpoint(tmp_path / "missing.pt")
    p = tmp_path / "other.pt"
    torch.save({"hello": 1}, p)
    with pytest.raises(MifkitError):
        read_checkpoint(p)


def test_packaged_checkpoint_loads_if_shipped():
    from mifkit.reid.checkpoint import packaged_mifnet_path
    if not packaged_mifnet_path().is_file():
        pytest.skip("no packaged paper-model checkpoint yet")
    m, ck = load_mifnet()
    h, w = m.config.input_size
    with torch.no_grad():
        e, v = m(torch.zeros(2, 3, h, w))
    assert e.shape == (2, 512) and np.all((v.numpy() >= 0) & (v.numpy() <= 1))
    assert ck["data"]["eval_ids"] >= 100 and len(ck["data"]["eval_pids"]) == ck["data"]["eval_ids"]
