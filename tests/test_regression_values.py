"""Regression values of the tracker's output (not correctness): every shipped pipeline on the mini
MOT17 fixture and a 40-frame TUD-Campus clip must give the recorded result file (sha256) and scores.

A failure means the tracker's output changed. If that is intended, re-record on purpose with
`.venv/bin/python scripts/record_regression.py` (it prints old -> new) and commit the new values."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from helpers import REGRESSION_FILE, SCORE_KEYS, regression_cases, run_case

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
from record_regression import describe_changes  # noqa: E402

RECORDED = json.loads(REGRESSION_FILE.read_text(encoding="utf-8"))["cases"]
HINT = "if intended, re-record: .venv/bin/python scripts/record_regression.py"


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("regression")


def test_every_shipped_pipeline_has_recorded_values():
    current = regression_cases()
    recorded = {name: {k: RECORDED[name][k] for k in ("pipeline", "fixture", "args")} for name in RECORDED}
    assert recorded == current, f"the set of cases changed; {HINT}"
    assert {c["pipeline"] for c in current.values()} == \
        {p.relative_to(REGRESSION_FILE.parents[1]).as_posix() for p in (REGRESSION_FILE.parents[1] / "pipelines").glob("*.yaml")}


@pytest.mark.xdist_group("tud")
@pytest.mark.parametrize("name", sorted(RECORDED))
def test_output_matches_the_recorded_values(name, workdir, reid_memo, ecc_memo):
    old = RECORDED[name]
    new = run_case(old, workdir, workdir / "out" / name.replace("/", "__"))
    for key in SCORE_KEYS:
        assert new[key] == pytest.approx(old[key], abs=1e-6), \
            "; ".join(describe_changes({name: old}, {name: {**old, **new}})) + f" ({HINT})"
    assert (new["sha256"], new["rows"]) == (old["sha256"], old["rows"]), \
        "; ".join(describe_changes({name: old}, {name: {**old, **new}})) + f" ({HINT})"
