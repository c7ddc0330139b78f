"""``mifkit refine train``: train the refine head on jittered gt boxes, with held-out folds.

Folds are by sequence (`--folds "A,B;C;..."`): each fold trains a head on every other sequence
(minus those sharing its footage: MOT16-05-30 and MOT17-05-FRCNN are one recording) and reports
the held-out fold's figures only. `--final` also trains on everything: the head to ship.

`--calibrate` shrinks each head's four box deltas toward zero by per-delta factors in [0, 1] fitted
(least squares) on footage the head was not trained on, so a head says "leave the box" as much as it
is wrong on unseen recordings: a fold head's factors come from an inner head trained on its training
sequences minus the next fold's (`--folds` order, cyclic) and evaluated there; the final head's from
the uncalibrated fold heads on their held-out folds. Calibration proposals are drawn with their own
seed (seed + CALIBRATION_SEED_OFFSET), apart from training and evaluation. The factors are folded
into the output layer (the checkpoint format is unchanged) and recorded in the checkpoint's
`data.calibration`; the uncalibrated head is kept beside it as `*_raw.pt`.

Seeded and deterministic on the CPU (fixed torch seed, deterministic algorithms, per-step batch
draws from a generator seeded by (seed, step)); one torch thread unless `--threads`. Checkpoints are
written atomically and carry the training flags, the jitter and the sequences trained on.
"""

from __future__ import annotations

import argparse
import copy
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
from mifkit.refine.data import NEGATIVE, POSITIVE, AugmentConfig, JitterConfig, Pairs, augment, footage, sequence_pairs
from mifkit.refine.evaluate import EVAL_SEED_OFFSET, evaluate_pairs, format_table, head_outputs
from mifkit.refine.head import RefineHead, RefineHeadConfig, count_parameters
from mifkit.reid.data import to_model_input

CALIBRATION_SEED_OFFSET = 2_000_003


def raw_deltas(model: RefineHead, pairs: Pairs) -> np.ndarray:
    """The head's four scaled deltas (N, 4) for every pair's crop (on the device the head is on)."""
    return head_outputs(model, pairs, device=next(model.parameters()).device)[:, :4].astype(np.float64)


def fit_shrink(pred: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Per column, the factor a in [0, 1] minimising sum (a * pred - target)^2 (1 where pred is all 0)."""
    pred, target = np.asarray(pred, dtype=np.float64), np.asarray(target, dtype=np.float64)
    den = (pred ** 2).sum(axis=0)
    a = np.divide((pred * target).sum(axis=0), den, out=np.ones(pred.shape[1]), where=den > 0)
    return np.clip(a, 0.0, 1.0)


def apply_shrink(model: RefineHead, shrink: np.ndarray) -> RefineHead:
    """Scale the head's four delta outputs by `shrink` (the person logit is untouched), in place."""
    f = torch.as_tensor(np.asarray(shrink), dtype=model.out.weight.dtype, device=model.out.weight.device)
    with torch.no_grad():
        model.out.weight[:4] *= f[:, None]
        model.out.bias[:4] *= f
    return model


def check_rate(flag: str, value: float) -> None:
    """A per-box count of extra pairs (`--detector-per-box`, `--part-negatives`): finite, >= 0."""
    if not (value >= 0 and math.isfinite(value)):
        raise MifkitError(f"--{flag.replace('_', '-')}: expected a number >= 0, got {value}")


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
               config: RefineHeadConfig | None = None, augment_config: AugmentConfig | None = None,
               log=None) -> tuple[RefineHead, list[dict]]:
    """Adam with cosine decay; loss = smooth-L1 on the scaled deltas of regressed pairs + BCE on the
    person score of labelled pairs (positives weighted up to balance the negatives). Half of each
    batch is flipped left-right (dx flips sign); `augment_config` degrades the crops (off: None)."""
    aug = augment_config or AugmentConfig()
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
        crops = augment(crops, aug, rng)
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
    p.add_argument("--photometric", type=float, default=0.0, help="share of training crops given a random "
                   "brightness / contrast / gamma / colour change (default 0: off)")
    p.add_argument("--blur", type=float, default=0.0, help="share of training crops blurred (defocus or "
                   "camera-motion line, up to 9 px; default 0: off)")
    p.add_argument("--lowres", type=float, default=0.0, help="share of training crops down-sampled 1.5-4x "
                   "and back (default 0: off)")
    p.add_argument("--detector-per-box", type=float, default=0.0, help="also train on the sequences' own "
                   "detections (det/det.txt), this many per sampled gt box, labelled by their gt overlap "
                   "(default 0: off)")
    p.add_argument("--part-negatives", type=float, default=0.0, help="also train on parts of people (boxes "
                   "inside a gt person's, overlapping every gt box by < 0.3) as not a person, this many per "
                   "sampled gt box (default 0: off)")
    p.add_argument("--calibrate", action="store_true", help="shrink each head's box deltas toward zero by "
                   "factors fitted on footage it was not trained on (needs 2+ folds; an inner head per fold)")
    p.add_argument("--device", default="cpu", help="cpu, or cuda when a GPU is lent")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (1 on a shared machine)")


