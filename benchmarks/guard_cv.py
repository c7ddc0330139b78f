"""Leave-one-sequence-out choice of the ECC `WarpGuard`'s `still_below` / `max_iou_drop` (docs/results.md,
"The guard's two settings chosen by leave-one-sequence-out").

    python benchmarks/guard_cv.py --data DIR --out runs/guard_cv [--pipeline mi]

DIR holds image sequences with gt (MOTChallenge folders). ECC's raw warp does not depend on the guard
(each frame is aligned from the identity, detections are not masked), nor do the guard's other inputs
(the previous and current filtered detections). So ECC runs once per sequence at the shipped cell,
recording every guard call, and every grid cell replays the recorded calls through a guard with its
own parameters (no image decoded). The replay of the shipped cell is checked byte for byte against
the recorded real run. For each sequence the cell with the best combined HOTA on the others is
picked (ties: the shipped cell if among them, else the first in grid order) and its figure on the
held-out sequence reported beside no camera motion. Writes OUT/<pipeline>/<cell>/ results and cv.json.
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
args = cli.parse_args()
DATA = args.data
STILL = (0.0, 0.5, 1.0, 2.0)
DROP = (0.15, 0.25, 0.4)
SHIPPED = (1.0, 0.25)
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
        write_results(safe_output_path(out, r.name, ".txt"), r.rows)
        stats[r.name] = {k: v for k, v in r.stats.items() if "ecc" in k or "camera" in k}
    (out / "stats.json").write_text(json.dumps(stats, indent=1, sort_keys=True))


current: dict = {}
records: dict[str, list] = {}
rec_path = OUT / "guard_calls.pkl"
orig_call = cam.WarpGuard.__call__


def recording_call(self, A, width, height, prev_boxes, boxes):
    records.setdefault(current["seq"], []).append(
        (None if A is None else A.copy(), width, height,
         None if prev_boxes is None else prev_boxes.copy(), None if boxes is None else boxes.copy()))
    return orig_call(self, A, width, height, prev_boxes, boxes)


def cell_overrides(still, drop):
    return ["camera.use=ecc", f"camera.params.still_below={still}", f"camera.params.max_iou_drop={drop}"]


if not rec_path.exists():
    cam.WarpGuard.__call__ = recording_call
    run_all(OUT / "real_shipped", cell_overrides(*SHIPPED))
    cam.WarpGuard.__call__ = orig_call
    rec_path.write_bytes(pickle.dumps(records))
records = pickle.loads(rec_path.read_bytes())


def replay_estimate(self, frame, detections):
    """The ECC stage's estimate from the recorded guard inputs (no image decoded, no ECC run)."""
    ecc = self.ecc
    ecc.calls += 1
    current["k"] += 1
    if current["k"] == 0:
        return cam.identity_warp()
    A, w, h, prev_boxes, boxes = records[current["seq"]][current["k"] - 1]
    assert np.array_equal(boxes, np.asarray(detections.boxes, dtype=np.float64).reshape(-1, 4))
    if A is None:
        ecc.failures += 1
    return ecc.guard(None if A is None else A.copy(), w, h, prev_boxes, boxes)


cam.EccCamera.estimate = replay_estimate
for still, drop in itertools.product(STILL, DROP):
    d = OUT / f"s{still}_d{drop}"
    if not (d / "stats.json").exists():
        run_all(d, cell_overrides(still, drop))
if not (OUT / "nocam" / "stats.json").exists():
    run_all(OUT / "nocam", ["camera.use=none"])

# byte check of the replay against the real run
for n in names:
    a = (OUT / "real_shipped" / f"{n}.txt").read_bytes()
    b = (OUT / f"s{SHIPPED[0]}_d{SHIPPED[1]}" / f"{n}.txt").read_bytes()
    assert a == b, f"replay differs from the real run on {n}"
print("replay of the shipped cell byte-identical to the real ECC run on all", len(names), "sequences")

cells = list(itertools.product(STILL, DROP))
raw = {c: evaluate_raw(OUT / f"s{c[0]}_d{c[1]}", DATA) for c in cells}
raw_none = evaluate_raw(OUT / "nocam", DATA)
metric = "HOTA"


def m(r, seqs, key=metric):
    return combined_metric(r, seqs, key)


rows = []
for s in names:
    train = [n for n in names if n != s]
    scores = {c: m(raw[c], train) for c in cells}
    best = max(scores.values())
    # ties: the shipped cell if it is among the best, else the first in grid order
    tied = [c for c in cells if scores[c] >= best - 1e-9]
    pick = SHIPPED if SHIPPED in tied else tied[0]
    rows.append({"sequence": s, "pick": pick, "train_hota": scores[pick], "tied": len(tied),
                 "heldout": [m(raw[pick], [s], k) for k in ("HOTA", "IDF1", "MOTA")],
                 "shipped": [m(raw[SHIPPED], [s], k) for k in ("HOTA", "IDF1", "MOTA")],
                 "nocam": [m(raw_none, [s], k) for k in ("HOTA", "IDF1", "MOTA")]})
picked_raw = {r["sequence"]: raw[r["pick"]][r["sequence"]] for r in rows}
loso = [m(picked_raw, names, k) for k in ("HOTA", "IDF1", "MOTA")]
print("LOSO picks, combined over the held-out figures:", loso)
grid = {f"s{c[0]}_d{c[1]}": [m(raw[c], names, k) for k in ("HOTA", "IDF1", "MOTA")] for c in cells}
per_seq = {f"s{c[0]}_d{c[1]}": {n: m(raw[c], [n]) for n in names} for c in cells}
res = {"loso_combined": loso, "rows": rows, "grid_all": grid,
       "nocam_all": [m(raw_none, names, k) for k in ("HOTA", "IDF1", "MOTA")], "per_seq_hota": per_seq}
(OUT / "cv.json").write_text(json.dumps(res, indent=1, default=list))
for r in rows:
    print(r["sequence"], r["pick"], f"tied={r['tied']}", "held-out", [f"{v:.2f}" for v in r["heldout"]],
          "shipped", [f"{v:.2f}" for v in r["shipped"]], "none", [f"{v:.2f}" for v in r["nocam"]])
print("grid on all sequences:", json.dumps(grid))
print("no camera, all sequences:", res["nocam_all"])
