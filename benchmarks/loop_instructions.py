"""Run the `Tracker` loop (through `mifkit run`'s `track_sequence`) or the frozen v0 loop on three MOT17
sequences, `--passes` times, for an instruction count under valgrind (no timing here):

    PYTHONHASHSEED=0 valgrind --tool=cachegrind --cache-sim=no --cachegrind-out-file=/dev/null \\
        python benchmarks/loop_instructions.py --loop tracker --passes 1     # then --passes 3, and --loop v0

(I refs of 3 passes - I refs of 1 pass) / 2 is one pass: start-up cancels out. Both loops read and
set up the same sequences each pass (v0 also thresholds its table once), so the difference of the two
loops per frame is what the `Tracker` executes beyond the v0 loop, whatever the machine's load.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
SEQUENCES = ("MOT17-02-DPM", "MOT17-09-FRCNN", "MOT17-10-SDP")  # 600 + 525 + 654 frames, the three scales


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(REPO.parent / "shared" / "data" / "MOT17" / "train"))
    ap.add_argument("--camera-motion", default=str(REPO.parent / "shared" / "data" / "gmc" / "MOTChallenge"))
    ap.add_argument("--pipeline", default=str(REPO / "pipelines" / "mi.yaml"))
    ap.add_argument("--loop", choices=("tracker", "v0"), required=True)
    ap.add_argument("--passes", type=int, default=1)
    args = ap.parse_args(argv)

    from runner_loop_v0 import legacy_track

    from mifkit.config import resolve_pipeline
    from mifkit.plugins import build_registry
    from mifkit.runner import RunOptions, track_sequence

    registry = build_registry()
    options = RunOptions(camera_motion_dir=Path(args.camera_motion), progress=False)
    pipeline = resolve_pipeline(args.pipeline, registry)
    for _ in range(args.passes):
        for name in SEQUENCES:
            seq_dir = Path(args.data) / name
            if args.loop == "tracker":
                track_sequence(seq_dir, pipeline, registry, options)
            else:
                legacy_track(seq_dir, pipeline, registry, options)
    return 0


if __name__ == "__main__":
    sys.exit(main())
