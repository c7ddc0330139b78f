"""`mifkit render`: pixels where the result file puts boxes and trails, CLEAR events drawn exactly,
the writers (mp4 / JPEG / GIF / side by side), and bad input that leaves no output behind."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from mifkit.render import (FP_COLOUR, MISS_COLOUR, SWITCH_COLOUR, id_colours, render_results, rendered_frames)

from helpers import ROOT

TUD = ROOT / "examples" / "data" / "TUD-Campus"
TUD_RESULT = ROOT / "tests" / "data" / "eval" / "results" / "TUD-Campus.txt"


def _rows(path: Path) -> np.ndarray:
    """The result file read independently of mifkit: frame, id, x1, y1, x2, y2."""
    rows = np.loadtxt(path, delimiter=",", ndmin=2)[:, :6]
    rows[:, 4:6] += rows[:, 2:4]
    return rows


def _sequence(tmp: Path, name: str, frames: int, gt_rows: list[tuple], size=(320, 240)) -> Path:
    """A sequence folder with plain grey frames and the given gt rows (frame, id, x, y, w, h)."""
    seq = tmp / name
    (seq / "img1").mkdir(parents=True)
    (seq / "gt").mkdir()
    (seq / "seqinfo.ini").write_text(f"[Sequence]\nname={name}\nimDir=img1\nframeRate=10\nseqLength={frames}\n"
                                     f"imWidth={size[0]}\nimHeight={size[1]}\nimExt=.png\n", encoding="utf-8")
    for f in range(1, frames + 1):
        cv2.imwrite(str(seq / "img1" / f"{f:06d}.png"), np.full((size[1], size[0], 3), 128, np.uint8))
    (seq / "gt" / "gt.txt").write_text("".join(f"{f},{i},{x},{y},{w},{h},1,1,1\n" for f, i, x, y, w, h in gt_rows),
                                       encoding="utf-8")
    return seq


def test_colours_are_stable_distinct_and_never_a_marker_colour():
    ids = np.arange(1, 2001)
    colours = id_colours(ids).astype(int)
    assert np.array_equal(colours, id_colours(ids).astype(int))
    assert colours.max() < 255  # markers use 255 channels; no id colour can be mistaken for one
    neighbour_gap = np.abs(colours[1:] - colours[:-1]).sum(axis=1)
    assert neighbour_gap.min() > 60


def _apart(rows: np.ndarray) -> np.ndarray:
    """Per frame, boxes that neither overlap one another nor another's id tag (greedy)."""
    keep = []
    for frame in np.unique(rows[:, 0]):
        taken: list[np.ndarray] = []
        for row in rows[rows[:, 0] == frame]:
            grown = row[2:6] + [-4, -26, 4, 4]
            if all(grown[2] < t[0] or t[2] < grown[0] or grown[3] < t[1] or t[3] < grown[1] for t in taken):
                taken.append(grown)
                keep.append(row)
    return np.array(keep)


def test_boxes_are_drawn_in_the_id_colour_at_the_result_coordinates(tmp_path):
    # the real result file's lines for frames 20-30, only those whose boxes stand apart
    lines = TUD_RESULT.read_text().splitlines()
    all_rows = _rows(TUD_RESULT)
    window = (all_rows[:, 0] >= 20) & (all_rows[:, 0] <= 30)
    wanted = {(int(f), int(i)) for f, i in _apart(all_rows[window])[:, :2]}
    keep = [line for line, row in zip(lines, all_rows) if (int(row[0]), int(row[1])) in wanted]
    result = tmp_path / "TUD-Campus.txt"
    result.write_text("\n".join(keep) + "\n", encoding="utf-8")
    rows = _rows(result)
    checked = 0
    for frame, image in rendered_frames(result, TUD, trail=0, frames_range=(20, 30)):
        original = cv2.imread(str(TUD / "img1" / f"{frame:06d}.jpg"))
        here = rows[rows[:, 0] == frame]
        for tid, x1, y1, x2, y2 in zip(here[:, 1], *np.round(here[:, 2:6]).astype(int).T):
            colour = id_colours(np.array([int(tid)]))[0]
            y1, y2 = max(y1, 0), min(y2, 479)
            for column in (x1, x2):  # left and right edges, where inside the image
                if 0 <= column < 640:
                    assert np.all(np.all(image[y1:y2 + 1, column] == colour, axis=1)), (frame, tid, column)
                    assert np.all(original[y1:y2 + 1, column] == colour, axis=1).mean() < 0.05
            if x1 >= 0 and x2 < 640 and y2 < 480:  # bottom edge, and nothing drawn just inside the box
                assert np.all(np.all(image[y2, x1:x2 + 1] == colour, axis=1)), (frame, tid)
                inner = image[y1 + 3:y2 - 2, x1 + 3:x2 - 2]
                assert np.array_equal(inner, original[y1 + 3:y2 - 2, x1 + 3:x2 - 2])
            checked += 1
    assert checked >= 20


