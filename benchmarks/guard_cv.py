"""Leave-one-sequence-out choice of the ECC `WarpGuard`'s stillness settings: the per-frame deadband
`still_below`, the windowed stillness test (`still_window` N, `still_window_below` px) and the stillness
test by evidence (`still_gain_below`, the relative correlation gain over the identity); docs/results.md,
"The windowed stillness test chosen by leave-one-sequence-out" (and, for the earlier grid over
`still_below` x `max_iou_drop`, "The guard's two settings chosen by leave-one-sequence-out").

    python benchmarks/guard_cv.py --data DIR --out runs/guard_cv [--pipeline mi] [--mask both|off|on] [--gauss 5 3]
    python benchmarks/guard_cv.py --data DIR --out runs/guard_cv_flow --camera flow [--pipeline mi] [--mask ...]

`--camera flow` runs the same selection for the `flow` camera stage (sparse optical flow + RANSAC; the guard
is the same `WarpGuard`): the grid is the deadband and window cells (no gain cells: the gain is ECC's) and
`--gauss` does not apply.

DIR holds image sequences with gt (MOTChallenge folders). ECC's raw warp does not depend on the guard
(each frame is aligned from the identity; the boxes `mask_detections` masks are this and the previous
frame's filtered detections), nor do the guard's other inputs (the same filtered detections). So for
each ECC setting (mask, blur) ECC runs once per sequence at the shipped guard cell,
recording every guard call, and every grid cell replays the recorded calls through a guard with its
own parameters (no image decoded). The replay of the shipped cell is checked byte for byte against
the recorded real run. For each sequence the cell with the best combined HOTA on the others is
picked (ties: the shipped cell if among them, else the first in grid order) and its figure on the
held-out sequence reported beside no camera motion. A second rule ("goal") picks the same way among
the cells that meet the issue's goal (never more than 0.5 HOTA below no camera motion, better on the
moving clips MOT16-05/10/11/13) on every other sequence. Writes OUT/<pipeline>/<cell>/ and cv.json.

The grid: `still_below` in {0, 0.5, 1, 2} px with the window off, plus `still_below` in {0, 1} x
N in {5, 15} x `still_window_below` in {1.5, 2, 2.5, 3} px, plus `still_below` in {0, 1} x
`still_gain_below` in {0.1, 0.15, 0.2, 0.3} with the window off (28 guard cells), `max_iou_drop` at the
shipped 0.25 throughout (on these sequences it rejected no frame at 0.25 or 0.4), crossed with the ECC
settings that change the raw warp: `mask_detections` (`--mask both|off|on`, default both) and
`gauss_filt_size` (`--gauss`, default 5, the stage's value; e.g. `--gauss 5 3`). Masking and the blur
change ECC's raw warp, so the recording ECC pass runs once per ECC setting, and each guard cell replays
the recording of its own ECC setting (the byte check of the replayed shipped guard cell against the
real run is done for each). The recording pass also computes, for every guard call, the warp's relative
correlation gain over the identity (`EccCameraMotion._gain`, forced on; with `still_gain_below` 0 the guard
ignores it, so the recorded run is still the shipped cell), so the gain cells replay without images too.
A cell is named s<still_below>_w<N>[_b<still_window_below>][_q<still_gain_below>]_m<0|1>[_g<blur>]
(the gain suffix only where the test is on, the blur suffix only where it is not 5). Grid order, for ties:
ECC settings in the order unmasked then masked, blur in the order given, guard cells within each. The
shipped cell is s1.0_w0_m0 (blur 5); with `--mask on` only, ties go to s1.0_w0_m1. `--mask off`
reproduces the previous grid's figures (the previous script's cell s1.0_w0 is s1.0_w0_m0 here). cv.json
also holds, per sequence, the recorded gains' percentiles and how many converged frames each gain
threshold puts below it (`gain`), and every cell's `camera.ecc_still` counts (`ecc_still`).
"""
import argparse
import itertools
import json
import pickle
from pathlib import Path

import numpy as np

import mifkit_plugins.camera as cam
from mifkit.config import resolve_pipeline
from mifkit.evaluation import evaluate_raw
from mifkit.io.mot import find_sequences, write_results
from mifkit.io.paths import safe_output_path
from mifkit.plugins import build_registry
from mifkit.runner import RunOptions, track_sequence
from mifkit.tune import combined_metric

