"""The full MIFT pipeline's frame loop on real frames, a baseline and the shipped settings in one process.

    python benchmarks/reid_speed.py --data ../shared/data/frames/ADL-Rundle-6 --frames 150 --repeats 3
    python benchmarks/reid_speed.py --data DIR --config "torch=reid.params.backend=torch" --config "ort="

Each configuration is a set of `--set` overrides on `pipelines/mift.yaml` (default: ``before`` = the torch backend
embedding every detection, the tree before issue 13's ReID work; ``after`` = mift.yaml as shipped). For every
repeat the configurations run one after another over the first ``--frames`` frames of each sequence (images
decoded with the runner's prefetching `ImageLoader`, ECC from the images, nothing written): that alternation and
the ratio to the first configuration are what a shared machine's load moves least. Per configuration the script
prints the best and median loop wall time, the process CPU time of the loop (both cores: the decoding thread
and onnxruntime's pool are counted), the main thread's own CPU time, the frames/s bound they give for an idle
2-core machine (wall >= main-thread CPU and >= process CPU / 2; an upper bound, not a measurement), per-stage
ms/frame of the best repeat, crops computed and the start-up (the first pass's tracker construction: model
loading, the onnxruntime export; later passes reuse the model).
The load average is printed before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from functools import partial
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mifkit.io.atomic import atomic_write_text  # noqa: E402
from mifkit.io.mot import ImageLoader, find_sequences, read_detections, read_seqinfo  # noqa: E402
from mifkit.tracker import TIMED, Tracker  # noqa: E402

DEFAULT_CONFIGS = (
    "before=reid.params.backend=torch,association.params.embed_margin=null",
    "after=",
)


def parse_config(text: str) -> tuple[str, list[str]]:
    name, _, sets = text.partition("=")
    return name, [s for s in sets.split(",") if s]


def run_once(seq_dir: Path, overrides: list[str], frames: int) -> dict:
    """One pass over the first `frames` frames: wall and CPU seconds of the loop, stage seconds, crops."""
    import numpy as np

    seq = read_seqinfo(seq_dir)
    table = read_detections(seq_dir / "det" / "det.txt", seq)
    n = min(frames, seq.length) if frames else seq.length
    t0 = time.perf_counter()
    tracker = Tracker(ROOT / "pipelines" / "mift.yaml", frame_size=(seq.width, seq.height), fps=seq.frame_rate,
                      overrides=overrides, name=seq.name, image_dir=seq.image_dir)
    build = time.perf_counter() - t0
    loader = ImageLoader(seq)
    bounds = np.searchsorted(table.frames, np.arange(1, n + 2), side="left").tolist()
    wall0, cpu0, main0 = time.perf_counter(), time.process_time(), time.thread_time()
    for f in range(1, n + 1):
        lo, hi = bounds[f - 1], bounds[f]
        tracker.update(table.boxes[lo:hi], table.scores[lo:hi], image=partial(loader, f))
    wall, cpu, main = time.perf_counter() - wall0, time.process_time() - cpu0, time.thread_time() - main0
    loader.close()
    stats = tracker.stats()
    return {"frames": n, "wall": wall, "cpu": cpu, "main": main, "build": build,
            "stages": dict(tracker.timings.stage_seconds),
            "computed": stats.get("reid.crops_computed", 0), "skipped": stats.get("reid.crops_skipped", 0)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="a sequence folder with img1/, or a folder of them")
    ap.add_argument("--frames", type=int, default=0, help="first frames of each sequence (0: all)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--config", action="append", default=None,
                    help="NAME=KEY=VALUE,KEY=VALUE (overrides of mift.yaml); repeat; the first is the baseline")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    configs = [parse_config(c) for c in (args.config or DEFAULT_CONFIGS)]
    seqs = find_sequences(args.data)
    load_before = os.getloadavg()
    runs: dict[str, list[dict]] = {name: [] for name, _ in configs}
    for _ in range(args.repeats):
        for name, sets in configs:
            parts = [run_once(s, sets, args.frames) for s in seqs]
            keys = ("frames", "wall", "cpu", "main", "build", "computed", "skipped")
            total = {k: sum(p[k] for p in parts) for k in keys}
            total["stages"] = {k: sum(p["stages"][k] for p in parts) for k in TIMED}
            runs[name].append(total)
    load_after = os.getloadavg()
    print(f"{len(seqs)} sequence(s), {runs[configs[0][0]][0]['frames']} frames per pass, {args.repeats} repeats; "
          f"load average {load_before[0]:.1f} before, {load_after[0]:.1f} after; {os.cpu_count()} CPUs")
    base_wall = min(r["wall"] for r in runs[configs[0][0]])
    base_cpu = min(r["cpu"] for r in runs[configs[0][0]])
    head = ("| config | frames/s (best) | median | ms/frame wall | ms/frame CPU | main thread CPU | "
            "quiet 2-core bound frames/s | "
            "x baseline (wall) | x baseline (CPU) | crops computed / skipped | start-up s | "
            + " | ".join(TIMED) + " |")
    print(head)
    print("|" + "|".join("---" for _ in head.split("|")[1:-1]) + "|")
    summary = []
    for name, sets in configs:
        rs = runs[name]
        best = min(rs, key=lambda r: r["wall"])
        n = best["frames"]
        cpu = min(r["cpu"] for r in rs)
        main = min(r["main"] for r in rs)
        row = {"config": name, "overrides": sets, "frames": n,
               "fps_best": n / best["wall"], "fps_median": n / statistics.median(r["wall"] for r in rs),
               "ms_wall": 1e3 * best["wall"] / n, "ms_cpu": 1e3 * cpu / n, "ms_main": 1e3 * main / n,
               # wall time cannot beat the main thread's own CPU time nor half the process's on 2 cores
               "fps_bound": n / max(main, cpu / 2),
               "speedup_wall": base_wall / best["wall"], "speedup_cpu": base_cpu / cpu,
               "computed": best["computed"], "skipped": best["skipped"],
               "startup": rs[0]["build"],  # the first pass builds the model (later ones reuse it)
               "stages_ms": {k: 1e3 * v / n for k, v in best["stages"].items()}}
        summary.append(row)
        print(f"| {name} | {row['fps_best']:.1f} | {row['fps_median']:.1f} | {row['ms_wall']:.1f} | "
              f"{row['ms_cpu']:.1f} | {row['ms_main']:.1f} | {row['fps_bound']:.1f} | "
              f"{row['speedup_wall']:.2f} | {row['speedup_cpu']:.2f} | "
              f"{row['computed']} / {row['skipped']} | {row['startup']:.1f} | "
              + " | ".join(f"{row['stages_ms'][k]:.1f}" for k in TIMED) + " |")
    if args.json:
        atomic_write_text(args.json, json.dumps({"load_before": load_before, "load_after": load_after,
                                                 "rows": summary}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
