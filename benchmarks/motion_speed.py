"""Frames/s of the update loop of a pipeline against a baseline, measured in the same process.

    python benchmarks/motion_speed.py --data /work/shared/data/MOT17/train \
        --camera-motion /work/shared/data/gmc/MOTChallenge [--pipeline pipelines/mi.yaml] \
        [--baseline pipelines/sort.yaml] [--repeats 3]

The loop time is the runner's `loop_seconds` (the frame loop only: no file reading or writing).
Pipeline and baseline are run alternately `repeats` times over every sequence; the best repeat of
each is reported (the least disturbed by other processes on a shared machine), with the median too.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def measure(pipeline, registry, seq_dirs, options) -> tuple[int, float]:
    from mifkit.runner import track_sequence

    frames = 0
    seconds = 0.0
    for seq_dir in seq_dirs:
        r = track_sequence(seq_dir, pipeline, registry, options)
        frames += r.frames
        seconds += r.loop_seconds
    return frames, seconds


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="folder of MOTChallenge sequences")
    ap.add_argument("--camera-motion", default="/work/shared/data/gmc/MOTChallenge",
                    help="folder of GMC-<seq>.txt files (for camera-aware pipelines)")
    ap.add_argument("--pipeline", default=str(REPO / "pipelines" / "mi.yaml"))
    ap.add_argument("--baseline", default=str(REPO / "pipelines" / "sort.yaml"))
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)

    from mifkit.config import resolve_pipeline
    from mifkit.io.mot import find_sequences
    from mifkit.plugins import build_registry
    from mifkit.runner import RunOptions

    registry = build_registry()
    cm = Path(args.camera_motion) if args.camera_motion and Path(args.camera_motion).is_dir() else None
    options = RunOptions(camera_motion_dir=cm, progress=False)
    seq_dirs = find_sequences(Path(args.data))
    named = {"pipeline": resolve_pipeline(args.pipeline, registry),
             "baseline": resolve_pipeline(args.baseline, registry)}
    fps: dict[str, list[float]] = {k: [] for k in named}
    frames = 0
    for _ in range(max(1, args.repeats)):
        for key, pipeline in named.items():
            frames, seconds = measure(pipeline, registry, seq_dirs, options)
            fps[key].append(frames / seconds)
    best = {k: max(v) for k, v in fps.items()}
    for key, pipeline in named.items():
        print(f"{key:<9} {pipeline.name:<12} {best[key]:8.0f} frames/s (best of {len(fps[key])}; "
              f"median {statistics.median(fps[key]):.0f}) over {frames} frames")
    print(f"ratio {named['pipeline'].name}/{named['baseline'].name}: {best['pipeline'] / best['baseline']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
