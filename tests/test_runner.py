"""The runner on a real trimmed sequence: output format, determinism, timings, jobs."""

from __future__ import annotations

import numpy as np

from helpers import MINI_SEQ, ROOT
from mifkit.config import DetectionParams
from mifkit.io.mot import read_detections, read_seqinfo
from mifkit.runner import preprocess_detections

KALMAN = ROOT / "pipelines" / "kalman.yaml"


def test_run_writes_mot_results_and_timings(cli, tmp_path):
    code, out, _ = cli("run", KALMAN, "--data", MINI_SEQ, "--out", tmp_path, "--quiet")
    assert code == 0
    result = tmp_path / "MOT17-09-FRCNN-mini.txt"
    rows = np.loadtxt(result, delimiter=",")
    assert rows.shape[1] == 10 and len(rows) > 100
    assert rows[:, 0].min() >= 1 and rows[:, 0].max() <= 60
    assert (rows[:, 7:] == -1).all()
    # every reported trajectory has at least min_length rows and ids are unique per frame
    _, counts = np.unique(rows[:, 1], return_counts=True)
    assert counts.min() >= 5
    assert len(np.unique(rows[:, :2], axis=0)) == len(rows)
    assert "frames/s" in out and "motion" in out
    assert not list(tmp_path.glob(".*.part"))


def test_same_input_gives_byte_identical_output(cli, tmp_path):
    for name in ("a", "b"):
        assert cli("run", KALMAN, "--data", MINI_SEQ.parent, "--out", tmp_path / name, "--quiet")[0] == 0
    a = (tmp_path / "a" / "MOT17-09-FRCNN-mini.txt").read_bytes()
    assert a == (tmp_path / "b" / "MOT17-09-FRCNN-mini.txt").read_bytes()


def test_two_folders_with_one_sequence_name_are_refused_before_any_work(cli, tmp_path):
    """They would write one result file twice (--jobs over different sequences: test_option_paths)."""
    seqs = tmp_path / "seqs"
    seqs.mkdir()
    for name in ("s1", "s2"):
        (seqs / name).symlink_to(MINI_SEQ, target_is_directory=True)
    code, _, err = cli("run", KALMAN, "--data", seqs, "--out", tmp_path / "one", "--quiet", "--jobs", "2")
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "used by two folders" in err and "s1" in err and "s2" in err
    assert not (tmp_path / "one").exists()


def test_detection_preprocessing_threshold_and_nms():
    seq = read_seqinfo(MINI_SEQ)
    table = read_detections(MINI_SEQ / "det" / "det.txt", seq)
    assert np.all(np.diff(table.frames) >= 0)
    kept = preprocess_detections(table, DetectionParams(min_score=0.5), "probability")
    assert len(kept) == int((table.scores >= 0.5).sum())
    # the DPM scale: raw margin 0.0 is normalised 0.5, so the same threshold keeps raw >= 0.0
    dpm = preprocess_detections(table, DetectionParams(min_score=0.5), "dpm")
    assert len(dpm) == int((table.scores >= 0.0).sum())
    # NMS per frame: a near-copy of a box (IoU 0.9) with a lower score goes, a box of another frame stays
    from mifkit.io.mot import DetectionTable

    box = np.array([100.0, 100.0, 150.0, 250.0])
    dup = DetectionTable(np.array([1, 1, 2]), np.stack([box, box + [0, 0, 0, 16.7], box]), np.array([0.9, 0.8, 0.7]))
    nmsed = preprocess_detections(dup, DetectionParams(nms_iou=0.5), "probability")
    assert nmsed.frames.tolist() == [1, 2] and nmsed.scores.tolist() == [0.9, 0.7]
    assert len(preprocess_detections(dup, DetectionParams(nms_iou=0.95), "probability")) == 3
