"""`mifkit track` on an mp4 made from real frames: every detection format, hog, onnx; eval scores each."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from mifkit.io.mot import read_detections, read_seqinfo
from tests.helpers import ROOT, TUD_CAMPUS

SHARED_STADTMITTE = ROOT.parent / "shared" / "data" / "frames" / "TUD-Stadtmitte"


def sequence() -> Path:
    """TUD-Stadtmitte when ../shared is beside the repo, else the bundled TUD-Campus."""
    return SHARED_STADTMITTE if SHARED_STADTMITTE.exists() else TUD_CAMPUS


def make_video(seq_dir: Path, path: Path, n_frames: int | None = None) -> Path:
    files = sorted((seq_dir / "img1").glob("*.jpg"))[:n_frames]
    first = cv2.imread(str(files[0]))
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25, (first.shape[1], first.shape[0]))
    for f in files:
        writer.write(cv2.imread(str(f)))
    writer.release()
    return path


def write_formats(seq_dir: Path, folder: Path) -> dict[str, Path]:
    """The sequence's det.txt as MOT, CSV (columns shuffled, with a class column) and JSON lines."""
    seq = read_seqinfo(seq_dir)
    table = read_detections(seq_dir / "det" / "det.txt", seq)
    folder.mkdir()
    mot = folder / "det.txt"
    mot.write_bytes((seq_dir / "det" / "det.txt").read_bytes())
    csv = folder / "dets.csv"
    lines = ["score,frame,x1,y1,x2,y2,class"] + [
        f"{s!r},{f},{b[0]!r},{b[1]!r},{b[2]!r},{b[3]!r},person"
        for f, b, s in zip(table.frames.tolist(), table.boxes.tolist(), table.scores.tolist())]
    csv.write_text("\n".join(lines) + "\n")
    jsonl = folder / "dets.jsonl"
    jsonl.write_text("".join(json.dumps({"frame": f, "box": b, "score": s}) + "\n"
                             for f, b, s in zip(table.frames.tolist(), table.boxes.tolist(), table.scores.tolist())))
    return {"mot": mot, "csv": csv, "jsonl": jsonl}


def scored(cli, out: Path, seq_dir: Path, name: str) -> float:
    code, stdout, stderr = cli("eval", out, "--gt", seq_dir, "--json", out.parent / f"{out.name}.json")
    assert code == 0, stderr
    figures = json.loads((out.parent / f"{out.name}.json").read_text())
    return figures[name]["HOTA"]


def test_track_an_mp4_with_detections_in_every_format(cli, tmp_path):
    seq_dir = sequence()
    name = read_seqinfo(seq_dir).name
    video = make_video(seq_dir, tmp_path / f"{name}.mp4")
    results = {}
    for fmt, path in write_formats(seq_dir, tmp_path / "dets").items():
        out = tmp_path / f"out_{fmt}"
        code, stdout, stderr = cli("track", video, "--detections", path, "--pipeline", "mi", "--out", out, "--quiet")
        assert code == 0, stderr
        assert (out / f"{name}.txt").is_file() and (out / f"{name}.jsonl").is_file()
        results[fmt] = (out / f"{name}.txt").read_bytes()
        online = [json.loads(line) for line in (out / f"{name}.jsonl").read_text().splitlines()]
        assert [o["frame"] for o in online] == list(range(1, len(online) + 1))
        assert sum(len(o["tracks"]) for o in online) > 50
    # the three formats hold the same detections, so the tracking is byte-identical
    assert results["mot"] == results["csv"] == results["jsonl"]
    assert scored(cli, tmp_path / "out_mot", seq_dir, name) > 20.0


def test_track_with_hog_out_of_the_box(cli, tmp_path):
    seq_dir = sequence()
    name = read_seqinfo(seq_dir).name
    video = make_video(seq_dir, tmp_path / f"{name}.mp4", 12)
    out = tmp_path / "hog"
    # a coarser pyramid keeps the numpy HOG quick; min_length 1 keeps tracks of a 12-frame clip
    code, stdout, stderr = cli("track", video, "--detector", "hog", "--detector-set", "scale=1.2",
                               "--pipeline", "kalman", "--set", "lifecycle.params.min_length=1",
                               "--out", out, "--quiet")
    assert code == 0, stderr
    rows = np.loadtxt(out / f"{name}.txt", delimiter=",", ndmin=2)
    assert len(rows) > 5 and rows[:, 0].max() <= 12
    assert scored(cli, out, seq_dir, name) >= 0.0
    # the boxes are people's boxes, not HOG's windows (twice as wide, which matched no one here):
    # nearly every tracked box overlaps a gt box of its frame by IoU >= 0.5
    from mifkit.geometry import iou_matrix

    gt = np.loadtxt(seq_dir / "gt" / "gt.txt", delimiter=",", ndmin=2)
    gt_boxes = np.column_stack([gt[:, 2:4], gt[:, 2:4] + gt[:, 4:6]])
    out_boxes = np.column_stack([rows[:, 2:4], rows[:, 2:4] + rows[:, 4:6]])
    hits = [iou_matrix(out_boxes[rows[:, 0] == f], gt_boxes[gt[:, 0] == f]).max(axis=1) >= 0.5
            for f in np.unique(rows[:, 0])]
    assert np.concatenate(hits).mean() >= 0.8


