"""Parity of `mifkit.evaluation.evaluate` with TrackEval run the canonical way.

(a) On the committed trimmed fixture (tests/data/eval, see its README): TrackEval is run here
    exactly as its MOT Challenge script does (Evaluator + MotChallenge2DBox on the official
    folder layout GT_FOLDER/<BENCHMARK>-train/<seq>, GT_FOLDER/seqmaps/<BENCHMARK>-train.txt,
    TRACKERS_FOLDER/<BENCHMARK>-train/<tracker>/data/<seq>.txt, built by copying the files into
    a tmp dir), and both that reference and our wrapper are compared with golden figures
    recorded once from the reference run.
(b) On the full MOT17 train set with MPNTrack's published results: TrackEval's published
    COMBINED HOTA 61.90, MOTA 64.40, IDF1 71.21. Skipped when ../shared/data is absent.
"""

from __future__ import annotations

import contextlib
import io
import shutil
from pathlib import Path

import numpy as np
import pytest

from mifkit.evaluation import evaluate

FIXTURE = Path(__file__).resolve().parent / "data" / "eval"
GT = FIXTURE / "gt"
RESULTS = FIXTURE / "results"
MOT17_SEQS = ["MOT17-02-DPM", "MOT17-05-SDP", "MOT17-09-FRCNN"]
MOT15_SEQS = ["TUD-Campus"]
SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"

# our key -> (TrackEval metric, field, scale); HOTA arrays are averaged over the 19 alphas.
KEYS = {
    "HOTA": ("HOTA", "HOTA", 100), "DetA": ("HOTA", "DetA", 100), "AssA": ("HOTA", "AssA", 100),
    "LocA": ("HOTA", "LocA", 100),
    "MOTA": ("CLEAR", "MOTA", 100), "MOTP": ("CLEAR", "MOTP", 100),
    "Recall": ("CLEAR", "CLR_Re", 100), "Precision": ("CLEAR", "CLR_Pr", 100),
    "IDSW": ("CLEAR", "IDSW", 1), "FP": ("CLEAR", "CLR_FP", 1), "FN": ("CLEAR", "CLR_FN", 1),
    "TP": ("CLEAR", "CLR_TP", 1), "Frag": ("CLEAR", "Frag", 1), "MT": ("CLEAR", "MT", 1),
    "PT": ("CLEAR", "PT", 1), "ML": ("CLEAR", "ML", 1),
    "IDF1": ("Identity", "IDF1", 100), "IDP": ("Identity", "IDP", 100), "IDR": ("Identity", "IDR", 100),
    "IDTP": ("Identity", "IDTP", 1), "IDFP": ("Identity", "IDFP", 1), "IDFN": ("Identity", "IDFN", 1),
}

# Recorded once from the canonical TrackEval run on the fixture (trackeval 1.3.0).
# Per-benchmark COMBINED is TrackEval's own COMBINED_SEQ for that run.
GOLDEN = {
    "MOT17-02-DPM": {"HOTA": 57.529130, "DetA": 38.165569, "AssA": 86.728942, "MOTA": 39.827018,
                     "MOTP": 93.939647, "IDF1": 56.991463, "IDSW": 0, "FP": 1, "FN": 1460},
    "MOT17-05-SDP": {"HOTA": 56.072412, "DetA": 51.912038, "AssA": 60.659653, "MOTA": 60.265811,
                     "MOTP": 85.620964, "IDF1": 68.901928, "IDSW": 6, "FP": 38, "FN": 823},
    "MOT17-09-FRCNN": {"HOTA": 82.350504, "DetA": 75.471368, "AssA": 89.985414, "MOTA": 80.574555,
                       "MOTP": 92.539409, "IDF1": 89.387145, "IDSW": 0, "FP": 9, "FN": 133},
    "MOT17 COMBINED": {"HOTA": 61.077045, "DetA": 48.863739, "AssA": 76.573129, "MOTA": 53.753979,
                       "MOTP": 89.788388, "IDF1": 67.332211, "IDSW": 6, "FP": 48, "FN": 2416},
    "TUD-Campus": {"HOTA": 63.361956, "DetA": 74.278591, "AssA": 54.137597, "MOTA": 86.629526,
                   "MOTP": 85.290718, "IDF1": 71.079137, "IDSW": 3, "FP": 11, "FN": 34},
    "ALL COMBINED": {"HOTA": 61.269386, "DetA": 50.466223, "AssA": 74.704031, "MOTA": 55.824561,
                     "MOTP": 89.338621, "IDF1": 67.621268, "IDSW": 9, "FP": 59, "FN": 2450},
}


def _value(res: dict, key: str) -> float:
    metric, field, scale = KEYS[key]
    raw = res[metric][field]
    return scale * float(np.mean(raw)) if scale != 1 else int(raw)


