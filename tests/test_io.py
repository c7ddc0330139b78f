"""MOTChallenge readers and the result writer."""

from __future__ import annotations

import numpy as np

from helpers import MINI_SEQ
from mifkit.io.mot import format_results, read_detections, read_gt, read_seqinfo, write_results


def test_seqinfo_and_detector_suffix():
    seq = read_seqinfo(MINI_SEQ)
    assert (seq.width, seq.height, seq.length, seq.frame_rate) == (1920, 1080, 60, 30.0)
    assert seq.detector == "FRCNN" and not seq.has_images


def test_unsorted_seven_and_ten_column_detections(tmp_path):
    (tmp_path / "a.txt").write_text("2,-1,10,20,30,40,0.9\n1,-1,1,2,3,4,0.5\n")
    (tmp_path / "b.txt").write_text("2,-1,10,20,30,40,-0.3,-1,-1,-1\n1,-1,1,2,3,4,4.5,-1,-1,-1\n")
    for name in ("a.txt", "b.txt"):
        t = read_detections(tmp_path / name)
        assert t.frames.tolist() == [1, 2]
        np.testing.assert_allclose(t.boxes[1], [10, 20, 40, 60])
    assert read_detections(tmp_path / "b.txt").scores.tolist() == [4.5, -0.3]  # DPM margins kept as given


def test_gt_reader():
    gt = read_gt(MINI_SEQ / "gt" / "gt.txt")
    assert gt.shape[1] == 9 and gt[:, 0].max() <= 60


def test_result_format_is_stable(tmp_path):
    rows = np.array([[2, 1, -0.001, 5.0, 10.0, 25.0, 0.5], [1, 2, 0, 0, 1, 1, 1.0]])
    text = format_results(rows)
    assert text.splitlines() == ["1,2,0.00,0.00,1.00,1.00,1.0000,-1,-1,-1",
                                 "2,1,0.00,5.00,10.00,20.00,0.5000,-1,-1,-1"]
    write_results(tmp_path / "r.txt", rows)
    assert (tmp_path / "r.txt").read_text() == text