def test_track_with_an_onnx_model_exported_here(cli, tmp_path):
    pytest.importorskip("onnxruntime")
    from tests.test_detector_onnx import BrightBox, export

    seq_dir = sequence()
    name = read_seqinfo(seq_dir).name
    video = make_video(seq_dir, tmp_path / f"{name}.mp4", 20)
    model = export(BrightBox("yolov8", 0.6), tmp_path / "bright.onnx")
    out = tmp_path / "onnx"
    code, stdout, stderr = cli("track", video, "--detector", "onnx", "--detector-set", f"model={model}",
                               "--pipeline", "kalman", "--set", "lifecycle.params.min_length=1",
                               "--out", out, "--quiet")
    assert code == 0, stderr
    assert "detections.rank_calibrated: 0" in stdout or "rank_calibrated" not in stdout
    rows = np.loadtxt(out / f"{name}.txt", delimiter=",", ndmin=2)
    assert len(rows) > 0
    assert scored(cli, out, seq_dir, name) >= 0.0


def test_track_bad_inputs_exit_2_with_one_line(cli, tmp_path):
    seq_dir = TUD_CAMPUS
    video = make_video(seq_dir, tmp_path / "clip.mp4", 10)
    broken = tmp_path / "broken.mp4"
    broken.write_bytes(b"\x00\x00\x00\x18ftypmp42 not really a video")
    code, _, err = cli("track", broken, "--detections", seq_dir / "det" / "det.txt", "--out", tmp_path / "o")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "broken.mp4" in err
    # frames beyond the video: TUD-Campus has 71 frames of detections, the clip 10
    code, _, err = cli("track", video, "--detections", seq_dir / "det" / "det.txt", "--out", tmp_path / "o")
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "det.txt" in err and "only 10 frames" in err
    # boxes that are not 4 columns
    bad = tmp_path / "bad.csv"
    bad.write_text("frame,x1,y1,x2,y2,score\n1,10,10,50\n")
    code, _, err = cli("track", video, "--detections", bad, "--out", tmp_path / "o")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "bad.csv:2" in err
    code, _, err = cli("track", video, "--detector", "hgo", "--out", tmp_path / "o")
    assert code == 2 and "did you mean 'hog'" in err
    assert not (tmp_path / "o").exists()  # nothing written on refusal


def test_ctrl_c_stops_cleanly_with_what_was_tracked_written(tmp_path):
    """SIGINT in the middle of a run: exit 130, the frames tracked so far written, no .part left.
    The child sends the signal to itself at frame 5 (a wrapped `Tracker.update`), so the test does
    not race the tracker on a loaded machine."""
    import os
    import subprocess
    import sys

    child = (
        "import os, signal, sys\n"
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"  # as in tests/test_sigint.py
        "import mifkit.tracker as t\n"
        "update = t.Tracker.update\n"
        "def interrupted(self, *a, **k):\n"
        "    if self.frame_index == 4:\n"
        "        os.kill(os.getpid(), signal.SIGINT)\n"
        "    return update(self, *a, **k)\n"
        "t.Tracker.update = interrupted\n"
        "from mifkit.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    video = make_video(TUD_CAMPUS, tmp_path / "clip.mp4", 40)
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "plugins")]))
    proc = subprocess.run([sys.executable, "-c", child, "track", str(video), "--detector", "hog",
                           "--pipeline", "kalman", "--set", "lifecycle.params.min_length=1", "--out", str(out),
                           "--quiet"], capture_output=True, text=True, env=env, timeout=300)
    stderr = proc.stderr
    assert proc.returncode == 130, stderr
    assert "interrupted after frame" in stderr and "Traceback" not in stderr
    online = (out / "clip.jsonl").read_text().splitlines()
    assert 4 <= len(online) <= 5
    assert (out / "clip.txt").is_file()
    assert not list(out.glob(".*.part"))  # no temporary file left


def test_online_only_writes_the_same_online_output_and_no_rows_file(cli, tmp_path):
    seq_dir = sequence()
    name = read_seqinfo(seq_dir).name
    video = make_video(seq_dir, tmp_path / f"{name}.mp4")
    dets = write_formats(seq_dir, tmp_path / "dets")["mot"]
    outputs = {}
    for flag in ((), ("--online-only",)):
        out = tmp_path / ("live" if flag else "full")
        code, stdout, stderr = cli("track", video, "--detections", dets, "--pipeline", "mi", *flag,
                                   "--out", out, "--quiet")
        assert code == 0, stderr
        outputs[flag] = (out / f"{name}.jsonl").read_bytes()
        assert (out / f"{name}.txt").is_file() != bool(flag)
    assert outputs[()] == outputs[("--online-only",)]
    assert outputs[()].count(b"\n") == read_seqinfo(seq_dir).length
    code, stdout, stderr = cli("track", video, "--detections", dets, "--online-only", "--render",
                               tmp_path / "r.mp4", "--out", tmp_path / "bad", "--quiet")
    assert code == 2 and "--online-only" in stderr and len(stderr.strip().splitlines()) == 1
