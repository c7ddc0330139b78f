"""Crops per second of the refine head at batch 1 and 26 (and any --batch-sizes).

    python benchmarks/refine_speed.py                          # shipped head, CPU, 1 torch thread
    python benchmarks/refine_speed.py --threads 2 --json out.json

Two figures per batch size, best of --repeats after a warm-up: `forward` is the network alone on
crops already cut, `refine` is what the tracker pays per frame (HeadRunner.refine: context crops cut
from a 1080p frame, normalisation, forward, box decoding). Batch 1 is one track per frame; 26 the
paper's fixed batch size (and about the number of tracks in a busy MOT17 frame).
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
from mifkit.refine.checkpoint import load_head  # noqa: E402
from mifkit.refine.head import HeadRunner, crop_context  # noqa: E402
from mifkit.reid.data import to_model_input  # noqa: E402


def frame_and_boxes(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A 1080p frame of smooth random texture and `n` person-shaped boxes (no data files needed)."""
    import cv2

    rng = np.random.default_rng(seed)
    frame = cv2.resize(rng.integers(0, 256, size=(68, 120, 3), dtype=np.uint8), (1920, 1080),
                       interpolation=cv2.INTER_CUBIC)
    h = rng.uniform(60, 400, size=n)
    w = h * rng.uniform(0.35, 0.5, size=n)
    x, y = rng.uniform(0, 1920 - w), rng.uniform(0, 1080 - h)
    return frame, np.stack([x, y, x + w, y + h], axis=1)


def best_rate(fn, crops: int, repeats: int) -> float:
    fn()
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return crops / best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=None, help="refine head checkpoint (default: the shipped one)")
    ap.add_argument("--batch-sizes", default="1,26")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--crops", type=int, default=104, help="crops per timed run (a multiple of the batch sizes)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    model, _ = load_head(args.checkpoint)
    frame, boxes = frame_and_boxes(args.crops)
    rows = []
    print(f"{'batch':>5} {'forward crops/s':>16} {'refine crops/s':>15}")
    for bs in (int(v) for v in args.batch_sizes.split(",")):
        runner = HeadRunner(model, batch_size=bs)
        tensors = [to_model_input(crop_context(frame, boxes[s:s + bs], model.config))
                   for s in range(0, len(boxes), bs)]

        def forward(tensors=tensors) -> None:
            with torch.inference_mode():
                for x in tensors:
                    model(x)

        def per_frame(runner=runner, bs=bs) -> None:  # one refine call per `bs` tracks, as the tracker makes
            for s in range(0, len(boxes), bs):
                runner.refine(frame, boxes[s:s + bs])

        fwd, ref = best_rate(forward, len(boxes), args.repeats), best_rate(per_frame, len(boxes), args.repeats)
        rows.append({"batch_size": bs, "forward_crops_per_s": round(fwd, 1), "refine_crops_per_s": round(ref, 1)})
        print(f"{bs:>5} {fwd:>16.1f} {ref:>15.1f}")
    if args.json is not None:
        atomic_write_text(args.json, json.dumps({"threads": args.threads, "machine": platform.processor() or
                                                 platform.machine(), "torch": torch.__version__, "rows": rows},
                                                indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