def _canonical_trackeval(tmp: Path, benchmark: str, seqs: list[str]) -> dict:
    """TrackEval's own MOT Challenge run: official folder layout, default config (quiet)."""
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        import trackeval

        split = f"{benchmark}-train"
        gt_root, trackers_root = tmp / benchmark / "gt", tmp / benchmark / "trackers"
        for seq in seqs:
            shutil.copytree(GT / seq, gt_root / split / seq)
            data = trackers_root / split / "MPNTrack" / "data"
            data.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(RESULTS / f"{seq}.txt", data / f"{seq}.txt")
        (gt_root / "seqmaps").mkdir(parents=True)
        (gt_root / "seqmaps" / f"{split}.txt").write_text("name\n" + "".join(s + "\n" for s in seqs))

        eval_config = trackeval.Evaluator.get_default_eval_config()
        eval_config.update(PRINT_RESULTS=False, PRINT_CONFIG=False, TIME_PROGRESS=False, OUTPUT_SUMMARY=False,
                           OUTPUT_DETAILED=False, PLOT_CURVES=False, LOG_ON_ERROR=None)
        dataset_config = trackeval.datasets.MotChallenge2DBox.get_default_dataset_config()
        dataset_config.update(GT_FOLDER=str(gt_root), TRACKERS_FOLDER=str(trackers_root), BENCHMARK=benchmark,
                              SPLIT_TO_EVAL="train", PRINT_CONFIG=False)
        evaluator = trackeval.Evaluator(eval_config)
        dataset = trackeval.datasets.MotChallenge2DBox(dataset_config)
        metrics = [trackeval.metrics.HOTA(), trackeval.metrics.CLEAR({"PRINT_CONFIG": False}),
                   trackeval.metrics.Identity({"PRINT_CONFIG": False})]
        output, _ = evaluator.evaluate([dataset], metrics)
    res = output["MotChallenge2DBox"]["MPNTrack"]
    return {seq: value["pedestrian"] for seq, value in res.items()}


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict:
    tmp = tmp_path_factory.mktemp("trackeval-canonical")
    ref = _canonical_trackeval(tmp, "MOT17", MOT17_SEQS)
    ref["MOT17 COMBINED"] = ref.pop("COMBINED_SEQ")
    mot15 = _canonical_trackeval(tmp, "MOT15", MOT15_SEQS)
    mot15.pop("COMBINED_SEQ")
    ref.update(mot15)
    return ref


@pytest.fixture(scope="module")
def ours() -> dict:
    return evaluate(RESULTS, GT)


def _assert_same(mine: dict, ref: dict, label: str) -> None:
    for key in KEYS:
        expected = _value(ref, key)
        if isinstance(expected, int):
            assert mine[key] == expected and isinstance(mine[key], int), (label, key, mine[key], expected)
        else:
            assert mine[key] == pytest.approx(expected, rel=1e-12, abs=1e-9), (label, key)


def _assert_golden(values: dict, label: str) -> None:
    for key, golden in GOLDEN[label].items():
        if isinstance(golden, int):
            assert values[key] == golden, (label, key, values[key])
        else:
            assert values[key] == pytest.approx(golden, abs=1e-6), (label, key, values[key])


def test_reference_run_matches_golden(reference):
    for label in [*MOT17_SEQS, "MOT17 COMBINED", *MOT15_SEQS]:
        _assert_golden({k: _value(reference[label], k) for k in KEYS}, label)


def test_per_sequence_matches_canonical_trackeval(ours, reference):
    assert list(ours) == sorted(MOT17_SEQS + MOT15_SEQS) + ["COMBINED"]
    for seq in MOT17_SEQS + MOT15_SEQS:
        _assert_same(ours[seq], reference[seq], seq)
        _assert_golden(ours[seq], seq)


def test_mot17_combined_matches_canonical_trackeval(reference):
    # Restricting to the MOT17 sequences reproduces TrackEval's own COMBINED_SEQ of that run.
    mine = evaluate(RESULTS, GT, sequences=MOT17_SEQS)
    assert list(mine) == sorted(MOT17_SEQS) + ["COMBINED"]
    _assert_same(mine["COMBINED"], reference["MOT17 COMBINED"], "MOT17 COMBINED")
    _assert_golden(mine["COMBINED"], "MOT17 COMBINED")


def test_mixed_benchmark_combined(ours, reference):
    # COMBINED over MOT17 + MOT15 sequences is TrackEval's combine_sequences over all of them.
    import trackeval

    seqs = MOT17_SEQS + MOT15_SEQS
    combined = {}
    for metric in (trackeval.metrics.HOTA(), trackeval.metrics.CLEAR({"PRINT_CONFIG": False}),
                   trackeval.metrics.Identity({"PRINT_CONFIG": False})):
        name = metric.get_name()
        combined[name] = metric.combine_sequences({s: reference[s][name] for s in seqs})
    _assert_same(ours["COMBINED"], combined, "ALL COMBINED")
    _assert_golden(ours["COMBINED"], "ALL COMBINED")


def test_parallel_jobs_give_identical_figures(ours):
    assert evaluate(RESULTS, GT, jobs=2) == ours


@pytest.mark.heavy
@pytest.mark.xdist_group("mpntrack")
def test_full_mot17_mpntrack_parity(mpntrack_mot17):
    # runs wherever ../shared is beside the repo; missing or unreadable data there fails, not skips
    results = mpntrack_mot17
    assert len(results) == 22
    combined = results["COMBINED"]
    assert round(combined["HOTA"], 2) == 61.90
    assert round(combined["MOTA"], 2) == 64.40
    assert round(combined["IDF1"], 2) == 71.21