def run(args) -> int:
    for flag in ("steps", "batch_size", "max_boxes", "frame_stride", "threads"):
        if getattr(args, flag) < 1:
            raise MifkitError(f"--{flag.replace('_', '-')}: expected a positive integer, got {getattr(args, flag)}")
    if not (args.lr > 0):
        raise MifkitError(f"--lr: expected a positive number, got {args.lr}")
    for flag in ("photometric", "blur", "lowres"):
        if not (0.0 <= getattr(args, flag) <= 1.0):
            raise MifkitError(f"--{flag}: expected a share between 0 and 1, got {getattr(args, flag)}")
    for flag in ("detector_per_box", "part_negatives"):
        check_rate(flag, getattr(args, flag))
    check_device(args.device)
    torch.set_num_threads(args.threads)
    seq_dirs = select_sequences(args.data, args.sequences)
    names = [s.name for s in seq_dirs]
    folds = parse_folds(args.folds, names)
    if args.calibrate and len(folds) < 2:
        raise MifkitError("--calibrate: needs --folds with at least two folds (a fold head is calibrated "
                          "on the next fold)")
    head_cfg, jit = RefineHeadConfig(), JitterConfig(detector_per_box=args.detector_per_box,
                                                  part_per_box=args.part_negatives)
    aug = AugmentConfig(photometric=args.photometric, blur=args.blur, lowres=args.lowres)
    train_args = {"steps": args.steps, "batch_size": args.batch_size, "lr": args.lr, "seed": args.seed,
                  "max_boxes": args.max_boxes, "frame_stride": args.frame_stride, "jitter": jit.as_dict(),
                  "augment": aug.as_dict(), "calibrate": bool(args.calibrate), "folds": args.folds}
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
    fit = dict(steps=args.steps, batch_size=args.batch_size, lr=args.lr, seed=args.seed, device=args.device,
               config=head_cfg, augment_config=aug, log=lambda r: print(f"  {r}", flush=True))
    cal_seed = args.seed + CALIBRATION_SEED_OFFSET
    raw_folds: list[tuple[RefineHead, list[str]]] = []  # uncalibrated fold heads, for the final's factors
    for k, held in jobs:
        held_footage = {footage(n) for n in held}
        used = [n for n in names if footage(n) not in held_footage]
        if not used:
            raise MifkitError(f"--folds: fold {k + 1 if k is not None else ''} leaves no sequence to train on")
        tag = f"fold {k + 1} (held out: {', '.join(held)})" if k is not None else "final (all sequences)"
        print(f"training {tag} on {len(used)} sequences", flush=True)
        model, history = train_head(Pairs.concat([train_pairs[n] for n in used]), **fit)
        calibration = None
        if args.calibrate:
            if k is not None:  # an inner head without the next fold, evaluated on it
                cal = folds[(k + 1) % len(folds)]
                cal_footage = {footage(n) for n in cal}
                inner_used = [n for n in used if footage(n) not in cal_footage]
                if not inner_used:
                    raise MifkitError(f"--calibrate: fold {k + 1} leaves no sequence for its inner head")
                print(f"  calibration: inner head on {len(inner_used)} sequences, evaluated on {', '.join(cal)}",
                      flush=True)
                inner, _ = train_head(Pairs.concat([train_pairs[n] for n in inner_used]), **fit)
                cal_pairs = load_pairs([s for s in seq_dirs if s.name in cal], head_cfg, jit, seed=cal_seed,
                                       max_boxes=args.max_boxes)
                pred = raw_deltas(inner, cal_pairs)[cal_pairs.regress]
                target = cal_pairs.targets[cal_pairs.regress]
                raw_folds.append((model, held))
            else:  # the fold heads on their held-out folds
                preds, targets = [], []
                for fold_model, fold_held in raw_folds:
                    cal_pairs = load_pairs([s for s in seq_dirs if s.name in fold_held], head_cfg, jit,
                                           seed=cal_seed, max_boxes=args.max_boxes)
                    preds.append(raw_deltas(fold_model, cal_pairs)[cal_pairs.regress])
                    targets.append(cal_pairs.targets[cal_pairs.regress])
                cal = [n for _, fold_held in raw_folds for n in fold_held]
                pred, target = np.concatenate(preds), np.concatenate(targets)
            shrink = fit_shrink(pred, target)
            calibration = {"shrink": [round(float(v), 6) for v in shrink], "sequences": cal, "pairs": len(pred),
                           "source": "inner head" if k is not None else "fold heads on their held-out folds"}
            print(f"  calibration: delta shrink {calibration['shrink']} from {len(pred)} pairs", flush=True)
        name = f"fold{k + 1}.pt" if k is not None else "refine_head.pt"
        data: dict[str, object] = {"train_sequences": used, "held_out": held}
        eval_pairs = load_pairs([s for s in seq_dirs if s.name in held], head_cfg, jit,
                                seed=args.seed + EVAL_SEED_OFFSET, max_boxes=args.max_boxes) if held else None
        if calibration is not None:
            raw_eval = evaluate_pairs(model, eval_pairs, device=args.device) if eval_pairs is not None else {}
            save_checkpoint(args.out / name.replace(".pt", "_raw.pt"), model.cpu(), train_args=train_args,
                            data=data, history=history, held_out_eval=raw_eval)
            # the raw head stays in raw_folds for the final's factors: calibrate a copy
            model = apply_shrink(copy.deepcopy(model), np.array(calibration["shrink"]))
            data = {**data, "calibration": calibration}
        held_eval = {}
        if eval_pairs is not None:
            held_eval = evaluate_pairs(model, eval_pairs, device=args.device)
            print(format_table(held_eval), flush=True)
        save_checkpoint(args.out / name, model.cpu(), train_args=train_args, data=data, history=history,
                        held_out_eval=held_eval)
        entry = {"checkpoint": name, "held_out": held, "train_sequences": used, "held_out_eval": held_eval}
        if calibration is not None:
            entry["calibration"] = calibration
        report["folds"].append(entry)
    report["parameters"] = count_parameters(RefineHead(head_cfg))
    report["model_config"] = head_cfg.as_dict()
    atomic_write_text(args.out / "train.json", json.dumps(report, indent=2, sort_keys=True) + "\n")
    print(f"wrote {args.out / 'train.json'}")
    return 0


__all__ = ["add_arguments", "run", "train_head", "fit_shrink", "apply_shrink", "raw_deltas", "load_pairs",
           "select_sequences", "check_device", "check_rate"]