cli = argparse.ArgumentParser(description=__doc__.splitlines()[0])
cli.add_argument("--data", required=True, type=Path, help="folder of image sequences with gt")
cli.add_argument("--out", required=True, type=Path)
cli.add_argument("--pipeline", default="mi")
cli.add_argument("--camera", choices=("ecc", "flow"), default="ecc", help="the camera stage (default: ecc)")
cli.add_argument("--mask", choices=("both", "off", "on"), default="both",
                 help="camera.params.mask_detections values in the grid (default: both)")
cli.add_argument("--gauss", type=int, nargs="+", default=[5],
                 help="camera.params.gauss_filt_size values in the grid (default: 5, the stage's value)")
args = cli.parse_args()
DATA = args.data
DROP = 0.25  # max_iou_drop, the shipped value, in every cell
# guard settings (still_below, still_window, still_window_below, still_gain_below); still_window_below is None
# where the window is off, still_gain_below 0 where the gain test is off
GAINS = (0.1, 0.15, 0.2, 0.3)
CAMERA = args.camera
GUARD_CELLS = ([(s, 0, None, 0.0) for s in (0.0, 0.5, 1.0, 2.0)]
               + [(s, n, b, 0.0) for s, n, b in itertools.product((0.0, 1.0), (5, 15), (1.5, 2.0, 2.5, 3.0))]
               + ([(s, 0, None, q) for s in (0.0, 1.0) for q in GAINS] if CAMERA == "ecc" else []))
SHIPPED_GUARD = (1.0, 0, None, 0.0)
MASKS = {"both": (False, True), "off": (False,), "on": (True,)}[args.mask]
if len(set(args.gauss)) != len(args.gauss) or any(g < 1 or g % 2 == 0 for g in args.gauss):
    cli.error("--gauss: distinct positive odd integers")
if CAMERA == "flow" and args.gauss != [5]:
    cli.error("--gauss is ECC's blur: not with --camera flow")
STAGE = cam.EccCamera if CAMERA == "ecc" else cam.FlowCamera
# ECC settings (mask_detections, gauss_filt_size): each changes ECC's raw warp, so each has its own recording
ECC_SETTINGS = [(mk, g) for mk in MASKS for g in args.gauss]
# a cell: guard settings + ECC settings
CELLS = [gc + es for es in ECC_SETTINGS for gc in GUARD_CELLS]
SHIPPED = (1.0, 0, None, 0.0, False, 5)
if SHIPPED not in CELLS:  # e.g. --mask on: ties go to the shipped guard cell at the first ECC setting
    SHIPPED = SHIPPED_GUARD + ECC_SETTINGS[0]
PIPE = args.pipeline
OUT = args.out / PIPE

registry = build_registry()
seq_dirs = find_sequences(DATA)
names = [d.name for d in seq_dirs]


def run_all(out: Path, overrides: list[str]) -> None:
    pipeline = resolve_pipeline(PIPE, registry, overrides)
    out.mkdir(parents=True, exist_ok=True)
    stats = {}
    for d in seq_dirs:
        current["seq"] = d.name
        current["k"] = -1
        r = track_sequence(d, pipeline, registry, RunOptions(progress=False))
        # results are written under the seqinfo name: two folders with one name would overwrite each other
        assert r.name == d.name, f"{d}: seqinfo.ini names it {r.name!r}, not {d.name!r}"
        write_results(safe_output_path(out, r.name, ".txt"), r.rows)
        stats[r.name] = {k: v for k, v in r.stats.items() if "ecc" in k or "camera" in k}
    (out / "stats.json").write_text(json.dumps(stats, indent=1, sort_keys=True))


current: dict = {}
recording: dict[str, list] = {}
orig_call = cam.WarpGuard.__call__
orig_estimate = STAGE.estimate
orig_wants_gain = cam.EccCameraMotion._wants_gain


def recording_call(self, A, width, height, prev_boxes, boxes, gain=None):
    recording.setdefault(current["seq"], []).append(
        (None if A is None else A.copy(), width, height,
         None if prev_boxes is None else prev_boxes.copy(), None if boxes is None else boxes.copy(), gain))
    return orig_call(self, A, width, height, prev_boxes, boxes, gain=gain)