def test_trails_follow_the_centres(tmp_path):
    seq = _sequence(tmp_path, "LINE", 8, [])
    (seq / "gt").rename(tmp_path / "unused_gt")
    rows = np.array([[f, 4, 20 + 30 * f, 100, 30 + 30 * f, 120, 1.0] for f in range(1, 9)], dtype=float)
    colour = id_colours(np.array([4]))[0]
    image = dict(rendered_frames(rows, seq, trail=4, frames_range=(8, 8)))[8]
    for f in range(5, 9):  # the last 4 centres are on the trail
        cx, cy = round(25 + 30 * f), 110
        assert np.all(image[cy, cx] == colour), f
    for f in range(1, 4):  # older centres are forgotten: background there
        cx = round(25 + 30 * f)
        assert np.all(image[110, cx] == 128), f
    # between two consecutive centres the trail is a line: every column of it is coloured
    span = image[109:112, 25 + 30 * 6:25 + 30 * 7]
    assert np.all(np.any(np.all(span == colour, axis=2), axis=0))


@pytest.fixture
def crafted(tmp_path):
    """Two people over 8 frames; the result has one identity switch (gt 1: id 1 -> id 3 at frame 5),
    one false positive (id 9, frame 3) and one missed gt box (gt 2, frame 6)."""
    gt, res = [], []
    for f in range(1, 9):
        gt.append((f, 1, 20 + 5 * f, 60, 40, 100))
        gt.append((f, 2, 220, 60, 40, 100))
        res.append(f"{f},{1 if f <= 4 else 3},{20 + 5 * f},60,40,100,1,-1,-1,-1")
        if f != 6:
            res.append(f"{f},2,221,61,40,100,1,-1,-1,-1")
    res.append("3,9,120,170,30,50,1,-1,-1,-1")
    seq = _sequence(tmp_path, "CRAFT", 8, gt)
    result = tmp_path / "res" / "CRAFT.txt"
    result.parent.mkdir()
    result.write_text("\n".join(res) + "\n", encoding="utf-8")
    return seq, result


def test_events_are_exactly_the_crafted_ones(crafted):
    from mifkit.events import clear_events

    seq, result = crafted
    ev = clear_events(result.parent, seq)["CRAFT"]
    assert ev.totals == {"TP": 15, "FP": 1, "FN": 1, "IDSW": 1}
    assert ev.false_positives.tolist() == [[3, 9, 120, 170, 150, 220]]
    assert ev.misses.tolist() == [[6, 2, 220, 60, 260, 160]]
    assert ev.switches[:, :4].tolist() == [[5, 1, 1, 3]] and ev.switches[0, 8] == 4

    def where(image, colour):
        ys, xs = np.nonzero(np.all(image == colour, axis=2))
        return ys, xs

    seen = {"fp": [], "miss": [], "switch": []}
    for frame, image in rendered_frames(result, seq, gt=seq, events=True, trail=0, hold=2):
        ys, xs = where(image, FP_COLOUR)
        if len(ys):
            seen["fp"].append(frame)
            assert xs.min() >= 118 and xs.max() <= 152 and ys.min() >= 168 and ys.max() <= 222
        ys, xs = where(image, MISS_COLOUR)
        if len(ys):
            seen["miss"].append(frame)
            assert xs.min() >= 218 and xs.max() <= 262 and ys.min() >= 58 and ys.max() <= 162
        ys, xs = where(image, SWITCH_COLOUR)
        if len(ys):
            seen["switch"].append(frame)
            x_person = 20 + 5 * frame
            assert xs.min() >= x_person - 6 and ys.max() <= 200
    assert seen == {"fp": [3], "miss": [6], "switch": [5, 6]}


