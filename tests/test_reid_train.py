"""`mifkit reid train` / `mifkit reid eval` end to end on a tiny fake Market-1501 folder."""

from __future__ import annotations

import argparse
import json

import pytest
import torch

from mifkit.errors import MifkitError
from mifkit.reid.checkpoint import load_mifnet, read_checkpoint
from mifkit.reid.cli import register

from test_reid_data import fake_market

TINY = ["--widths", "8,16,16,32", "--input-size", "64x32", "--batch-size", "8", "--threads", "1",
        "--no-mot", "--no-progress", "--eval-ids", "2", "--split-seed", "1"]


@pytest.fixture(autouse=True)
def restore_threads():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


def parse(argv):
    parser = argparse.ArgumentParser(prog="mifkit")
    register(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args(argv)


def test_train_then_eval(tmp_path, capsys):
    root = fake_market(tmp_path / "market")
    out = tmp_path / "run" / "m.pt"
    args = parse(["reid", "train", "--market", str(root), "--epochs", "2", "--output", str(out), *TINY])
    assert args.func(args) == 0
    ck = read_checkpoint(out)
    assert ck["epoch"] == 2 and len(ck["history"]) == 2
    assert ck["train_args"]["lr"] == pytest.approx(3e-3) and ck["train_args"]["batch_size"] == 8
    assert ck["data"]["split_seed"] == 1 and len(ck["data"]["eval_pids"]) == 2
    assert ck["model_config"]["input_size"] == [64, 32]
    assert not any(f"market:{p}" in ck["extra"]["class_names"] for p in ck["data"]["eval_pids"])
    assert ck["data"]["phi"] > 0
    assert not (tmp_path / "run" / "m.pt.resume").exists()
    model, _ = load_mifnet(out)
    assert model.config.num_classes == 3

    # same seed -> identical weights (deterministic CPU training)
    out2 = tmp_path / "run" / "m2.pt"
    args = parse(["reid", "train", "--market", str(root), "--epochs", "2", "--output", str(out2), *TINY])
    args.func(args)
    s1, s2 = read_checkpoint(out)["state_dict"], read_checkpoint(out2)["state_dict"]
    assert all(torch.equal(s1[k], s2[k]) for k in s1)

    js = tmp_path / "eval.json"
    args = parse(["reid", "eval", "--checkpoint", str(out), "--market", str(root), "--model", "mifnet",
                  "--model", "random", "--no-mot", "--no-progress", "--json", str(js)])
    assert args.func(args) == 0
    printed = capsys.readouterr().out
    assert "paper model (trained)" in printed and "rank-1" in printed
    res = json.loads(js.read_text())
    assert res["split_seed"] == 1 and res["eval_ids"] == 2
    assert [r["model"] for r in res["rows"]] == ["mifnet", "random"]
    assert all(0 <= r["rank1"] <= 1 and 0 <= r["mAP"] <= 1 for r in res["rows"])

    # scoring identities the checkpoint trained on is refused
    from mifkit.reid.data import split_identities
    ids = ["0001", "0002", "0003", "0004", "0005"]
    seed = next(s for s in range(2, 50) if set(split_identities(ids, 2, s)[1]) != set(ck["data"]["eval_pids"]))
    args = parse(["reid", "eval", "--checkpoint", str(out), "--market", str(root), "--model", "mifnet",
                  "--no-mot", "--no-progress", "--split-seed", str(seed)])
    with pytest.raises(MifkitError):
        args.func(args)


def test_workers_resume_and_rarity_weighting(tmp_path):
    root = fake_market(tmp_path / "market")
    a, b = tmp_path / "a.pt", tmp_path / "b.pt"
    args = parse(["reid", "train", "--market", str(root), "--epochs", "1", "--output", str(a), *TINY])
    args.func(args)
    # loader workers do not change the result: augmentation is seeded per (seed, epoch, sample)
    args = parse(["reid", "train", "--market", str(root), "--epochs", "1", "--output", str(b), "--workers", "2",
                  *TINY])
    args.func(args)
    sa, sb = read_checkpoint(a)["state_dict"], read_checkpoint(b)["state_dict"]
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    # --resume continues from <output>.resume
    c = tmp_path / "c.pt"
    args = parse(["reid", "train", "--market", str(root), "--epochs", "1", "--output", str(c),
                  "--keep-resume-file", "--vis-weighting", "rarity", "--phi", "2.5", *TINY])
    args.func(args)
    assert (tmp_path / "c.pt.resume").exists()
    args = parse(["reid", "train", "--market", str(root), "--epochs", "2", "--output", str(c), "--resume",
                  "--vis-weighting", "rarity", "--phi", "2.5", *TINY])
    args.func(args)
    ck = read_checkpoint(c)
    assert ck["epoch"] == 2 and [h["epoch"] for h in ck["history"]] == [1, 2]
    assert ck["data"]["phi"] == 2.5 and ck["data"]["vis_weighting"] == "rarity"


def test_user_errors(tmp_path):
    args = parse(["reid", "train", "--market", str(tmp_path / "nowhere"), "--output", str(tmp_path / "x.pt"),
                  *TINY])
    with pytest.raises(MifkitError):
        args.func(args)
    root = fake_market(tmp_path / "market")
    args = parse(["reid", "train", "--market", str(root), "--output", str(tmp_path / "x.pt"), *TINY[:-4],
                  "--eval-ids", "2", "--input-size", "12x3"])
    with pytest.raises(MifkitError):
        args.func(args)