def cell_overrides(still, window, below, gain, mask, gauss):
    out = [f"camera.use={CAMERA}", f"camera.params.still_below={still}", f"camera.params.max_iou_drop={DROP}",
           f"camera.params.still_window={window}", f"camera.params.mask_detections={'true' if mask else 'false'}"]
    if CAMERA == "ecc":
        out.append(f"camera.params.gauss_filt_size={gauss}")
    if gain > 0:
        out.append(f"camera.params.still_gain_below={gain}")
    return out if below is None else out + [f"camera.params.still_window_below={below}"]


def ecc_suffix(mask, gauss) -> str:
    return f"_m{int(mask)}" + ("" if gauss == 5 else f"_g{gauss}")


def cell_name(c) -> str:
    still, window, below, gain, mask, gauss = c
    return (f"s{still}_w{window}" + ("" if below is None else f"_b{below}") + (f"_q{gain}" if gain > 0 else "")
            + ecc_suffix(mask, gauss))


# one real ECC run per ECC setting, at the shipped guard cell, recording every guard call
records: dict[tuple, dict[str, list]] = {}
for es in ECC_SETTINGS:
    rec_path = OUT / f"guard_calls{ecc_suffix(*es)}.pkl"
    if not rec_path.exists():
        recording.clear()
        STAGE.estimate = orig_estimate
        cam.WarpGuard.__call__ = recording_call
        cam.EccCameraMotion._wants_gain = lambda self: True  # record the gain; the shipped cell ignores it
        run_all(OUT / f"real_shipped{ecc_suffix(*es)}", cell_overrides(*SHIPPED_GUARD, *es))
        cam.WarpGuard.__call__ = orig_call
        cam.EccCameraMotion._wants_gain = orig_wants_gain
        rec_path.write_bytes(pickle.dumps(recording))
    records[es] = pickle.loads(rec_path.read_bytes())
    assert all(len(call) == 6 for calls in records[es].values() for call in calls), \
        f"{rec_path}: recorded without the gain (an older guard_cv); delete it to record again"


def replay_estimate(self, frame, detections):
    """The camera stage's estimate from the recorded guard inputs (no image decoded, no ECC or flow run)."""
    ecc = self.ecc if CAMERA == "ecc" else self.flow
    # the recording of this cell's ECC setting (the flow stage has no blur: its recordings carry the default 5)
    assert (ecc.mask_boxes, getattr(ecc, "gauss_filt_size", 5)) == current["ecc"]
    ecc.calls += 1
    current["k"] += 1
    if current["k"] == 0:
        return cam.identity_warp()
    A, w, h, prev_boxes, boxes, gain = records[current["ecc"]][current["seq"]][current["k"] - 1]
    assert np.array_equal(boxes, np.asarray(detections.boxes, dtype=np.float64).reshape(-1, 4))
    if A is None:
        ecc.failures += 1
    return ecc.guard(None if A is None else A.copy(), w, h, prev_boxes, boxes, gain=gain)


STAGE.estimate = replay_estimate
for c in CELLS:
    d = OUT / cell_name(c)
    if not (d / "stats.json").exists():
        current["ecc"] = c[4:]
        run_all(d, cell_overrides(*c))
if not (OUT / "nocam" / "stats.json").exists():
    run_all(OUT / "nocam", ["camera.use=none"])

# byte check of the replay against the real run, for each ECC setting
for es in ECC_SETTINGS:
    for n in names:
        a = (OUT / f"real_shipped{ecc_suffix(*es)}" / f"{n}.txt").read_bytes()
        b = (OUT / cell_name(SHIPPED_GUARD + es) / f"{n}.txt").read_bytes()
        assert a == b, f"replay differs from the real run on {n} ({cell_name(SHIPPED_GUARD + es)})"
    print(f"replay of {cell_name(SHIPPED_GUARD + es)} byte-identical to the real ECC run on all", len(names),
          "sequences")

cells = CELLS
raw = {c: evaluate_raw(OUT / cell_name(c), DATA) for c in cells}
raw_none = evaluate_raw(OUT / "nocam", DATA)
metric = "HOTA"


