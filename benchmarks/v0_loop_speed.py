"""Frames/s of the frozen pre-Tracker loop (`runner_loop_v0.py`) over whatever mifkit is imported:
run it under two trees' PYTHONPATH, one after the other, to compare their stages' speed on the same
loop code (issue 13's "loop speed within 3 %" check). The rows' sha256 shows both did the same work.

    PYTHONPATH=TREE:TREE/plugins:benchmarks python benchmarks/v0_loop_speed.py \
        --pipeline PIPELINE.yaml --data ../shared/data/MOT17/train \
        --camera-motion ../shared/data/gmc/MOTChallenge --repeats 3

For an older tree whose entry points differ from the installed ones, set MIFKIT_PLUGINS to its
built-in plugin names. Pass a pipeline both trees accept (e.g. mi.yaml without keys added since).
"""

from __future__ import annotations

import argparse
import hashlib
import statistics
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pipeline", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--camera-motion", required=True)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    from runner_loop_v0 import legacy_track

    from mifkit.config import resolve_pipeline
    from mifkit.io.mot import find_sequences
    from mifkit.plugins import build_registry
    from mifkit.runner import RunOptions

    registry = build_registry()
    pipeline = resolve_pipeline(args.pipeline, registry)
    seqs = find_sequences(Path(args.data))
    options = RunOptions(camera_motion_dir=Path(args.camera_motion), progress=False)
    fps = []
    digest = hashlib.sha256()
    for repeat in range(max(1, args.repeats)):
        frames, seconds = 0, 0.0
        for seq_dir in seqs:
            n, loop, rows = legacy_track(seq_dir, pipeline, registry, options)
            frames += n
            seconds += loop
            if repeat == 0:
                digest.update(rows.tobytes())
        fps.append(frames / seconds)
    print(f"{max(fps):.0f} frames/s (best of {len(fps)}; median {statistics.median(fps):.0f}) over {frames} "
          f"frames; rows sha256 {digest.hexdigest()[:16]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
