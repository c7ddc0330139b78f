"""``mifkit refine eval``: IoU with gt before and after regression, person-score ROC AUC.

Figures are per sequence, and a sequence the checkpoint was trained on (or shares footage with
one it was trained on) is marked, so only held-out figures are quoted (docs/results.md)."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from mifkit.geometry import pair_iou
from mifkit.io.atomic import atomic_write_text
from mifkit.refine.data import NEGATIVE, POSITIVE, JitterConfig, Pairs, footage

EVAL_SEED_OFFSET = 1_000_003  # eval proposals are drawn apart from any training draw of the same seed


def roc_auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve (Mann-Whitney U with mid-ranks for ties); NaN without both classes."""
    pos, neg = labels == POSITIVE, labels == NEGATIVE
    n_pos, n_neg = int(pos.sum()), int(neg.sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    s = scores[pos | neg]
    y = labels[pos | neg] == POSITIVE
    order = np.argsort(s, kind="stable")
    ranks = np.empty(len(s))
    sorted_s = s[order]
    # mid-ranks: every run of equal scores gets the mean of its positions
    starts = np.r_[0, (np.diff(sorted_s) != 0).nonzero()[0] + 1]
    ends = np.r_[starts[1:], len(s)]
    mid = (starts + ends + 1) / 2.0
    ranks[order] = np.repeat(mid, ends - starts)
    return float((ranks[y].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


@torch.inference_mode()
def head_outputs(model, pairs: Pairs, *, device: str | torch.device = "cpu", batch_size: int = 256) -> np.ndarray:
    """The head's raw outputs (N, 5) float32 for every pair's crop: four scaled deltas, the person logit."""
    from mifkit.reid.data import to_model_input

    model.eval()
    out = np.empty((len(pairs), 5), dtype=np.float32)
    for s in range(0, len(pairs), batch_size):
        out[s:s + batch_size] = model(to_model_input(pairs.crops[s:s + batch_size]).to(device)).float().cpu().numpy()
    return out


def predict(model, pairs: Pairs, *, device: str = "cpu", batch_size: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """Refined boxes and person probabilities of every pair's proposal."""
    from mifkit.refine.head import decode

    out = head_outputs(model, pairs, device=device, batch_size=batch_size)
    return decode(pairs.proposals, out[:, :4]), 1.0 / (1.0 + np.exp(-out[:, 4].astype(np.float64)))


def evaluate_pairs(model, pairs: Pairs, *, device: str = "cpu") -> dict[str, dict]:
    """Per sequence: pairs, mean IoU of the regressed proposals with gt before / after, ROC AUC, on the
    jittered and background proposals; the same under "detector" for the detector's own boxes, if any."""
    boxes, scores = predict(model, pairs, device=device)
    assert pairs.detector is not None

    def figures(sel: np.ndarray) -> dict:
        reg = sel & pairs.regress
        before = pair_iou(pairs.proposals[reg], pairs.gt[reg])
        after = pair_iou(boxes[reg], pairs.gt[reg])
        return {"pairs": int(sel.sum()), "regressed": int(reg.sum()),
                "iou_before": round(float(before.mean()), 4) if len(before) else None,
                "iou_after": round(float(after.mean()), 4) if len(after) else None,
                "improved": round(float((after > before).mean()), 4) if len(before) else None,
                "auc": round(roc_auc(scores[sel], pairs.label[sel]), 4),
                "positives": int((pairs.label[sel] == POSITIVE).sum()),
                "negatives": int((pairs.label[sel] == NEGATIVE).sum())}

    out = {}
    for k, name in enumerate(pairs.names):
        sel = pairs.sequence == k
        out[name] = figures(sel & ~pairs.detector)
        if (sel & pairs.detector).any():
            out[name]["detector"] = figures(sel & pairs.detector)
    return out


def format_table(results: dict[str, dict], trained_on: set[str] | None = None) -> str:
    fmt = lambda v: "-" if v is None or v != v else f"{v:.3f}"  # noqa: E731
    det = any("detector" in r for r in results.values())
    head = f"{'sequence':<18} {'pairs':>6} {'IoU before':>10} {'IoU after':>9} {'AUC':>6}"
    if det:
        head += f" {'det pairs':>9} {'det IoU':>13} {'det AUC':>7}"
    lines = [head + "  held out"]
    for name, r in results.items():
        held = "no (trained on)" if trained_on is not None and footage(name) in trained_on else "yes"
        line = f"{name:<18} {r['pairs']:>6} {fmt(r['iou_before']):>10} {fmt(r['iou_after']):>9} {fmt(r['auc']):>6}"
        if det:
            d = r.get("detector", {"pairs": 0, "iou_before": None, "iou_after": None, "auc": None})
            line += f" {d['pairs']:>9} {fmt(d['iou_before']) + ' > ' + fmt(d['iou_after']):>13} {fmt(d['auc']):>7}"
        lines.append(f"{line}  {held}")
    return "\n".join(lines)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", default=None, help="refine head checkpoint (default: the one shipped)")
    p.add_argument("--data", required=True, type=Path, help="a sequence folder or a folder of sequences "
                   "with img1/ and gt/gt.txt")
    p.add_argument("--sequences", default=None, help="comma-separated sequence names to evaluate (default: all)")
    p.add_argument("--max-boxes", type=int, default=600, help="gt people sampled per sequence")
    p.add_argument("--seed", type=int, default=0, help="seed of the evaluation proposals")
    p.add_argument("--part-negatives", type=float, default=None, help="parts of people as negatives, this many "
                   "per sampled gt box (default: as the checkpoint was trained; 0 compares heads trained with "
                   "and without them on the same pairs)")
    p.add_argument("--detector-per-box", type=float, default=None, help="also score the sequences' own "
                   "detections, this many per sampled gt box (default: as the checkpoint was trained)")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    p.add_argument("--json", type=Path, default=None, help="also write the figures here")


def run(args) -> int:
    from mifkit.refine.checkpoint import load_head
    from mifkit.refine.train import check_device, check_rate, load_pairs, select_sequences

    torch.set_num_threads(max(1, args.threads))
    check_device(args.device)
    model, ckpt = load_head(args.checkpoint)
    model.to(args.device)
    seq_dirs = select_sequences(args.data, args.sequences)
    head_cfg = model.config
    jit = JitterConfig(**ckpt.get("train_args", {}).get("jitter", {})) if ckpt.get("train_args", {}).get(
        "jitter") else JitterConfig()
    for flag, key in (("detector_per_box", "detector_per_box"), ("part_negatives", "part_per_box")):
        value = getattr(args, flag)
        if value is not None:
            check_rate(flag, value)
            jit = replace(jit, **{key: value})
    pairs = load_pairs(seq_dirs, head_cfg, jit, seed=args.seed + EVAL_SEED_OFFSET, max_boxes=args.max_boxes)
    results = evaluate_pairs(model, pairs, device=args.device)
    trained = {footage(n) for n in ckpt.get("data", {}).get("train_sequences", [])}
    print(format_table(results, trained))
    if args.json is not None:
        for name, r in results.items():
            r["held_out"] = footage(name) not in trained
        atomic_write_text(args.json, json.dumps({"checkpoint": str(args.checkpoint or "packaged"),
                                                 "sequences": results}, indent=2, sort_keys=True) + "\n")
    if any(footage(n) in trained for n in results):
        print("note: rows marked 'no' were trained on; quote held-out rows only", file=sys.stderr)
    return 0
