"""``mifkit reid train``: train the paper's occlusion-aware appearance model.

Defaults follow the paper (Section 4.1): 150 epochs, learning rate 3e-3, batch size 64, 512-d features.  Everything
is a flag.  Training is seeded and deterministic on the CPU: fixed torch / numpy seeds,
``torch.use_deterministic_algorithms``, and an augmentation RNG derived from ``(seed, epoch, sample index)``, so the
result does not depend on the number of data-loader workers.

Loss (paper Eq. 9 plus an optional distillation term, see :func:`mifkit.reid.mifnet.mifnet_loss`)::

    L = CE(identity) + (phi / N) * sum_i w_i (v_i - v*_i)^2 + lambda_d * mean_i (1 - cos(e_i, t_i))

``phi="auto"`` sets ``phi = 1 / Var(v*)`` over the (augmented) training targets, so a network that can only predict
the mean visibility pays 1.0 -- the same order as the identity loss near convergence -- however rare the occluded
samples are.  ``t_i`` are OSNet x0.25 (MSMT17) features of the clean crop (``--distill osnet``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import numpy as np
import torch

from mifkit.errors import MifkitError
from mifkit.reid import sources
from mifkit.reid.checkpoint import save_checkpoint
from mifkit.reid.data import AugmentConfig, SampleSet, augment, parse_size, to_model_input
from mifkit.reid.mifnet import MIFNet, MIFNetConfig, count_parameters, mifnet_loss

VIS_BINS = 10


# ------------------------------------------------------------------------------------------------ dataset
class AugmentedSamples(torch.utils.data.Dataset):
    """Augmented views; sample ``i`` of epoch ``e`` always gets the same view for the same seed."""

    def __init__(self, samples: SampleSet, labels: np.ndarray, size: tuple[int, int], aug: AugmentConfig,
                 seed: int) -> None:
        self.samples = samples
        self.labels = labels
        self.size = size
        self.aug = aug
        self.seed = seed
        self.base_vis = samples.vis_array()
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.samples)

    def view(self, i: int, epoch: int) -> tuple[np.ndarray, float]:
        rng = np.random.default_rng([self.seed, epoch, i])
        donor_idx = int(rng.integers(len(self.samples)))
        donor = self.samples.images[donor_idx] if donor_idx != i else None
        img, factor = augment(self.samples.images[i], self.size, self.aug, rng, donor)
        return img, float(self.base_vis[i]) * factor  # NaN (unknown) stays NaN

    def __getitem__(self, i: int):
        img, vis = self.view(i, self.epoch)
        return torch.from_numpy(img), int(self.labels[i]), torch.tensor(vis, dtype=torch.float32), i


def _collate(batch):
    imgs, labels, vis, idx = zip(*batch)
    return torch.stack(imgs), torch.tensor(labels), torch.stack(vis), torch.tensor(idx)


class EpochSampler(torch.utils.data.Sampler):
    """A seeded permutation per epoch."""

    def __init__(self, n: int, seed: int) -> None:
        self.n, self.seed, self.epoch = n, seed, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return self.n

    def __iter__(self):
        g = torch.Generator().manual_seed(self.seed * 100003 + self.epoch)
        return iter(torch.randperm(self.n, generator=g).tolist())


def _worker_init(worker_id: int) -> None:  # augmentation RNG is per sample; this only fixes library RNGs
    info = torch.utils.data.get_worker_info()
    np.random.seed((info.seed if info else worker_id) % 2**32)
    torch.set_num_threads(1)


# ------------------------------------------------------------------------------------------------ helpers
def choose_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise MifkitError("CUDA requested but not available", key="device")
    return torch.device(name)


def set_determinism(seed: int, device: torch.device) -> None:
    if device.type == "cuda":
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
        torch.backends.cudnn.benchmark = False
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    torch.use_deterministic_algorithms(True, warn_only=device.type == "cuda")


def simulated_vis_targets(ds: AugmentedSamples, draws: int = 1) -> np.ndarray:
    """Visibility targets of ``draws`` augmentation passes (epochs 10**6 + k, never used in training)."""
    out = []
    for k in range(draws):
        for i in range(len(ds)):
            out.append(ds.view(i, 10**6 + k)[1])
    return np.asarray(out, dtype=np.float64)


def rarity_table(targets: np.ndarray, bins: int = VIS_BINS, clip: float = 10.0) -> np.ndarray:
    """Per-bin inverse-frequency weights (mean 1 over the given known targets)."""
    t = targets[np.isfinite(targets)]
    idx = np.clip((t * bins).astype(int), 0, bins - 1)
    counts = np.bincount(idx, minlength=bins).astype(np.float64)
    w = np.where(counts > 0, counts.sum() / (bins * np.maximum(counts, 1)), 0.0)
    w = np.minimum(w, clip)
    mean = (w[idx]).mean() if len(idx) else 1.0
    return (w / mean).astype(np.float32)


def lr_at(step: int, total: int, warmup: int, base: float, final_ratio: float = 0.01) -> float:
    if step < warmup:
        return base * (step + 1) / warmup
    t = (step - warmup) / max(total - warmup, 1)
    return base * (final_ratio + (1 - final_ratio) * 0.5 * (1 + math.cos(math.pi * min(t, 1.0))))


def build_training_data(args) -> tuple[SampleSet, sources.Split | None, list[str]]:
    samples = SampleSet()
    split = None
    mot = [] if args.no_mot else list(args.mot or sources.DEFAULT_MOT_TRAIN)
    sources.check_disjoint(mot, [] if args.no_mot else list(args.mot_eval or sources.DEFAULT_MOT_EVAL))
    if not args.no_market:
        root = sources.resolve(args.market)
        split = sources.market_split(root, args.eval_ids, args.split_seed)
        samples.extend(sources.load_market_split(root, split, "train"))
    if mot:
        samples.extend(sources.load_mot_many(mot, args.mot_stride))
    if len(samples) == 0:
        raise MifkitError("no training data (both Market-1501 and MOT sources are disabled)")
    return samples, split, mot


# ------------------------------------------------------------------------------------------------ training
def train(args) -> dict:
    t_start = time.time()
    device = choose_device(args.device)
    if args.threads:
        torch.set_num_threads(args.threads)
    set_determinism(args.seed, device)
    size = parse_size(args.input_size)
    widths = tuple(int(v) for v in str(args.widths).split(","))
    if len(widths) != 4:
        raise MifkitError("--widths needs 4 comma-separated numbers (stem, block1, block2, block3)", key="widths")
    if args.epochs < 1 or args.batch_size < 2 or args.lr <= 0:
        raise MifkitError("need --epochs >= 1, --batch-size >= 2 and --lr > 0")
    out_path = Path(args.output)

    samples, split, mot = build_training_data(args)
    pid_names = sorted(set(samples.pids))
    label_of = {p: i for i, p in enumerate(pid_names)}
    labels = np.asarray([label_of[p] for p in samples.pids], dtype=np.int64)
    aug = AugmentConfig(occlude_p=args.occlude_p, rescale_p=args.rescale_p, flip_p=args.flip_p)
    ds = AugmentedSamples(samples, labels, size, aug, args.seed)

    # visibility-term weighting
    sim = simulated_vis_targets(ds)
    known = sim[np.isfinite(sim)]
    var = float(np.var(known)) if known.size else 0.0
    if str(args.phi) == "auto":
        phi = 1.0 / max(var, 1e-3) if known.size else 0.0
    else:
        phi = float(args.phi)
    table = rarity_table(sim) if args.vis_weighting == "rarity" else None

    teacher = None
    if args.distill == "osnet":
        from mifkit.reid.teacher import distillation_targets, osnet_features
        plain, mirror = osnet_features(samples, cache=args.teacher_cache, device=str(device),
                                       progress=not args.no_progress)
        teacher = torch.from_numpy(distillation_targets(plain, mirror))

    cfg = MIFNetConfig(num_classes=len(pid_names), input_size=size, widths=widths,
                       cascade_depth=args.cascade_depth, feature_dim=512)
    model = MIFNet(cfg).to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    sampler = EpochSampler(len(ds), args.seed)
    loader = torch.utils.data.DataLoader(ds, batch_size=args.batch_size, sampler=sampler, drop_last=True,
                                         num_workers=args.workers, collate_fn=_collate,
                                         worker_init_fn=_worker_init if args.workers else None)
    steps_per_epoch = len(loader)
    if steps_per_epoch == 0:
        raise MifkitError(f"batch size {args.batch_size} is larger than the {len(ds)} training samples",
                          key="batch-size")
    total_steps = steps_per_epoch * args.epochs
    if args.max_steps:
        total_steps = min(total_steps, args.max_steps)
    warmup = min(int(args.warmup_epochs * steps_per_epoch), max(total_steps // 5, 1))

    train_args = {k: (v if isinstance(v, (int, float, str, bool, type(None))) else list(v))
                  for k, v in vars(args).items() if k != "func"}
    data_info = {"market": None if args.no_market else str(sources.resolve(args.market)),
                 "mot_train": [str(sources.resolve(sources.split_stride(s, 1)[0])) for s in mot],
                 "mot_stride": args.mot_stride,
                 "num_samples": len(samples), "num_classes": len(pid_names),
                 "augment": aug.as_dict(), "phi": phi, "vis_target_var": var,
                 "vis_weighting": args.vis_weighting}
    if split is not None:
        data_info.update(split.as_dict())

    monitor = None
    if args.eval_every and split is not None:
        from mifkit.reid.data import load_market
        monitor = load_market(sources.resolve(args.market), split.eval_pids)

    start_epoch, history, step = 0, [], 0
    resume_path = out_path.with_name(out_path.name + ".resume")
    if args.resume:
        if not resume_path.is_file():
            raise MifkitError("nothing to resume: no resume file beside the output", file=resume_path)
        state = torch.load(resume_path, map_location="cpu", weights_only=True)
        model.load_state_dict(state["state_dict"])
        opt.load_state_dict(state["optimizer_state"])
        start_epoch, history, step = int(state["epoch"]) + 1, list(state["history"]), int(state["extra"]["step"])

    print(f"[reid train] {len(samples)} samples, {len(pid_names)} identities, input {size[0]}x{size[1]}, "
          f"{count_parameters(model)} parameters (+{count_parameters(model, False) - count_parameters(model)} "
          f"classifier), phi={phi:.3g} (Var(v*)={var:.4f}), distill={args.distill}, device={device}, "
          f"threads={torch.get_num_threads()}", flush=True)
    from tqdm import tqdm

    done = step >= total_steps
    for epoch in range(start_epoch, args.epochs):
        if done:
            break
        model.train()
        ds.set_epoch(epoch)
        sampler.set_epoch(epoch)
        sums = {"loss": 0.0, "ce": 0.0, "vis": 0.0, "kd": 0.0, "acc": 0.0}
        seen = 0
        t0 = time.time()
        bar = tqdm(loader, desc=f"epoch {epoch + 1}/{args.epochs}", disable=args.no_progress, leave=False,
                   mininterval=args.progress_interval)
        for imgs, lab, vis_t, idx in bar:
            for g in opt.param_groups:
                g["lr"] = lr_at(step, total_steps, warmup, args.lr)
            x = to_model_input(imgs.numpy()).to(device)
            lab, vis_t = lab.to(device), vis_t.to(device)
            logits, emb, vis = model(x)
            w = None
            if table is not None:
                b = torch.clamp((torch.nan_to_num(vis_t) * VIS_BINS).long(), 0, VIS_BINS - 1)
                w = torch.from_numpy(table).to(device)[b]
            terms = mifnet_loss(logits, lab, vis, vis_t, phi, vis_weight=w, label_smoothing=args.label_smoothing,
                                embedding=emb, teacher=None if teacher is None else teacher[idx].to(device),
                                distill_weight=args.distill_weight)
            opt.zero_grad(set_to_none=True)
            terms.total.backward()
            opt.step()
            n = len(lab)
            seen += n
            sums["loss"] += terms.total.item() * n
            sums["ce"] += terms.identity.item() * n
            sums["vis"] += terms.visibility.item() * n
            sums["kd"] += terms.distill.item() * n
            sums["acc"] += float((logits.argmax(1) == lab).float().sum())
            step += 1
            bar.set_postfix(loss=f"{sums['loss'] / seen:.3f}", refresh=False)
            if step >= total_steps:
                done = True
                break
        bar.close()
        rec = {k: v / max(seen, 1) for k, v in sums.items()}
        rec.update(epoch=epoch + 1, step=step, seconds=round(time.time() - t0, 1),
                   lr=opt.param_groups[0]["lr"])
        if monitor is not None and ((epoch + 1) % args.eval_every == 0 or epoch + 1 == args.epochs or done):
            from mifkit.reid.extract import batched_embed
            from mifkit.reid.metrics import all_vs_all
            feats, _ = batched_embed(model, monitor.images, size, True, batch_size=128, device=str(device))
            r = all_vs_all(feats, monitor.pids, monitor.cams)
            rec.update(heldout_rank1=r["rank1"], heldout_mAP=r["mAP"])
            print(f"[reid train] epoch {epoch + 1}: held-out rank-1 {100 * r['rank1']:.1f} mAP "
                  f"{100 * r['mAP']:.1f} (monitoring only; never used to pick a checkpoint)", flush=True)
        history.append(rec)
        print(f"[reid train] epoch {epoch + 1}: loss {rec['loss']:.4f} ce {rec['ce']:.4f} vis {rec['vis']:.4f} "
              f"kd {rec['kd']:.4f} acc {rec['acc']:.3f} ({rec['seconds']}s)", flush=True)
        extra = {"step": step, "elapsed_s": round(time.time() - t_start, 1), "class_names": pid_names}
        save_checkpoint(out_path, model, train_args=train_args, data=data_info, epoch=epoch + 1,
                        history=history, extra=extra)
        if not args.no_resume_file:
            save_checkpoint(resume_path, model, train_args=train_args, data=data_info, epoch=epoch,
                            history=history, extra=extra, optimizer_state=opt.state_dict())
    if resume_path.exists() and not args.keep_resume_file:
        resume_path.unlink()
    elapsed = time.time() - t_start
    print(f"[reid train] done in {elapsed / 60:.1f} min -> {out_path}", flush=True)
    return {"output": str(out_path), "elapsed_s": elapsed, "history": history}


# ------------------------------------------------------------------------------------------------ CLI
def add_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("data")
    g.add_argument("--market", default="market1501",
                   help="Market-1501 root with train/ and val/ (relative paths are looked up under "
                        f"$MIFKIT_DATA, default {sources.DEFAULT_DATA_ROOT})")
    g.add_argument("--no-market", action="store_true", help="do not train on Market-1501")
    g.add_argument("--eval-ids", type=int, default=100, help="Market identities held out for evaluation")
    g.add_argument("--split-seed", type=int, default=0, help="seed of the identity split")
    g.add_argument("--mot", action="append", metavar="SEQ",
                   help="MOT-format sequence folder to train on, SEQ@k keeps every k-th frame (repeatable; default: "
                        + ", ".join(sources.DEFAULT_MOT_TRAIN) + ")")
    g.add_argument("--mot-eval", action="append", metavar="SEQ",
                   help="sequences reserved for evaluation; training refuses to use them")
    g.add_argument("--no-mot", action="store_true", help="do not train on MOT crops")
    g.add_argument("--mot-stride", type=int, default=3, help="keep every k-th MOT frame")
    g = p.add_argument_group("model")
    g.add_argument("--input-size", default="128x64", help="HEIGHTxWIDTH of the model input (paper: 256x64)")
    g.add_argument("--widths", default="32,64,128,256", help="channels of stem, block 1, 2, 3")
    g.add_argument("--cascade-depth", type=int, default=3, help="cascaded 3x3 convs per block")
    g = p.add_argument_group("optimisation")
    g.add_argument("--epochs", type=int, default=150)
    g.add_argument("--lr", type=float, default=3e-3)
    g.add_argument("--batch-size", type=int, default=64)
    g.add_argument("--weight-decay", type=float, default=5e-4)
    g.add_argument("--warmup-epochs", type=float, default=1.0)
    g.add_argument("--label-smoothing", type=float, default=0.1)
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--max-steps", type=int, default=0, help="stop after this many steps (0: no limit)")
    g = p.add_argument_group("visibility")
    g.add_argument("--phi", default="auto", help="visibility-loss coefficient, or 'auto' = 1/Var(v*)")
    g.add_argument("--vis-weighting", choices=("none", "rarity"), default="none",
                   help="per-sample inverse-frequency weights of the visibility targets")
    g.add_argument("--occlude-p", type=float, default=0.5, help="probability of a synthetic occluder")
    g.add_argument("--rescale-p", type=float, default=0.5, help="probability of a down-up rescale")
    g.add_argument("--flip-p", type=float, default=0.5)
    g = p.add_argument_group("distillation")
    g.add_argument("--distill", choices=("none", "osnet"), default="none",
                   help="add a cosine loss towards OSNet x0.25 (MSMT17) features of the clean crop")
    g.add_argument("--distill-weight", type=float, default=10.0)
    g.add_argument("--teacher-cache", default=None, help=".npz cache of the teacher features")
    g = p.add_argument_group("run")
    g.add_argument("--output", "-o", default="runs/reid/mifnet.pt")
    g.add_argument("--device", default="auto", help="auto, cpu or cuda[:i]")
    g.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch default)")
    g.add_argument("--workers", type=int, default=0, help="data-loader worker processes")
    g.add_argument("--resume", action="store_true", help="continue from <output>.resume")
    g.add_argument("--no-resume-file", action="store_true", help="do not write <output>.resume each epoch")
    g.add_argument("--keep-resume-file", action="store_true")
    g.add_argument("--no-progress", action="store_true")
    g.add_argument("--progress-interval", type=float, default=1.0, help="seconds between progress-bar updates")
    g.add_argument("--eval-every", type=int, default=0,
                   help="print held-out rank-1/mAP every N epochs (monitoring only; 0: never)")
    g.add_argument("--json", default=None, help="write the training history here")


def run(args) -> int:
    result = train(args)
    if args.json:
        from mifkit.io.atomic import atomic_write_text
        atomic_write_text(args.json, json.dumps(result, indent=2) + "\n")
    return 0
