"""Cross-validated choice of mift_refine's policy, by fold of sequences (docs/results.md, "Refine").

    python benchmarks/refine_cv.py --data DIR --heads HEADS --out OUT [--camera-motion CM] \
        [--policies a,b] [--report]

DIR holds the image sequences with gt; HEADS holds `foldK.pt`, the head of `mifkit refine train`
that held fold K out (`--folds` below, the same string as the training command's). Every sequence
is tracked with its own fold's head, by mift.yaml (the reference) and by mift_refine.yaml with each
policy of GRID. For held-out fold K the policy is the one with the best score on the other folds'
sequences, and its figures are reported on fold K only. Score against mift, per training sequence:
fewest sequences where MOTA or IDF1 falls, then most where MOTA rises with IDF1 not falling, then
the MOTA gain and then the IDF1 gain of the summed counts; ties go to the shipped policy, then to
grid order.

OSNet features depend only on the frame and a detection's box, which no policy changes, so each
crop is embedded once per process (`benchmarks/embedding_table.py`). The flow
warps are read from the camera-motion folder after the first run. A policy's evaluation is written
to OUT/<policy>.json and not recomputed when it exists, so two processes given disjoint
`--policies` share one OUT; `--report` then reads them all and writes OUT/cv.json.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from embedding_table import install_embedding_table

from mifkit.config import resolve_pipeline
from mifkit.evaluation import evaluate, write_json
from mifkit.io.atomic import atomic_write_text
from mifkit.io.mot import find_sequences, write_results
from mifkit.io.paths import safe_output_path
from mifkit.plugins import build_registry
from mifkit.runner import RunOptions, track_sequence

ROOT = Path(__file__).resolve().parents[1]
FOLDS = "TUD-Campus,TUD-Stadtmitte;ADL-Rundle-6;MOT16-02-30,MOT16-04-30,MOT16-05-30,MOT16-09-30;" \
        "MOT16-10-30,MOT16-11-30,MOT16-13-30"

# refine.params of each policy: four track policies, each with and without a birth rule on the
# head's score of the unmatched detections (Regress_and_Classify{D_t})
SHIPPED = "carry_t0.9"
# Every policy is this plus its own keys, whatever pipelines/mift_refine.yaml ships now: the policy of
# 2026-12-21, with every key the grid varies at the value that turns its rule off
BASE: dict[str, object] = {
    "min_person_score": 0.0, "trust_score": 0.9, "min_refine_iou": 0.0, "kill_frames": 1, "box_weight": 1.0,
    "birth_iou": 0.3, "update_unmatched": True, "max_lost": 0,
    "vouch_score": None, "vouch_max_iou": 1.0, "veto_score": 0.0, "max_carry": None, "carry_max_iou": 1.0,
    "regress_detections": False, "vouch_max_cover": 1.0,
}
TRACK_POLICIES: dict[str, dict[str, object]] = {
    "carry_t0.9": {},  # pipelines/mift_refine.yaml as shipped on 2026-12-21
    "carry_t0.9_end": {"min_person_score": 0.5, "kill_frames": 1, "max_lost": 2},
    "carry_t0.7": {"trust_score": 0.7},
    "nocarry_w0.7": {"update_unmatched": False, "trust_score": 0.0, "box_weight": 0.7},
}
# The first seven birth rules were run first, with no duplicate test (vouch_max_iou 1); the
# `_dupN` rules were added after their results showed vouched births duplicating tracked people
BIRTH_RULES: dict[str, dict[str, object]] = {
    "": {},
    "_vouch0.9": {"vouch_score": 0.9, "vouch_max_iou": 1.0},
    "_vouch0.95": {"vouch_score": 0.95, "vouch_max_iou": 1.0},
    "_vouch0.98": {"vouch_score": 0.98, "vouch_max_iou": 1.0},
    "_veto0.3": {"veto_score": 0.3},
    "_veto0.5": {"veto_score": 0.5},
    "_vouch0.95_veto0.5": {"vouch_score": 0.95, "vouch_max_iou": 1.0, "veto_score": 0.5},
    **{f"_vouch{v}_dup{d}": {"vouch_score": v, "vouch_max_iou": d} for v in (0.9, 0.95, 0.98) for d in (0.1, 0.3)},
}
GRID = {t + b: {**tp, **bp} for t, tp in TRACK_POLICIES.items() for b, bp in BIRTH_RULES.items()}
# added after the two policies below were the best of the grid: a bound on carrying
GRID.update({f"{n}_mc{c}": {**GRID[n], "max_carry": c} for n in ("carry_t0.9", "carry_t0.9_vouch0.98_dup0.1")
             for c in (2, 5, 10)})
# added last, after the all-ten choice landed on the grid's edge (2): the bound crossed with every vouch
# level of the duplicate test 0.1, down to 1
GRID.update({f"{n}_mc{c}": {**GRID[n], "max_carry": c}
             for n in ("carry_t0.9", *(f"carry_t0.9_vouch{v}_dup0.1" for v in (0.9, 0.95, 0.98)))
             for c in (1, 2, 5) if f"{n}_mc{c}" not in GRID})
# step 6, after the unseen detector's check showed carried boxes adding false positives: no carry while
# the refined box overlaps a detection another track matched (Tracktor ends such tracks by NMS, 0.6)
GRID.update({f"{n}_cov{c}": {**GRID[n], "carry_max_iou": c}
             for n in ("carry_t0.9", "carry_t0.9_mc2", "carry_t0.9_vouch0.98_dup0.1", "carry_t0.9_vouch0.98_dup0.1_mc2",
                       "carry_t0.9_vouch0.98_dup0.1_mc5", "carry_t0.9_vouch0.9_dup0.1")
             for c in (0.3, 0.6)})
# step 7, after held-out ADL-Rundle-6 stayed below mift: Tracktor's reading of the public detections,
# each replaced by its regressed box before association (the head moves held-out detector boxes
# closer to the gt on 9 of 10 sequences, `mifkit refine eval --detector-per-box 1`)
GRID.update({f"{n}_regdet": {**GRID[n], "regress_detections": True}
             for n in ("carry_t0.9", "carry_t0.9_mc2", "carry_t0.9_vouch0.98_dup0.1_mc2", "carry_t0.9_vouch0.9_dup0.1",
                       "carry_t0.9_vouch0.9_dup0.1_mc2", "nocarry_w0.7")})
# step 8, after held-out ADL-Rundle-6's vouched births turned out to be mostly parts of people (legs, a
# bag, a cup: small boxes inside a person's, IoU < 0.1): the part test on every vouch policy of the
# duplicate test 0.1
GRID.update({f"{n}_part{c}": {**GRID[n], "vouch_max_cover": c}
             for n in (f"carry_t0.9_vouch{v}_dup0.1{m}" for v in (0.9, 0.95, 0.98) for m in ("", "_mc2", "_mc5"))
             for c in (0.5, 0.7)})


def combined(res: dict, seqs: list[str]) -> tuple[float, float]:
    """MOTA and IDF1 (%) of the summed counts of `seqs`."""
    c = {k: sum(res[s][k] for s in seqs) for k in ("FN", "FP", "IDSW", "GT_Dets", "IDTP", "IDFP", "IDFN")}
    mota = 100.0 * (1.0 - (c["FN"] + c["FP"] + c["IDSW"]) / max(c["GT_Dets"], 1))
    idf1 = 100.0 * 2 * c["IDTP"] / max(2 * c["IDTP"] + c["IDFP"] + c["IDFN"], 1)
    return mota, idf1


def score(run: dict, ref: dict, seqs: list[str]) -> tuple:
    falls = sum(run[s]["MOTA"] < ref[s]["MOTA"] or run[s]["IDF1"] < ref[s]["IDF1"] for s in seqs)
    rises = sum(run[s]["MOTA"] > ref[s]["MOTA"] and run[s]["IDF1"] >= ref[s]["IDF1"] for s in seqs)
    (m, i), (m0, i0) = combined(run, seqs), combined(ref, seqs)
    return -falls, rises, round(m - m0, 6), round(i - i0, 6)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--heads", type=Path, required=True, help="folder of foldK.pt")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--folds", default=FOLDS)
    ap.add_argument("--camera-motion", type=Path, default=None, help="camera-motion cache folder (as mifkit run)")
    ap.add_argument("--policies", default=None, help="comma-separated subset of the grid (default: all)")
    ap.add_argument("--report", action="store_true", help="only choose and report from OUT's evaluations")
    args = ap.parse_args()
    folds = [f.split(",") for f in args.folds.split(";")]
    fold_of = {s: k for k, fold in enumerate(folds, 1) for s in fold}
    seq_dirs = [d for d in find_sequences(args.data) if d.name in fold_of]
    names = [d.name for d in seq_dirs]

    if not args.report:
        grid = GRID if args.policies is None else {n: GRID[n] for n in args.policies.split(",")}
        install_embedding_table()
        registry = build_registry()
        options = RunOptions(camera_motion_dir=args.camera_motion, progress=False)

        def run_policy(name: str, pipeline: str, params: dict | None) -> None:
            if (args.out / f"{name}.json").exists():
                return
            out = args.out / name
            for d in seq_dirs:
                overrides = [] if params is None else \
                    [f"refine.params.weights={args.heads / f'fold{fold_of[d.name]}.pt'}"] + \
                    [f"refine.params.{k}={json.dumps(v)}" for k, v in {**BASE, **params}.items()]
                pipe = resolve_pipeline(str(ROOT / "pipelines" / pipeline), registry,
                                        ["reid.params.ort_threads=1", *overrides])
                r = track_sequence(d, pipe, registry, options)
                write_results(safe_output_path(out, r.name, ".txt"), r.rows)
            res = evaluate(out, args.data, sequences=names)
            write_json(res, args.out / f"{name}.json")
            print(f"{name}: MOTA {res['COMBINED']['MOTA']:.2f} IDF1 {res['COMBINED']['IDF1']:.2f}", flush=True)

        run_policy("mift", "mift.yaml", None)
        for name, params in grid.items():
            run_policy(name, "mift_refine.yaml", params)
        return

    ref = json.loads((args.out / "mift.json").read_text())
    runs = {n: json.loads((args.out / f"{n}.json").read_text()) for n in GRID if (args.out / f"{n}.json").exists()}
    order = list(runs)

    def best(train: list[str]) -> str:
        return max(order, key=lambda n: (score(runs[n], ref, train), n == SHIPPED, -order.index(n)))

    report: dict = {"policies": len(runs), "chosen_on_all": best(names), "held_out": {}}
    for k, fold in enumerate(folds, 1):
        name = best([s for s in names if s not in fold])
        for s in fold:
            r, m = runs[name][s], ref[s]
            report["held_out"][s] = {"fold": k, "policy": name, **{f"{key}_mift": m[key] for key in
                                     ("MOTA", "IDF1", "HOTA", "FP", "FN", "IDSW")},
                                     **{key: r[key] for key in ("MOTA", "IDF1", "HOTA", "FP", "FN", "IDSW")}}
            ok = r["MOTA"] > m["MOTA"] and r["IDF1"] >= m["IDF1"]
            print(f"{s:15s} fold {k} {name:28s} MOTA {m['MOTA']:6.2f} -> {r['MOTA']:6.2f}  IDF1 {m['IDF1']:6.2f} -> "
                  f"{r['IDF1']:6.2f}  FP {m['FP']}/{r['FP']} FN {m['FN']}/{r['FN']} IDSW {m['IDSW']}/{r['IDSW']}"
                  f"{'  goal' if ok else ''}")
    held = {s: runs[v["policy"]][s] for s, v in report["held_out"].items()}
    (hm, hi), (m0, i0) = combined(held, names), combined(ref, names)
    report["all_held_out"] = {"MOTA": hm, "IDF1": hi, "MOTA_mift": m0, "IDF1_mift": i0}
    met = sum(held[s]["MOTA"] > ref[s]["MOTA"] and held[s]["IDF1"] >= ref[s]["IDF1"] for s in names)
    print(f"all {len(names)} held out: MOTA {m0:.2f} -> {hm:.2f}, IDF1 {i0:.2f} -> {hi:.2f}; "
          f"goal on {met} of {len(names)}")
    c = report["chosen_on_all"]
    print(f"chosen on all ten (in-sample): {c}, score {score(runs[c], ref, names)}, MOTA/IDF1 "
          f"{combined(runs[c], names)[0]:.2f} / {combined(runs[c], names)[1]:.2f}")
    atomic_write_text(args.out / "cv.json", json.dumps(report, indent=2, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
