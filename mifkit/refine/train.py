"""``mifkit refine train``: train the refine head on jittered gt boxes, with held-out folds.

Folds are by sequence (`--folds "A,B;C;..."`): each fold trains a head on every other sequence
(minus those sharing its footage: MOT16-05-30 and MOT17-05-FRCNN are one recording) and reports
the held-out fold's figures only. `--final` also trains on everything: the head to ship.

Seeded and deterministic on the CPU (fixed torch seed, deterministic algorithms, per-step batch
draws from a generator seeded by (seed, step)); one torch thread unless `--threads`. Checkpoints are
written atomically and carry the training flags, the jitter and the sequences trained on.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F

from mifkit.errors import MifkitError
from mifkit.io.atomic import atomic_write_text
from mifkit.io.mot import find_sequences
from mifkit.refine.checkpoint import save_checkpoint
from mifkit.refine.data import NEGATIVE, POSITIVE, JitterConfig, Pairs, footage, sequence_pairs
from mifkit.refine.evaluate import EVAL_SEED_OFFSET, evaluate_pairs, format_table
from mifkit.refine.head import RefineHead, RefineHeadConfig, count_parameters
from mifkit.reid.data import to_model_input


def check_device(device: str) -> None:
    if device != "cpu" and not device.startswith("cuda"):
        raise MifkitError(f"--device: expected cpu or cuda[:N], got {device!r}")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise MifkitError("--device: CUDA requested but not available on this machine")


def select_sequences(data: Path, names: str | None) -> list[Path]:
    """The sequence folders under `data` (or `data` itself), optionally only the named ones."""
    seqs = find_sequences(data)
    if names:
        wanted = [n.strip() for n in names.split(",") if n.strip()]
        by_name = {s.name: s for s in seqs}
        missing = [n for n in wanted if n not in by_name]
        if missing:
            raise MifkitError(f"--sequences: no sequence {missing[0]!r} under {data} "
                              f"(found: {', '.join(sorted(by_name)) or 'none'})")
        seqs = [by_name[n] for n in wanted]
    return seqs


def parse_folds(text: str | None, names: list[str]) -> list[list[str]]:
    """'A,B;C' -> [['A', 'B'], ['C']], every name one of `names`."""
    if not text:
        return []
    folds = [[n.strip() for n in part.split(",") if n.strip()] for part in text.split(";")]
    for fold in folds:
        if not fold:
            raise MifkitError("--folds: an empty fold (expected 'SEQ,SEQ;SEQ;...')")
        for n in fold:
            if n not in names:
                raise MifkitError(f"--folds: unknown sequence {n!r} (found: {', '.join(names)})")
    return folds


def load_pairs(seq_dirs: list[Path], head: RefineHeadConfig, jitter: JitterConfig, *, seed: int,
               max_boxes: int, frame_stride: int = 1) -> Pairs:
    return Pairs.concat([sequence_pairs(s, head, jitter, seed=seed, max_boxes=max_boxes, frame_stride=frame_stride)
                         for s in seq_dirs])


def train_head(pairs: Pairs, *, steps: int, batch_size: int, lr: float, seed: int, device: str = "cpu",
               config: RefineHeadConfig | None = None, log=None) -> tuple[RefineHead, list[dict]]:
    """Adam with cosine decay; loss = smooth-L1 on the scaled deltas of regressed pairs + BCE on the
    person score of labelled pairs (positives weighted up to balance the negatives). Half of each
    batch is flipped left-right (dx flips sign)."""
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True)
    model = RefineHead(config).to(device).train()
    opt = torch.optim.Adam(model.parameters(), lr=lr, weight_decay=1e-4)
    targets = torch.from_numpy(pairs.targets)
    labels = torch.from_numpy(pairs.label.astype(np.float32))
    regress = torch.from_numpy(pairs.regress)
    n_pos = max(int((pairs.label == POSITIVE).sum()), 1)
    n_neg = max(int((pairs.label == NEGATIVE).sum()), 1)
    pos_weight = torch.tensor(n_neg / n_pos)
    history = []
    t0 = time.perf_counter()
    for step in range(steps):
        for g in opt.param_groups:
            g["lr"] = lr * 0.5 * (1 + math.cos(math.pi * step / max(steps, 1)))
        rng = np.random.default_rng([seed, step])
        idx = rng.integers(len(pairs), size=batch_size)
        flip = rng.random(batch_size) < 0.5
        crops = pairs.crops[idx].copy()
        crops[flip] = crops[flip, :, ::-1]
        x = to_model_input(crops).to(device)
        t = targets[idx].clone()
        t[torch.from_numpy(flip), 0] *= -1
        out = model(x).cpu()
        reg = regress[idx]
        lab = labels[idx]
        has = lab >= 0
        box_loss = F.smooth_l1_loss(out[reg, :4], t[reg], reduction="sum") / max(int(reg.sum()), 1)
        cls_loss = F.binary_cross_entropy_with_logits(out[has, 4], lab[has], pos_weight=pos_weight) \
            if has.any() else out[:, 4].sum() * 0
        loss = box_loss + cls_loss
        opt.zero_grad()
        loss.backward()
        opt.step()
        if log is not None and (step % 100 == 0 or step == steps - 1):
            rec = {"step": step, "box_loss": round(box_loss.item(), 4), "cls_loss": round(cls_loss.item(), 4),
                   "seconds": round(time.perf_counter() - t0, 1)}
            history.append(rec)
            log(rec)
    return model.eval(), history


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, type=Path, help="a folder of sequences with img1/ and gt/gt.txt "
                   "(e.g. ../shared/data/frames)")
    p.add_argument("--sequences", default=None, help="comma-separated sequence names to use (default: all)")
    p.add_argument("--folds", default=None, help="held-out folds 'A,B;C;...': one head per fold, trained on "
                   "the rest; figures reported on the held-out fold only")
    p.add_argument("--final", action="store_true", help="also train on every sequence -> OUT/refine_head.pt "
                   "(the default when --folds is not given)")
    p.add_argument("--out", required=True, type=Path, help="output folder (checkpoints, train.json)")
    p.add_argument("--steps", type=int, default=1200)
    p.add_argument("--batch-size", type=int, default=48)
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-boxes", type=int, default=800, help="gt people sampled per sequence")
    p.add_argument("--frame-stride", type=int, default=1, help="use every n-th frame")
    p.add_argument("--device", default="cpu", help="cpu, or cuda when a GPU is lent")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (1 on a shared machine)")


def run(args) -> int:
    for flag in ("steps", "batch_size", "max_boxes", "frame_stride", "threads"):
        if getattr(args, flag) < 1:
            raise MifkitError(f"--{flag.replace('_', '-')}: expected a positive integer, got {getattr(args, flag)}")
    if not (args.lr > 0):
        raise MifkitError(f"--lr: expected a positive number, got {args.lr}")
    check_device(args.device)
    torch.set_num_threads(args.threads)
    seq_dirs = select_sequences(args.data, args.sequences)
    names = [s.name for s in seq_dirs]
    folds = parse_folds(args.folds, names)
    head_cfg, jit = RefineHeadConfig(), JitterConfig()
    train_args = {"steps": args.steps, "batch_size": args.batch_size, "lr": args.lr, "seed": args.seed,
                  "max_boxes": args.max_boxes, "frame_stride": args.frame_stride, "jitter": jit.as_dict(),
                  "folds": args.folds}
    print(f"sampling pairs from {len(seq_dirs)} sequences ...", flush=True)
    train_pairs = {s.name: load_pairs([s], head_cfg, jit, seed=args.seed, max_boxes=args.max_boxes,
                                      frame_stride=args.frame_stride) for s in seq_dirs}
    for n, p in train_pairs.items():
        print(f"  {n}: {len(p)} pairs ({int((p.label == POSITIVE).sum())} person, "
              f"{int((p.label == NEGATIVE).sum())} not)", flush=True)
    report: dict = {"train_args": train_args, "folds": []}
    jobs: list[tuple[int | None, list[str]]] = [(k, fold) for k, fold in enumerate(folds)]
    if args.final or not folds:
        jobs.append((None, []))
    for k, held in jobs:
        held_footage = {footage(n) for n in held}
        used = [n for n in names if footage(n) not in held_footage]
        if not used:
            raise MifkitError(f"--folds: fold {k + 1 if k is not None else ''} leaves no sequence to train on")
        tag = f"fold {k + 1} (held out: {', '.join(held)})" if k is not None else "final (all sequences)"
        print(f"training {tag} on {len(used)} sequences", flush=True)
        model, history = train_head(Pairs.concat([train_pairs[n] for n in used]), steps=args.steps,
                                    batch_size=args.batch_size, lr=args.lr, seed=args.seed, device=args.device,
                                    config=head_cfg, log=lambda r: print(f"  {r}", flush=True))
        held_eval = {}
        if held:
            eval_pairs = load_pairs([s for s in seq_dirs if s.name in held], head_cfg, jit,
                                    seed=args.seed + EVAL_SEED_OFFSET, max_boxes=args.max_boxes)
            held_eval = evaluate_pairs(model, eval_pairs, device=args.device)
            print(format_table(held_eval), flush=True)
        name = f"fold{k + 1}.pt" if k is not None else "refine_head.pt"
        save_checkpoint(args.out / name, model.cpu(), train_args=train_args,
                        data={"train_sequences": used, "held_out": held}, history=history,
                        held_out_eval=held_eval)
        report["folds"].append({"checkpoint": name, "held_out": held, "train_sequences": used,
                                "held_out_eval": held_eval})
    report["parameters"] = count_parameters(RefineHead(head_cfg))
    report["model_config"] = head_cfg.as_dict()
    atomic_write_text(args.out / "train.json", json.dumps(report, indent=2, sort_keys=True) + "\n")
    print(f"wrote {args.out / 'train.json'}")
    return 0


__all__ = ["add_arguments", "run", "train_head", "load_pairs", "select_sequences", "check_device"]
