"""End-to-end cost of mift_refine.yaml against mift.yaml on the same sequences, in one process.

    python benchmarks/refine_cost.py --data ../shared/data/frames --sequences TUD-Stadtmitte,MOT16-10-30

Each round runs every sequence with mift, then with mift_refine (the shipped head), as `mifkit run`
does (images decoded, camera motion estimated, ReID computed: nothing cached between runs); rounds
alternate the order so that a machine getting slower or faster weighs on both alike. Prints, per
round and in total, the seconds of each pipeline, the ratio mift_refine / mift, and the refine
stage's own share of mift_refine's frame loop. Issue 14 asks for a ratio of at most 1.25.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mifkit.config import resolve_pipeline  # noqa: E402
from mifkit.io.atomic import atomic_write_text  # noqa: E402
from mifkit.io.mot import find_sequences  # noqa: E402
from mifkit.plugins import build_registry  # noqa: E402
from mifkit.runner import RunOptions, track_sequence  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="a folder of MOT sequences with images")
    ap.add_argument("--sequences", default=None, help="comma-separated names (default: every sequence in --data)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    dirs = find_sequences(args.data)
    if args.sequences:
        wanted = args.sequences.split(",")
        dirs = [d for d in dirs if d.name in wanted]
    registry = build_registry()
    pipes = {name: resolve_pipeline(str(ROOT / "pipelines" / f"{name}.yaml"), registry, ["reid.params.ort_threads=1"])
             for name in ("mift", "mift_refine")}
    options = RunOptions(camera_motion_dir=None, progress=False)
    total = {name: 0.0 for name in pipes}
    refine_s = loop_s = 0.0
    rounds = []
    for r in range(args.rounds):
        order = list(pipes) if r % 2 == 0 else list(pipes)[::-1]
        spent = {}
        for name in order:
            start = time.perf_counter()
            for d in dirs:
                res = track_sequence(d, pipes[name], registry, options)
                if name == "mift_refine":
                    refine_s += res.stage_seconds.get("refine", 0.0)
                    loop_s += res.loop_seconds
            spent[name] = time.perf_counter() - start
            total[name] += spent[name]
        rounds.append(spent)
        print(f"round {r + 1}: mift {spent['mift']:.1f} s, mift_refine {spent['mift_refine']:.1f} s, "
              f"ratio {spent['mift_refine'] / spent['mift']:.3f}", flush=True)
    ratio = total["mift_refine"] / total["mift"]
    print(f"all rounds: mift {total['mift']:.1f} s, mift_refine {total['mift_refine']:.1f} s, ratio {ratio:.3f}; "
          f"the refine stage is {100 * refine_s / max(loop_s, 1e-9):.1f} % of mift_refine's frame loop")
    if args.json:
        atomic_write_text(args.json, json.dumps({"sequences": [d.name for d in dirs], "rounds": rounds,
                                                 "ratio": ratio, "refine_share": refine_s / max(loop_s, 1e-9)},
                                                indent=2) + "\n")


if __name__ == "__main__":
    main()
