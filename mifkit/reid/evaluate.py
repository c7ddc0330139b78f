"""``mifkit reid eval``: rank-1 / mAP on held-out Market-1501 identities and visibility MAE on MOT crops.

Every model is scored under one protocol (:mod:`mifkit.reid.metrics`): all-vs-all across cameras over the images
of the held-out identities (``train/`` and ``val/`` merged), cosine distance of L2-normalised features, no flip
averaging unless ``--flip``.  Models:

* ``mifnet``  -- a paper-model checkpoint (``--checkpoint``, default the one shipped in ``mifkit/weights``).  The
  identity split defaults to the checkpoint's own, and the command refuses to score identities the checkpoint was
  trained on.
* ``random``  -- the same architecture (the checkpoint's config, or the default one) at its seeded initialisation.
* ``osnet``   -- the pretrained OSNet x0.25 MSMT17 weights shipped in the package (input 256x128).

Visibility MAE is measured on the pedestrian gt boxes with known visibility of the ``--mot-eval`` sequences
(never used in training), and on the held-out Market crops with the training-time synthetic occluder pasted on
half of them (seeded); the MAE of always answering 1.0 is printed beside each for scale.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from mifkit.errors import MifkitError
from mifkit.io.atomic import atomic_write_text
from mifkit.reid import sources
from mifkit.reid.data import AugmentConfig, SampleSet, augment, load_market
from mifkit.reid.extract import batched_embed
from mifkit.reid.metrics import all_vs_all
from mifkit.reid.mifnet import MIFNet, MIFNetConfig, count_parameters


def _model_for(kind: str, checkpoint: str | None, seed: int):
    """(model, input_size, has_visibility, checkpoint dict or None, label)."""
    if kind == "osnet":
        from mifkit.reid.osnet import INPUT_SIZE, load_osnet
        return load_osnet(), INPUT_SIZE, False, None, "OSNet x0.25 MSMT17 (pretrained)"
    from mifkit.reid.checkpoint import load_mifnet, read_checkpoint
    ckpt: dict | None
    if kind == "mifnet":
        model, ckpt = load_mifnet(checkpoint)
        return model, tuple(model.config.input_size), True, ckpt, "paper model (trained)"
    if kind == "random":
        ckpt = None
        if checkpoint is not None or _packaged_exists():
            ckpt = read_checkpoint(checkpoint)
            cfg = MIFNetConfig.from_dict(ckpt["model_config"])
        else:
            cfg = MIFNetConfig()
        torch.manual_seed(seed)
        model = MIFNet(cfg).eval()
        return model, tuple(cfg.input_size), True, ckpt, "paper model (random init)"
    raise MifkitError(f"unknown model {kind!r} (mifnet, random or osnet)", key="model")


def _packaged_exists() -> bool:
    from mifkit.reid.checkpoint import packaged_mifnet_path
    return packaged_mifnet_path().is_file()


def synthetic_occlusion_set(market: SampleSet, seed: int = 0, p: float = 0.5) -> tuple[list, np.ndarray]:
    """The held-out crops with the training-time synthetic occluder (probability ``p``, no other augmentation),
    drawn from an RNG seeded per image; returns (crops, visible fractions).  In-distribution for the visibility
    branch, but on identities it never saw."""
    cfg = AugmentConfig(crop_area=(1.0, 1.0), crop_aspect=(1.0, 1.0), rescale_p=0.0, flip_p=0.0, occlude_p=p)
    crops, vis = [], []
    n = len(market)
    for i, img in enumerate(market.images):
        rng = np.random.default_rng([seed, 7, i])
        j = int(rng.integers(n))
        view, f = augment(img, img.shape[:2], cfg, rng, market.images[j] if j != i else None)
        crops.append(view)
        vis.append(f)
    return crops, np.asarray(vis, dtype=np.float32)


def resolve_split(args, ckpt: dict | None) -> tuple[int, int]:
    data = (ckpt or {}).get("data", {})
    eval_ids = args.eval_ids if args.eval_ids is not None else int(data.get("eval_ids", 100))
    seed = args.split_seed if args.split_seed is not None else int(data.get("split_seed", 0))
    return eval_ids, seed


def check_held_out(ckpt: dict | None, eval_pids: list[str]) -> None:
    if not ckpt:
        return
    trained = set(ckpt.get("extra", {}).get("class_names", []))
    overlap = sorted(trained & {f"market:{p}" for p in eval_pids})
    if overlap:
        raise MifkitError(f"{len(overlap)} evaluation identities were used to train this checkpoint "
                          f"(e.g. {overlap[0]}); use its own split (omit --eval-ids/--split-seed)", key="split")


def evaluate(args) -> dict:
    t0 = time.time()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = args.device
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    kinds = args.model or ["mifnet", "random", "osnet"]
    market_root = sources.resolve(args.market)
    loaded = [(k, *_model_for(k, args.checkpoint, args.seed)) for k in kinds]
    ref_ckpt = next((c for (_, _, _, _, c, _) in loaded if c is not None), None)
    eval_ids, split_seed = resolve_split(args, ref_ckpt)
    split = sources.market_split(market_root, eval_ids, split_seed)
    for (_, _, _, _, c, _) in loaded:
        check_held_out(c, split.eval_pids)
    market = load_market(market_root, split.eval_pids)
    mot_seqs = list(args.mot_eval or sources.DEFAULT_MOT_EVAL)
    if ref_ckpt is not None:
        trained_seqs = {Path(s).name for s in ref_ckpt.get("data", {}).get("mot_train", [])}
        both = sorted(trained_seqs & {Path(sources.split_stride(s, 1)[0]).name for s in mot_seqs})
        if both:
            raise MifkitError(f"MOT sequences used in training cannot score visibility: {', '.join(both)}",
                              key="mot-eval")
    mot = sources.load_mot_many(mot_seqs, 1) if not args.no_mot else SampleSet()
    mot_vis = mot.vis_array()
    known = np.isfinite(mot_vis)
    mot_known = mot.subset(np.flatnonzero(known))
    synth_crops, synth_vis = synthetic_occlusion_set(market, seed=args.seed)
    rows = []
    for kind, model, size, has_vis, ckpt, label in loaded:
        t = time.time()
        if kind == "osnet" and args.teacher_cache and not args.flip:
            from mifkit.reid.teacher import osnet_features
            feats, _ = osnet_features(market, cache=args.teacher_cache, device=device, progress=not args.no_progress)
        else:
            feats, _ = batched_embed(model, market.images, size, has_vis, batch_size=args.batch_size,
                                     device=device, flip_average=args.flip, progress=not args.no_progress,
                                     desc=kind)
        r = all_vs_all(feats, market.pids, market.cams)
        row = {"model": kind, "label": label, "input": f"{size[0]}x{size[1]}",
               "params": count_parameters(model), "rank1": r["rank1"], "rank5": r["rank5"],
               "rank10": r["rank10"], "mAP": r["mAP"], "num_queries": r["num_queries"],
               "num_images": r["num_images"], "num_ids": r["num_ids"]}
        if has_vis and len(mot_known):
            _, v = batched_embed(model, mot_known.images, size, True, batch_size=args.batch_size, device=device)
            assert v is not None  # a model with a visibility branch returns visibilities
            row["vis_mae"] = float(np.mean(np.abs(v - mot_known.vis_array())))
            row["vis_corr"] = float(np.corrcoef(v, mot_known.vis_array())[0, 1]) if len(v) > 2 else float("nan")
        else:
            row["vis_mae"] = None
        if has_vis:
            _, v = batched_embed(model, synth_crops, size, True, batch_size=args.batch_size, device=device)
            row["vis_mae_synthetic"] = float(np.mean(np.abs(v - synth_vis)))
        else:
            row["vis_mae_synthetic"] = None
        if ckpt is not None and kind == "mifnet":
            row["checkpoint"] = str(args.checkpoint or "packaged")
        row["seconds"] = round(time.time() - t, 1)
        rows.append(row)
    result = {
        "protocol": "all-vs-all across cameras (same-identity same-camera gallery images removed), cosine distance",
        "market_root": str(market_root), "eval_ids": eval_ids, "split_seed": split_seed,
        "eval_pids": split.eval_pids,
        "mot_eval": [str(sources.resolve(sources.split_stride(s, 1)[0])) for s in mot_seqs],
        "mot_vis_crops": int(len(mot_known)),
        "vis_mae_always_one": float(np.mean(np.abs(1.0 - mot_known.vis_array()))) if len(mot_known) else None,
        "synthetic_vis_mae_always_one": float(np.mean(np.abs(1.0 - synth_vis))),
        "flip": bool(args.flip), "rows": rows, "seconds": round(time.time() - t0, 1),
    }
    return result


def format_table(result: dict) -> str:
    head = ["model", "input", "params", "rank-1", "rank-5", "mAP", "vis MAE (MOT)", "vis MAE (synthetic)"]
    lines = []
    for r in result["rows"]:
        lines.append([r["label"], r["input"], f"{r['params']:,}", f"{100 * r['rank1']:.1f}",
                      f"{100 * r['rank5']:.1f}", f"{100 * r['mAP']:.1f}",
                      "-" if r["vis_mae"] is None else f"{r['vis_mae']:.3f}",
                      "-" if r.get("vis_mae_synthetic") is None else f"{r['vis_mae_synthetic']:.3f}"])
    widths = [max(len(h), *(len(line[i]) for line in lines)) for i, h in enumerate(head)]
    fmt = lambda cells: "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths)) + " |"  # noqa: E731
    out = [fmt(head), "|" + "|".join("-" * (w + 2) for w in widths) + "|"] + [fmt(line) for line in lines]
    r0 = result["rows"][0] if result["rows"] else {}
    out.append(f"Market-1501: {r0.get('num_ids', 0)} held-out identities (split seed {result['split_seed']}), "
               f"{r0.get('num_images', 0)} images, {r0.get('num_queries', 0)} queries; "
               f"visibility: {result['mot_vis_crops']} MOT crops"
               + (f" (always-1.0 MAE {result['vis_mae_always_one']:.3f})"
                  if result["vis_mae_always_one"] is not None else "")
               + f"; synthetic: the held-out crops, half with a training-style occluder (always-1.0 MAE "
                 f"{result['synthetic_vis_mae_always_one']:.3f})")
    return "\n".join(out)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", action="append", choices=("mifnet", "random", "osnet"),
                   help="model(s) to score (repeatable; default all three)")
    p.add_argument("--checkpoint", default=None, help="paper-model checkpoint (default: the packaged one)")
    p.add_argument("--market", default="market1501", help="Market-1501 root")
    p.add_argument("--eval-ids", type=int, default=None, help="held-out identities (default: the checkpoint's)")
    p.add_argument("--split-seed", type=int, default=None, help="identity split seed (default: the checkpoint's)")
    p.add_argument("--mot-eval", action="append", metavar="SEQ",
                   help="MOT sequences for visibility MAE (default: " + ", ".join(sources.DEFAULT_MOT_EVAL) + ")")
    p.add_argument("--no-mot", action="store_true", help="skip the visibility evaluation")
    p.add_argument("--flip", action="store_true", help="average features of each crop and its mirror image")
    p.add_argument("--seed", type=int, default=0, help="seed of the random-init model")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--device", default="auto")
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--teacher-cache", default=None, help="reuse OSNet features from this .npz cache")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--json", default=None, help="write the results here (atomically)")


def run(args) -> int:
    result = evaluate(args)
    print(format_table(result))
    if args.json:
        atomic_write_text(args.json, json.dumps(result, indent=2) + "\n")
    return 0
