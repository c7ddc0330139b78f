"""The corpus of bad inputs: each gives exit 2 and a one-line message naming the file and line or key."""

from __future__ import annotations

import subprocess
import sys

import pytest

from conftest import BAD, MINI_SEQ, ROOT

KALMAN = ROOT / "pipelines" / "kalman.yaml"

PIPELINE_CASES = [
    ("malformed.yaml", ["malformed.yaml:5", "invalid YAML"]),
    ("unknown_stage.yaml", ["unknown_stage.yaml:3", "motion.use", "kalmann", "did you mean 'kalman'"]),
    ("unknown_param.yaml", ["unknown_param.yaml:6", "motion.params.dtt", "did you mean 'dt'", "alpha"]),
    ("wrong_type.yaml", ["wrong_type.yaml:6", "association.params.min_iou", "expected a number", "'high'"]),
]

SEQUENCE_CASES = [
    ("det_short_row", ["det.txt:6", "at least 7", "got 5"]),
    ("det_text", ["det.txt:6", "expected a number", "'abc'"]),
    ("det_negative_width", ["det.txt:6", "negative box width"]),
    ("det_nan", ["det.txt:6", "NaN"]),
    ("missing_seqinfo", ["seqinfo.ini", "missing"]),
    ("empty_sequence", ["det.txt:1", "no detections"]),
]


@pytest.mark.parametrize("name,expected", PIPELINE_CASES)
def test_bad_pipeline(cli, tmp_path, name, expected):
    code, out, err = cli("run", BAD / name, "--data", MINI_SEQ, "--out", tmp_path / "out", "--quiet")
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("mifkit: error: ")
    for fragment in expected:
        assert fragment in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("name,expected", SEQUENCE_CASES)
def test_bad_sequence(cli, tmp_path, name, expected):
    code, out, err = cli("run", KALMAN, "--data", BAD / name, "--out", tmp_path / "out", "--quiet")
    assert code == 2
    assert err.count("\n") == 1
    for fragment in expected:
        assert fragment in err
    assert not list((tmp_path / "out").glob("*.txt")) if (tmp_path / "out").exists() else True


def test_show_names_file_and_line_for_bad_override(cli):
    code, _, err = cli("show", KALMAN, "--set", "motion.params.alpha=fast")
    assert code == 2
    assert "motion.params.alpha" in err and "--set motion.params.alpha=fast" in err


def test_unknown_top_level_key(cli, tmp_path):
    bad = tmp_path / "p.yaml"
    bad.write_text("name: x\nmotoin: {use: kalman}\nmotion: {use: kalman}\nassociation: {use: iou}\n")
    code, _, err = cli("show", bad)
    assert code == 2 and "p.yaml:2" in err and "did you mean 'motion'" in err


def test_duplicate_key_is_an_error(cli, tmp_path):
    bad = tmp_path / "p.yaml"
    bad.write_text("motion: {use: kalman}\nassociation: {use: iou}\nmotion: {use: kalman}\n")
    code, _, err = cli("show", bad)
    assert code == 2 and "p.yaml:3" in err and "duplicate key" in err


def test_no_traceback_from_real_process(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "mifkit.cli", "run", str(BAD / "unknown_stage.yaml"),
                           "--data", str(MINI_SEQ), "--out", str(tmp_path)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().count("\n") == 0
