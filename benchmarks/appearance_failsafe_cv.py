"""Leave-one-sequence-out choice of mift's appearance-trust setting (docs/results.md, "Appearance that
fails safe (issue 11)").

    python benchmarks/appearance_failsafe_cv.py --data DIR --out runs/failsafe_cv [--camera-motion CM]

DIR holds image sequences with gt. Runs mift_mi.yaml (the reference), mift.yaml as shipped and
mift.yaml with each cell of GRID below, evaluates each, and for every sequence picks the cell that
is best on the other sequences and reports its figure on the held-out one.

The goal per sequence: no more identity switches than mift_mi and at least its IDF1. A cell's score
on a set of sequences is (how many meet the goal, mean IDF1 gain over mift_mi); the best score wins,
ties go to the shipped setting, then to the first cell in grid order.

ReID features depend only on the frame and the (already filtered) detection boxes, which no cell
changes, so each crop is embedded once (`benchmarks/embedding_table.py`, keyed by sequence, frame
and box). The first run fills the table, so it is a plain `mifkit run`; the others read the same
features.
Writes OUT/<cell>/<sequence>.txt, OUT/<cell>.json (the evaluation) and OUT/cv.json.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from embedding_table import install_embedding_table

from mifkit.config import resolve_pipeline
from mifkit.evaluation import evaluate, write_json
from mifkit.io.atomic import atomic_write_text
from mifkit.io.mot import find_sequences, write_results
from mifkit.io.paths import safe_output_path
from mifkit.plugins import build_registry
from mifkit.runner import RunOptions, track_sequence

ROOT = Path(__file__).resolve().parents[1]

# association.params of each cell ("g_" cells also set Eq. 13's miss_rate to 1: appearance only gates)
GRID: dict[str, dict[str, float]] = {
    "zero": {"trust_min_height": 100000},  # no trust anywhere: mift_mi's tracks
    **{f"h{h}": {"trust_min_height": h} for h in (60, 100, 150)},
    **{f"v{v}": {"trust_min_visibility": v} for v in (0.3, 0.5, 0.7)},
    **{f"m{m}": {"trust_full_margin": m} for m in (0.05, 0.1, 0.2, 0.3, 0.5)},
    **{f"s{s}": {"trust_max_spread": s} for s in (0.2, 0.3, 0.45)},
    **{f"h{h}_m{m}": {"trust_min_height": h, "trust_full_margin": m}
       for h, m in ((60, 0.2), (80, 0.2), (80, 0.3), (100, 0.1), (100, 0.2), (100, 0.3), (100, 0.5),
                    (120, 0.2), (150, 0.2), (200, 0.2), (150, 0.3))},
    "h100_v0.5": {"trust_min_height": 100, "trust_min_visibility": 0.5},
    "m0.2_s0.3": {"trust_full_margin": 0.2, "trust_max_spread": 0.3},
    "h80_m0.3_s0.3": {"trust_min_height": 80, "trust_full_margin": 0.3, "trust_max_spread": 0.3},
    **{f"mm{m}": {"trust_motion_margin": m} for m in (0.2, 0.4)},
    **{f"mm{m}_m0.2": {"trust_motion_margin": m, "trust_full_margin": 0.2} for m in (0.1, 0.2, 0.4)},
    "mm0.2_h80_m0.2": {"trust_motion_margin": 0.2, "trust_min_height": 80, "trust_full_margin": 0.2},
    # Eq. 13's own miss_rate, and trust with appearance only as a gate
    **{f"mr{r}": {"miss_rate": r} for r in (0.95, 0.98, 1.0)},
    "mr0.98_h80": {"miss_rate": 0.98, "trust_min_height": 80},
    **{f"g_h{h}": {"miss_rate": 1.0, "trust_min_height": h} for h in (60, 80, 100, 120, 150)},
    **{f"g_v{v}": {"miss_rate": 1.0, "trust_min_visibility": v} for v in (0.3, 0.5, 0.7)},
    "g_s0.3": {"miss_rate": 1.0, "trust_max_spread": 0.3},
    "g_h100_s0.3": {"miss_rate": 1.0, "trust_min_height": 100, "trust_max_spread": 0.3},
    **{f"g_mm{m}": {"miss_rate": 1.0, "trust_motion_margin": m} for m in (0.2, 0.4)},
}


def goal_score(run: dict, ref: dict, seqs: list[str]) -> tuple[int, float]:
    if not seqs:
        return 0, 0.0
    met = sum(run[s]["IDSW"] <= ref[s]["IDSW"] and run[s]["IDF1"] >= ref[s]["IDF1"] for s in seqs)
    return met, float(np.mean([run[s]["IDF1"] - ref[s]["IDF1"] for s in seqs]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--camera-motion", type=Path, default=None, help="camera-motion cache folder (as mifkit run)")
    ap.add_argument("--cells", default=None, help="comma-separated subset of the grid (default: all)")
    args = ap.parse_args()
    grid = GRID if args.cells is None else {n: GRID[n] for n in args.cells.split(",")}
    install_embedding_table()
    registry = build_registry()
    seq_dirs = find_sequences(args.data)
    options = RunOptions(camera_motion_dir=args.camera_motion, progress=False)

    def run_cell(name: str, pipeline: str, params: dict) -> dict:
        overrides = [f"association.params.{k}={v}" for k, v in params.items()]
        pipe = resolve_pipeline(str(ROOT / "pipelines" / pipeline), registry, overrides)
        out = args.out / name
        for d in seq_dirs:
            r = track_sequence(d, pipe, registry, options)
            write_results(safe_output_path(out, r.name, ".txt"), r.rows)
        res = evaluate(out, args.data)
        write_json(res, args.out / f"{name}.json")
        print(f"{name}: COMBINED IDSW {res['COMBINED']['IDSW']} IDF1 {res['COMBINED']['IDF1']:.2f}", flush=True)
        return res

    ref = run_cell("mift_mi", "mift_mi.yaml", {})
    runs = {"shipped": run_cell("shipped", "mift.yaml", {})}
    for name, params in grid.items():
        runs[name] = run_cell(name, "mift.yaml", params)
    seqs = [s for s in ref if s != "COMBINED"]
    order = list(runs)

    def best(train: list[str]) -> str:
        return max(order, key=lambda n: (goal_score(runs[n], ref, train), n == "shipped", -order.index(n)))

    report = {"chosen_on_all": best(seqs), "held_out": {}}
    for s in seqs:
        cell = best([x for x in seqs if x != s])
        report["held_out"][s] = {"cell": cell, **{k: runs[cell][s][k] for k in ("IDSW", "IDF1", "HOTA", "MOTA")}}
        print(f"{s}: chosen on the others {cell}: IDSW {runs[cell][s]['IDSW']} (mift_mi {ref[s]['IDSW']}), "
              f"IDF1 {runs[cell][s]['IDF1']:.2f} ({ref[s]['IDF1']:.2f})")
    print("chosen on all sequences:", report["chosen_on_all"])
    atomic_write_text(args.out / "cv.json", json.dumps(report, indent=2, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
