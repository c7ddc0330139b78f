"""Detection files: MOT det.txt, CSV with a header and JSON lines read identically; located errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from helpers import ROOT
from mifkit.errors import MifkitError
from mifkit.io.detections import check_frames, read_detection_file
from mifkit.io.mot import read_detections

DET = ROOT / "examples" / "data" / "TUD-Campus" / "det" / "det.txt"


def write_all_formats(table, folder):
    """The same detections as CSV (shuffled columns, an extra column), JSONL per detection and per frame."""
    rows = list(zip(table.frames.tolist(), table.boxes.tolist(), table.scores.tolist()))
    csv = ["score,x2,frame,source,y1,x1,y2"] + [f"{s!r},{b[2]!r},{f},cam,{b[1]!r},{b[0]!r},{b[3]!r}" for f, b, s in rows]
    (folder / "dets.csv").write_text("\n".join(csv) + "\n")
    (folder / "dets.jsonl").write_text("".join(json.dumps({"frame": f, "box": b, "score": s}) + "\n"
                                              for f, b, s in rows))
    per_frame = []
    for f in np.unique(table.frames).tolist():
        sel = table.frames == f
        per_frame.append(json.dumps({"frame": f, "boxes": table.boxes[sel].tolist(),
                                     "scores": table.scores[sel].tolist()}))
    (folder / "frames.ndjson").write_text("\n".join(per_frame) + "\n")
    return [folder / "dets.csv", folder / "dets.jsonl", folder / "frames.ndjson"]


def test_mot_csv_and_jsonl_read_back_identically(tmp_path):
    mot = read_detection_file(DET)
    ref = read_detections(DET)
    assert mot.format == "mot" and len(mot) == 322
    assert np.array_equal(mot.frames, ref.frames) and np.array_equal(mot.boxes, ref.boxes)
    for path, fmt in zip(write_all_formats(mot, tmp_path), ("csv", "jsonl", "jsonl")):
        other = read_detection_file(path)
        assert other.format == fmt
        assert np.array_equal(other.frames, mot.frames) and other.frames.dtype == np.int64
        assert np.array_equal(other.boxes, mot.boxes) and np.array_equal(other.scores, mot.scores)
    # every row's line points at its own line of the MOT file
    lines = DET.read_text().splitlines()
    for i in (0, 100, 321):
        assert int(float(lines[mot.lines[i] - 1].split(",")[0])) == mot.frames[i]


def test_auto_detection_by_content_and_explicit_format(tmp_path):
    (tmp_path / "a.txt").write_text("frame,x1,y1,x2,y2,score\n1,0,0,10,20,0.5\n")
    (tmp_path / "b.txt").write_text('{"frame": 1, "box": [0, 0, 10, 20], "score": 0.5}\n')
    (tmp_path / "c").write_text("1,-1,0,0,10,20,0.5\n")
    for name, fmt in (("a.txt", "csv"), ("b.txt", "jsonl"), ("c", "mot")):
        table = read_detection_file(tmp_path / name)
        assert table.format == fmt and table.boxes.tolist() == [[0.0, 0.0, 10.0, 20.0]]
    with pytest.raises(MifkitError, match="expected a header line"):
        read_detection_file(tmp_path / "c", format="csv")
    with pytest.raises(MifkitError, match="unknown detection format 'xml'"):
        read_detection_file(tmp_path / "c", format="xml")


def test_a_byte_order_mark_is_accepted_in_every_format(tmp_path):
    """Found by the fuzzer: a BOM before a MOT file's first frame number was a traceback (and made
    auto-detection take the file for a CSV header)."""
    texts = {"m.txt": "1,-1,0,0,10,20,0.5\n", "c.csv": "frame,x1,y1,x2,y2,score\n1,0,0,10,20,0.5\n",
             "j.jsonl": '{"frame": 1, "box": [0, 0, 10, 20], "score": 0.5}\n'}
    for name, text in texts.items():
        plain, marked = tmp_path / name, tmp_path / f"bom_{name}"
        plain.write_text(text, encoding="utf-8")
        marked.write_text(text, encoding="utf-8-sig")
        a, b = read_detection_file(plain), read_detection_file(marked)
        assert b.format == a.format and b.boxes.tolist() == a.boxes.tolist() == [[0.0, 0.0, 10.0, 20.0]]
        assert b.lines.tolist() == a.lines.tolist()
    assert read_detection_file(tmp_path / "bom_m.txt", format="mot").scores.tolist() == [0.5]


def test_class_column_keeps_people_only(tmp_path):
    (tmp_path / "d.csv").write_text("frame,x1,y1,x2,y2,score,class\n1,0,0,1,1,0.9,0\n1,0,0,2,2,0.8,person\n"
                                    "2,0,0,3,3,0.7,2\n2,0,0,4,4,0.6,Person\n3,0,0,5,5,0.5,car\n")
    table = read_detection_file(tmp_path / "d.csv")
    assert table.boxes[:, 2].tolist() == [1.0, 2.0, 4.0] and table.lines.tolist() == [2, 3, 5]
    (tmp_path / "e.jsonl").write_text('{"frame": 1, "boxes": [[0,0,1,1],[0,0,2,2]], "scores": [1, 1], '
                                      '"classes": [1, "person"]}\n{"frame": 2, "box": [0,0,3,3], "score": 1, '
                                      '"class": 0}\n')
    assert read_detection_file(tmp_path / "e.jsonl").boxes[:, 2].tolist() == [2.0, 3.0]


HEADER = "frame,x1,y1,x2,y2,score\n"


@pytest.mark.parametrize("name, text, line, message", [
    ("a.csv", HEADER + "1,0,0,10,10,0.5\n2,0,0,10,x,0.5\n", 3, "expected a number for the box coordinate, got 'x'"),
    ("b.csv", HEADER + "1,0,0,10,10,nan\n", 2, "the score is NaN or infinite"),
    ("c.csv", HEADER + "1,0,0,10,10,0.5\n\n1.5,0,0,10,10,0.5\n", 4, "the frame number is not an integer"),
    ("d.csv", HEADER + "0,0,0,10,10,0.5\n", 2, "frame numbers start at 1"),
    ("e.csv", HEADER + "1,20,0,10,10,0.5\n", 2, "x2 < x1"),
    ("f.csv", HEADER + "1,0,0,10,10\n", 2, "expected 6 columns like the header (line 1), got 5"),
    ("g.csv", "frame,x1,y1,x2,score\n", 1, "header lacks the column(s) y2"),
    ("h.csv", HEADER + "1,0,inf,10,10,0.5\n", 2, "a box coordinate is NaN or infinite"),
    ("i.jsonl", '{"frame": 1, "box": [0, 0, 10], "score": 1}\n', 1, "expected a box of 4 numbers"),
    ("j.jsonl", '{"frame": 1, "box": [0, 0, 10, 10], "score": 1}\n{"frame": 1, "box": [0, 0, "a", 10], "score": 1}\n',
     2, "expected a box of 4 numbers"),
    ("k.jsonl", '{"frame": 1, "box": [0, 0, 10, 10], "score": NaN}\n', 1, "the score is NaN or infinite"),
    ("l.jsonl", '{"frame": "1", "box": [0, 0, 10, 10], "score": 1}\n', 1, "expected an integer frame number"),
    ("m.jsonl", '{"frame": 0, "box": [0, 0, 10, 10], "score": 1}\n', 1, "frame numbers start at 1"),
    ("n.jsonl", '{"frame": 1, "boxes": [[0, 0, 10, 10]], "scores": []}\n', 1, "1 boxes but 0 scores"),
    ("o.jsonl", '{"frame": 1, "box": [0, 0, 10, 10], "score": 1\n', 1, "not valid JSON"),
    ("p.jsonl", '[{"frame": 1}]\n', 1, "expected a JSON object per line"),
    ("q.jsonl", '{"frame": 1, "box": [0, 10, 10, 5], "score": 1}\n', 1, "y2 < y1"),
    ("r.txt", "1,-1,0,0,10,10,0.5\n1,-1,0,0,10\n", 2, "expected at least 7 comma-separated columns"),
    ("s.csv", HEADER + "1,0,0,10,10,0.5,extra\n", 2, "expected 6 columns"),
    ("t.csv", "frame,x1,y1,x2,y2,score,class\n1,0,0,10,10,0.5,\n", 2, "the class is empty"),
    ("u.txt", "", 1, "the file is empty"),
])
def test_bad_rows_name_file_and_line(tmp_path, name, text, line, message):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(MifkitError) as err:
        read_detection_file(path)
    assert str(err.value).startswith(f"{path}:{line}: "), str(err.value)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_missing_file_and_header_only_csv(tmp_path):
    with pytest.raises(MifkitError, match="detection file not found"):
        read_detection_file(tmp_path / "none.csv")
    (tmp_path / "h.csv").write_text(HEADER)
    assert len(read_detection_file(tmp_path / "h.csv")) == 0


def test_check_frames_names_the_first_row_beyond_the_video(tmp_path):
    table = read_detection_file(DET)
    check_frames(table, 71, DET)  # the sequence's own length: fine
    with pytest.raises(MifkitError) as err:
        check_frames(table, 50, DET)
    first = int(np.argmax(table.frames > 50))
    assert str(err.value) == (f"{DET}:{table.lines[first]}: detection for frame 51, but the source has only 50 frames "
                              "(last detection frame 71)")
    (tmp_path / "x.jsonl").write_text('{"frame": 9, "box": [0, 0, 1, 1], "score": 1}\n'
                                      '{"frame": 3, "box": [0, 0, 1, 1], "score": 1}\n')
    with pytest.raises(MifkitError, match=r"x\.jsonl:1: detection for frame 9, but the source has only 5 frames"):
        check_frames(read_detection_file(tmp_path / "x.jsonl"), 5, tmp_path / "x.jsonl")
    check_frames(read_detections(DET), 0, DET)  # unknown length (a camera): nothing to check
