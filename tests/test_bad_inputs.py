"""The corpus of bad inputs: each gives exit 2 and a one-line message naming the file and line or key."""

from __future__ import annotations

import subprocess
import sys

import pytest

from helpers import BAD, MINI_SEQ, ROOT

KALMAN = ROOT / "pipelines" / "kalman.yaml"

PIPELINE_CASES = [
    ("malformed.yaml", ["malformed.yaml:5", "invalid YAML"]),
    ("unknown_stage.yaml", ["unknown_stage.yaml:3", "motion.use", "kalmann", "did you mean 'kalman'"]),
    ("unknown_param.yaml", ["unknown_param.yaml:6", "motion.params.dtt", "did you mean 'dt'", "alpha"]),
    ("wrong_type.yaml", ["wrong_type.yaml:6", "association.params.min_iou", "expected a number", "'high'"]),
    ("billion_laughs.yaml", ["billion_laughs.yaml:", "YAML expands to more than 100000 nodes"]),
    ("control_char.yaml", ["control_char.yaml:1", "control character '\\x07'"]),
    ("deep_nesting.yaml", ["deep_nesting.yaml:3", "nested deeper than 64 levels"]),
    ("python_key.yaml", ["python_key.yaml:2", "invalid YAML key", "python/object/apply:os.system"]),
    ("extends_system_file.yaml", ["extends_system_file.yaml:1", "extends", "expected a .yaml or .yml"]),
    ("extends_too_long.yaml", ["extends_too_long.yaml:1", "extends", "at most 1024 bytes"]),
]

SEQUENCE_CASES = [
    ("det_short_row", ["det.txt:6", "at least 7", "got 5"]),
    ("det_text", ["det.txt:6", "expected a number", "'abc'"]),
    ("det_negative_width", ["det.txt:6", "negative box width"]),
    ("det_nan", ["det.txt:6", "NaN"]),
    ("missing_seqinfo", ["seqinfo.ini", "missing"]),
    ("empty_sequence", ["det.txt:1", "no detections"]),
    ("name_traversal", ["seqinfo.ini: name", "unsafe sequence name '../../escaped'", "path separator"]),
    ("name_absolute", ["seqinfo.ini: name", "unsafe sequence name '/tmp/escaped'"]),
    ("name_into_input", ["seqinfo.ini: name", "unsafe sequence name 'det/det'"]),
    ("seq_length_huge", ["seqinfo.ini: seqLength", "1000000000 is larger than the limit"]),
    ("seq_length_fraction", ["seqinfo.ini: seqLength", "expected a whole number, got '600.7'"]),
    ("image_side_huge", ["seqinfo.ini: imWidth", "larger than the limit 16384"]),
    ("seqinfo_latin1", ["seqinfo.ini:2", "not UTF-8"]),
    ("det_huge_score", ["det.txt:6", "score beyond"]),
    ("det_huge_coordinate", ["det.txt:6", "box coordinate beyond"]),
    ("image_size_mismatch", ["000001.jpg", "image is 64x48, but seqinfo.ini says imWidth=640 imHeight=480"]),
    ("duplicate_names", ["seqinfo.ini: name", "'same-name' is used by two folders", "duplicate_names/a",
                         "duplicate_names/b"]),
    ("bad_third_sequence", ["s3/det/det.txt:6", "expected a number", "'abc'"]),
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
    # nothing written: not a result of an earlier sequence, not the output folder itself
    assert not (tmp_path / "out").exists()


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
