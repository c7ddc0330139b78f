"""Per-frame CLEAR events add up to `mifkit eval`'s FP, FN and IDSW, sequence by sequence."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from mifkit.evaluation import evaluate
from mifkit.events import clear_events

from helpers import DATA, SHARED_DATA, needs_shared

EVAL = DATA / "eval"


def _check(results: Path, gt: Path, sequences=None) -> dict:
    events = clear_events(results, gt, sequences=sequences)
    metrics = evaluate(results, gt, sequences=sequences)
    for name, ev in events.items():
        assert ev.totals == {k: metrics[name][k] for k in ("TP", "FP", "FN", "IDSW")}, name
        assert ev.switches.shape[1] == 13 and ev.false_positives.shape[1] == 6
    return events


def test_totals_equal_eval_on_the_fixture():
    events = _check(EVAL / "results", EVAL / "gt")
    # MOT17-05-SDP frames 256-258 hold boxes on distractor gt: removed by the preprocessing, not FP
    assert events["MOT17-05-SDP"].totals["FP"] == 38
    assert events["TUD-Campus"].totals["IDSW"] == 3


@pytest.mark.xdist_group("mpntrack")
def test_totals_equal_eval_on_a_published_mot17_result(tmp_path, mpntrack_mot17):
    """MPNTrack's published MOT17 train results on three whole sequences (one per detector), against
    `evaluate` of all 21 (per-sequence figures do not depend on the others)."""
    peer = needs_shared(SHARED_DATA / "peer_results" / "MPNTrack")
    gt_root = needs_shared(SHARED_DATA / "MOT17" / "train")
    seqs = ["MOT17-02-DPM", "MOT17-05-SDP", "MOT17-13-FRCNN"]
    results = tmp_path / "results"
    results.mkdir()
    for seq in seqs:
        shutil.copy(peer / f"{seq}.txt", results / f"{seq}.txt")
    events = clear_events(results, gt_root, sequences=seqs)
    assert set(events) == set(seqs)
    for name, ev in events.items():
        assert ev.totals == {k: mpntrack_mot17[name][k] for k in ("TP", "FP", "FN", "IDSW")}, name
    assert sum(e.totals["IDSW"] for e in events.values()) > 0


def test_a_missing_result_file_is_a_located_error(tmp_path):
    from mifkit.errors import MifkitError

    with pytest.raises(MifkitError, match="TUD-Campus.txt"):
        clear_events(tmp_path, EVAL / "gt", sequences=["TUD-Campus"])