def test_mp4_of_tud_campus_has_the_sequence_frame_count(cli, tmp_path):
    out = tmp_path / "video" / "tud.mp4"
    code, stdout, stderr = cli("render", TUD_RESULT, "--data", TUD, "--out", out, "--gt", TUD, "--events",
                               "--quiet")
    assert code == 0, stderr
    capture = cv2.VideoCapture(str(out))
    assert int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) == 71
    assert capture.get(cv2.CAP_PROP_FRAME_WIDTH) == 640 and capture.get(cv2.CAP_PROP_FRAME_HEIGHT) == 480
    frames = 0
    rows = _rows(TUD_RESULT)
    while True:
        ok, image = capture.read()
        if not ok:
            break
        frames += 1
        if frames == 30:  # the decoded (lossy) video still has the boxes in their colours
            here = rows[rows[:, 0] == 30]
            big = here[np.argmax(here[:, 5] - here[:, 3])]
            x1, y1, y2 = int(round(big[2])), int(round(big[3])) + 20, int(round(big[5])) - 5
            colour = id_colours(np.array([int(big[1])]))[0].astype(int)
            assert np.abs(image[y1:y2, x1].astype(int) - colour).mean() < 40
    assert frames == 71
    assert list(out.parent.iterdir()) == [out]


def test_jpeg_frames_every_n_gif_and_side_by_side(cli, tmp_path):
    code, _, err = cli("render", TUD_RESULT.parent, "--data", TUD, "--out", tmp_path / "frames", "--every", "10",
                       "--quiet")
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "frames").iterdir()) == [f"{f:06d}.jpg" for f in range(1, 72, 10)]
    code, _, err = cli("render", TUD_RESULT, "--data", TUD, "--out", tmp_path / "clip.gif", "--frames", "10:14",
                       "--scale", "0.5", "--quiet")
    assert code == 0, err
    from PIL import Image

    with Image.open(tmp_path / "clip.gif") as gif:
        assert gif.n_frames == 5 and gif.size == (320, 240)
    other = tmp_path / "other" / "TUD-Campus.txt"
    other.parent.mkdir()
    shutil.copy(TUD_RESULT, other)
    images = dict(rendered_frames(TUD_RESULT, TUD, compare=other, frames_range=(5, 5)))
    assert images[5].shape == (480, 1280, 3)
    assert np.array_equal(images[5][:, :640][30:], images[5][:, 640:][30:])  # same tracks, titles differ


def test_render_is_byte_identical(tmp_path):
    a = render_results(TUD_RESULT, TUD, tmp_path / "a", frames_range=(1, 5), progress=False)
    b = render_results(TUD_RESULT, TUD, tmp_path / "b", frames_range=(1, 5), progress=False)
    assert [p.read_bytes() for p in sorted(a.iterdir())] == [p.read_bytes() for p in sorted(b.iterdir())]


def test_run_render_writes_one_video_per_sequence(cli, tmp_path):
    code, out, err = cli("run", "pipelines/kalman.yaml", "--data", TUD, "--out", tmp_path / "run", "--quiet",
                         "--render", tmp_path / "videos")
    assert code == 0, err
    video = tmp_path / "videos" / "TUD-Campus.mp4"
    assert int(cv2.VideoCapture(str(video)).get(cv2.CAP_PROP_FRAME_COUNT)) == 71
    assert (tmp_path / "run" / "mifkit-run.json").is_file()


def _no_output(path: Path) -> None:
    assert not path.exists()
    if path.parent.is_dir():
        assert not [p for p in path.parent.iterdir() if p.name.startswith(".")], list(path.parent.iterdir())


@pytest.mark.parametrize("case", ["frame_beyond", "box_outside", "negative_id", "missing_frame", "unwritable",
                                  "events_without_gt"])
def test_bad_input_is_one_line_and_leaves_no_output(cli, tmp_path, case):
    result, data, out = TUD_RESULT, TUD, tmp_path / "out" / "video.mp4"
    extra = []
    expect = ""
    if case in ("frame_beyond", "box_outside", "negative_id"):
        row = {"frame_beyond": "500,1,10,10,20,40,1,-1,-1,-1", "box_outside": "7,1,1200,700,50,90,1,-1,-1,-1",
               "negative_id": "7,-4,10,10,20,40,1,-1,-1,-1"}[case]
        result = tmp_path / "TUD-Campus.txt"
        result.write_text(TUD_RESULT.read_text() + row + "\n", encoding="utf-8")
        expect = f"{result}:{len(TUD_RESULT.read_text().splitlines()) + 1}:"
    elif case == "missing_frame":
        data = tmp_path / "TUD-Campus"
        shutil.copytree(TUD, data)
        (data / "img1" / "000040.jpg").unlink()
        expect = "000040.jpg"
    elif case == "unwritable":
        (tmp_path / "out").write_text("a file where the output folder should be")
        expect = "video.mp4"
    else:
        extra = ["--events"]
        expect = "--events"
    code, _, err = cli("render", result, "--data", data, "--out", out, "--quiet", *extra)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and err.startswith("mifkit: error:") and expect in err, err
    if case == "unwritable":
        assert (tmp_path / "out").is_file()
    else:
        _no_output(out)