def m(r, seqs, key=metric):
    return combined_metric(r, seqs, key)


KEYS = ("HOTA", "IDF1", "MOTA")
MOVING = {"MOT16-05-30", "MOT16-10-30", "MOT16-11-30", "MOT16-13-30"}  # the moving-camera clips
per_seq = {c: {n: m(raw[c], [n]) for n in names} for c in cells}
none_seq = {n: m(raw_none, [n]) for n in names}


def meets_goal(c, seqs) -> bool:
    """The issue's goal on `seqs`: never more than 0.5 HOTA below no camera motion, better on the moving clips."""
    return (all(per_seq[c][n] >= none_seq[n] - 0.5 for n in seqs)
            and all(per_seq[c][n] > none_seq[n] for n in seqs if n in MOVING))


def loso(rule: str) -> list[dict]:
    """Rule "best": the best combined HOTA on the other sequences. Rule "goal": the same among the cells
    that meet the goal on every one of the other sequences (none: rule "best")."""
    rows = []
    for s in names:
        train = [n for n in names if n != s]
        cand = [c for c in cells if meets_goal(c, train)] if rule == "goal" else []
        cand = cand or cells
        scores = {c: m(raw[c], train) for c in cand}
        best = max(scores.values())
        # ties: the shipped cell if it is among the best, else the first in grid order
        tied = [c for c in cand if scores[c] >= best - 1e-9]
        pick = SHIPPED if SHIPPED in tied else tied[0]
        rows.append({"sequence": s, "pick": pick, "pick_name": cell_name(pick), "train_hota": scores[pick],
                     "tied": len(tied), "candidates": len(cand),
                     "heldout": [m(raw[pick], [s], k) for k in KEYS],
                     "shipped": [m(raw[SHIPPED], [s], k) for k in KEYS],
                     "nocam": [m(raw_none, [s], k) for k in KEYS]})
    return rows


res: dict = {"grid_all": {cell_name(c): [m(raw[c], names, k) for k in KEYS] for c in cells},
             "nocam_all": [m(raw_none, names, k) for k in KEYS],
             "per_seq_hota": {cell_name(c): per_seq[c] for c in cells},
             "meets_goal_on_all": [cell_name(c) for c in cells if meets_goal(c, names)]}


def gain_summary(calls) -> dict:
    """Percentiles 10/50/90 of the recorded gains (converged frames) and the frames each threshold zeroes."""
    g = np.array([call[5] for call in calls if call[5] is not None], dtype=np.float64)
    out = {"frames": len(calls), "with_gain": int(g.size),
           "p10_50_90": [float(np.percentile(g, q)) for q in (10, 50, 90)] if g.size else []}
    out["below"] = {str(q): int(np.count_nonzero(g < q)) for q in GAINS}
    return out


res["gain"] = {ecc_suffix(*es): {n: gain_summary(records[es][n]) for n in names} for es in ECC_SETTINGS}
res["ecc_still"] = {cell_name(c): {n: json.loads((OUT / cell_name(c) / "stats.json").read_text())[n]
                                   .get(f"camera.{CAMERA}_still") for n in names} for c in cells}
for rule in ("best", "goal"):
    rows = loso(rule)
    picked_raw = {r["sequence"]: raw[r["pick"]][r["sequence"]] for r in rows}
    combined = [m(picked_raw, names, k) for k in KEYS]
    res[rule] = {"loso_combined": combined, "rows": rows}
    print(f"rule {rule!r}: LOSO picks, combined over the held-out figures:", [f"{v:.2f}" for v in combined])
    for r in rows:
        print(" ", r["sequence"], r["pick_name"], f"tied={r['tied']}", f"candidates={r['candidates']}",
              "held-out", [f"{v:.2f}" for v in r["heldout"]], "shipped", [f"{v:.2f}" for v in r["shipped"]],
              "none", [f"{v:.2f}" for v in r["nocam"]])
(OUT / "cv.json").write_text(json.dumps(res, indent=1, default=list))
print("grid on all sequences:", json.dumps(res["grid_all"]))
print("cells meeting the goal on all sequences:", res["meets_goal_on_all"])
print("no camera, all sequences:", res["nocam_all"])
