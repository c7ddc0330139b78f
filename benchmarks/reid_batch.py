"""Crops per second of the re-id models against the batch size.

    python benchmarks/reid_batch.py                     # both models, CPU, torch threads 2
    python benchmarks/reid_batch.py --device cuda       # on a GPU when there is one
    python benchmarks/reid_batch.py --models mifnet --batch-sizes 1,26 --repeats 5 --json out.json

Each measurement embeds the same set of real-looking crops (resized once, outside the timed region) through
``ReidExtractor.embed_resized`` -- normalisation, forward pass, L2 normalisation and the copy back to numpy --
with a fixed batch size, after one warm-up pass; the best of ``--repeats`` runs is reported (the least disturbed
by other processes on a shared machine).  The ratio column is crops/s over crops/s at batch size 1, measured in
the same process.  ``--with-resize`` also times the crop resizing from a frame (``ReidExtractor.embed``).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mifkit.io.atomic import atomic_write_text  # noqa: E402
from mifkit.reid.extract import ReidExtractor  # noqa: E402


def synthetic_frame(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A 1080p frame with smooth random texture and person-shaped boxes (no data files needed)."""
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, size=(68, 120, 3), dtype=np.uint8)
    import cv2
    frame = cv2.resize(small, (1920, 1080), interpolation=cv2.INTER_CUBIC)
    h = rng.uniform(60, 400, size=256)
    w = h * rng.uniform(0.35, 0.5, size=256)
    x = rng.uniform(0, 1920 - w)
    y = rng.uniform(0, 1080 - h)
    return frame, np.stack([x, y, x + w, y + h], axis=1)


def bench(ex: ReidExtractor, crops: np.ndarray, repeats: int, sync) -> float:
    ex.embed_resized(crops[: ex.batch_size])  # warm-up
    sync()
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        ex.embed_resized(crops)
        sync()
        best = min(best, time.perf_counter() - t)
    return len(crops) / best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", default="osnet,mifnet")
    ap.add_argument("--batch-sizes", default="1,2,4,8,16,26,32,64")
    ap.add_argument("--crops", type=int, default=128, help="crops per timed run (a multiple of 64 is fair)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--mifnet-weights", default=None, help="paper-model checkpoint (default: the packaged one)")
    ap.add_argument("--with-resize", action="store_true", help="also time embed() on a frame, crops included")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        print("CUDA is not available on this machine", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    sync = torch.cuda.synchronize if args.device.startswith("cuda") else (lambda: None)
    sizes = [int(s) for s in args.batch_sizes.split(",")]
    frame, boxes = synthetic_frame()
    boxes = boxes[: args.crops]
    results = []
    for name in args.models.split(","):
        weights = args.mifnet_weights if name == "mifnet" else None
        base = ReidExtractor(name, weights, device=args.device, batch_size=1)
        from mifkit.reid.data import crop_box
        crops = base.resize([crop_box(frame, *b) for b in boxes])
        rows = []
        for bs in sizes:
            ex = ReidExtractor(name, weights, device=args.device, batch_size=bs)
            cps = bench(ex, crops, args.repeats, sync)
            row = {"model": name, "batch": bs, "crops_per_s": cps, "ms_per_batch": 1000 * bs / cps}
            if args.with_resize:
                ex.embed(frame, boxes[:bs])
                t = time.perf_counter()
                for _ in range(args.repeats):
                    ex.embed(frame, boxes)
                sync()
                row["embed_crops_per_s"] = len(boxes) * args.repeats / (time.perf_counter() - t)
            rows.append(row)
        one = rows[0]["crops_per_s"] if rows and rows[0]["batch"] == 1 else None
        for r in rows:
            r["ratio_vs_1"] = r["crops_per_s"] / one if one else None
        results += rows
    dev = args.device if args.device == "cpu" else torch.cuda.get_device_name(0)
    print(f"device: {dev} ({platform.processor() or platform.machine()}), torch {torch.__version__}, "
          f"threads {torch.get_num_threads()}, {len(boxes)} crops per run, best of {args.repeats}")
    head = f"| {'model':6} | {'batch':>5} | {'crops/s':>8} | {'ms/batch':>8} | {'x batch 1':>9} |"
    if args.with_resize:
        head += f" {'embed() crops/s':>15} |"
    print(head)
    print("|" + "|".join("-" * (len(c)) for c in head.split("|")[1:-1]) + "|")
    for r in results:
        line = (f"| {r['model']:6} | {r['batch']:5d} | {r['crops_per_s']:8.1f} | {r['ms_per_batch']:8.2f} | "
                f"{(r['ratio_vs_1'] or float('nan')):9.2f} |")
        if args.with_resize:
            line += f" {r['embed_crops_per_s']:15.1f} |"
        print(line)
    if args.json:
        atomic_write_text(args.json, json.dumps({"device": dev, "threads": args.threads, "rows": results},
                                                indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
