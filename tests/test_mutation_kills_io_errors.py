"""mifkit.io's parsers and output checks, error by error: the whole message (file:line, key and
text) each bad input gives, and the edge rows the readers must keep. The other io tests match
messages by a fragment, so a dropped `file=`/`line=`, a wrong line number or a garbled text
survived mutation testing (scripts/mutation_testing.py io); each case here kills such mutants."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from mifkit.errors import MifkitError
from mifkit.io import paths
from mifkit.io.detections import check_frames, detect_format, read_detection_file
from mifkit.io.mot import (MAX_SEQ_LENGTH, DetectionTable, check_sequence_names, find_sequences, first_image_path,
                           format_results, read_detections, read_gt, read_seqinfo)
from mifkit.stages import SequenceInfo

ROW = '{"frame": 1, "box": [1, 2, 11, 32], "score": 0.9}'


def error_of(call, *args, **kwargs) -> str:
    with pytest.raises(MifkitError) as info:
        call(*args, **kwargs)
    return str(info.value)


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# ------------------------------------------------------------------------------------------ JSON lines

JSONL_ERRORS = [
    # (file text, line, message): the line is where the bad object is, never the first line by default
    ("[1, 2]\n", 1, "expected a JSON object per line, got list"),
    ("{bad\n", 1, "not valid JSON: Expecting property name enclosed in double quotes at column 2 "
                  "(a JSON array or pretty-printed JSON? expected one object per line)"),
    (ROW + "\n{bad\n", 2, "not valid JSON: Expecting property name enclosed in double quotes at column 2"),
    (ROW + "\n" + "[" * 100_000 + "\n", 2, "not valid JSON: nested too deeply"),
    (ROW + '\n{"frame": 2, "box": [1, 2, 3, 4], "score": 1, "boxes": [], "scores": []}\n', 2,
     "an object has either 'box' (one detection) or 'boxes' (one frame), not both"),
    (ROW + '\n{"frame": 2, "box": [1, 2, 3, 4]}\n', 2, "missing key 'score'"),
    (ROW + '\n{"box": [1, 2, 3, 4], "score": 1}\n', 2, "missing key 'frame'"),
    (ROW + '\n{"frame": 2, "boxes": [[1, 2, 3, 4]]}\n', 2, "missing key 'scores'"),
    (ROW + '\n{"frame": "2", "box": [1, 2, 3, 4], "score": 1}\n', 2, 'expected an integer frame number, got "2"'),
    # boxes a list, scores not: both must be lists (not just one of them)
    (ROW + '\n{"frame": 2, "boxes": [[1, 2, 3, 4]], "scores": 0.5}\n', 2, "'boxes' and 'scores' must be lists"),
    (ROW + '\n{"frame": 2, "boxes": [[1, 2, 3, 4], [5, 6, 7, 8]], "scores": [0.5]}\n', 2, "2 boxes but 1 scores"),
    # a list of classes of the wrong length (a list, so only the length check can refuse it)
    (ROW + '\n{"frame": 2, "boxes": [[1, 2, 3, 4]], "scores": [0.5], "classes": [0, 0]}\n', 2,
     "'classes' must be a list with one class per box"),
    (ROW + '\n{"frame": 2, "score": 1}\n', 2,
     "expected a 'box' and a 'score' (one detection) or 'boxes' and 'scores' (one frame)"),
    (ROW + '\n{"frame": 2, "box": [1, 2, 3], "score": 1}\n', 2,
     "expected a box of 4 numbers [x1, y1, x2, y2], got [1, 2, 3]"),
    (ROW + '\n{"frame": 2, "box": [1, 2, 3, 4], "score": "high"}\n', 2, 'expected a number for the score, got "high"'),
    (ROW + '\n{"frame": 2, "box": [1, 2, 3, 4], "score": 1, "class": true}\n', 2,
     "expected a class (0 or 'person'), got True"),
    (ROW + '\n{"frame": 2, "box": [1, 2, 3, 4], "score": 1, "class": {}}\n', 2,
     "expected a class (0 or 'person'), got {}"),
    (ROW + '\n{"frame": 2, "box": [1, 2, 3, 4], "score": 1, "class": 0.5}\n', 2,
     "expected an integer class, got 0.5"),
    (ROW + '\n{"frame": 2, "box": [1, 2, 3, 4], "score": 1, "class": Infinity}\n', 2,
     "expected an integer class, got inf"),
    (ROW + '\n{"frame": 2, "boxes": [[1, 2, 3, 4]], "scores": [1], "classes": [NaN]}\n', 2,
     "expected an integer class, got nan"),
]


@pytest.mark.parametrize("text, line, message", JSONL_ERRORS, ids=[m[:40] for _, _, m in JSONL_ERRORS])
def test_jsonl_error_messages_name_file_and_line(tmp_path, text, line, message):
    path = write(tmp_path, "dets.jsonl", text)
    assert error_of(read_detection_file, path) == f"{path}:{line}: {message}"


def test_jsonl_keeps_reading_after_blank_lines_and_filters_classes(tmp_path):
    path = write(tmp_path, "dets.jsonl", "\n".join([
        ROW,
        "",
        '{"frame": 2, "box": [5, 6, 15, 46], "score": 0.5, "class": "Person"}',
        '{"frame": 2, "box": [7, 6, 17, 46], "score": 0.4, "class": 2}',  # not a person: dropped
        "   ",
        '{"frame": 3, "boxes": [[1, 1, 2, 2], [3, 3, 4, 4]], "scores": [0.7, 0.6], "classes": [1, 0]}',
    ]) + "\n")
    table = read_detection_file(path)
    assert table.format == "jsonl" and table.path == path
    assert table.frames.tolist() == [1, 2, 3]
    assert table.boxes.tolist() == [[1, 2, 11, 32], [5, 6, 15, 46], [3, 3, 4, 4]]
    assert table.scores.tolist() == [0.9, 0.5, 0.6]
    assert table.lines.tolist() == [1, 3, 6]
    assert table.lines.dtype == np.int64 and table.frames.dtype == np.int64 and table.boxes.dtype == np.float64


def test_jsonl_without_any_class_keeps_every_box_and_empty_frames_are_fine(tmp_path):
    path = write(tmp_path, "dets.jsonl", ROW + '\n{"frame": 4, "boxes": [], "scores": []}\n')
    table = read_detection_file(path)
    assert table.frames.tolist() == [1] and table.lines.tolist() == [1]
    empty = read_detection_file(write(tmp_path, "none.jsonl", '{"frame": 4, "boxes": [], "scores": []}\n'))
    assert len(empty) == 0 and empty.boxes.shape == (0, 4)
    assert empty.lines.dtype == np.int64 and empty.scores.dtype == np.float64 and empty.frames.dtype == np.int64


# ------------------------------------------------------------------------------------------------- CSV

HEADER = "frame,x1,y1,x2,y2,score"
CSV_ERRORS = [
    ("7,frame,x1,y1,x2,y2,score\n", 1, "expected a header line frame,x1,y1,x2,y2,score[,class], got a row of "
                                       "numbers (MOT det.txt rows? use format mot)"),
    ("\nframe,x1,y1,score\n", 2, "header lacks the column(s) x2, y2; expected frame,x1,y1,x2,y2,score[,class] "
                                 "in any order"),
    (HEADER + ",score\n", 1, "column(s) score appear more than once in the header"),
    (HEADER + ",class,class\n", 1, "column(s) class appear more than once in the header"),
    (",\n", 1, "no header line: expected frame,x1,y1,x2,y2,score[,class]"),
    ("\n" + HEADER + "\n1,1,2,3,4,0.5\n1,1,2\n", 4, "expected 6 columns like the header (line 2), got 3"),
    (HEADER + "\n1,1,2,3,4,0.5\n1x,1,2,3,4,0.5\n", 3, "expected a number for the frame, got '1x'"),
    (HEADER + "\n1,1,2,3,4,0.5\n1,1,2,3y,4,0.5\n", 3, "expected a number for the box coordinate, got '3y'"),
    (HEADER + "\n1,1,2,3,4,0.5\n1,1,2,3,4,.5z\n", 3, "expected a number for the score, got '.5z'"),
    (HEADER + ",class\n1,1,2,3,4,0.5,0\n1,1,2,3,4,0.5, \n", 3,
     "the class is empty (expected 0 or 'person', or no class column)"),
    (HEADER + ",class\n1,1,2,3,4,0.5,0\n1,1,2,3,4,0.5,1.5\n", 3, "expected an integer class, got 1.5"),
    (HEADER + ",class\n1,1,2,3,4,0.5,inf\n", 2, "expected an integer class, got inf"),
]


@pytest.mark.parametrize("text, line, message", CSV_ERRORS, ids=[m[:40] for _, _, m in CSV_ERRORS])
def test_csv_error_messages_name_file_and_line(tmp_path, text, line, message):
    path = write(tmp_path, "dets.csv", text)
    assert error_of(read_detection_file, path) == f"{path}:{line}: {message}"


def test_csv_skips_rows_of_empty_cells_keeps_other_columns_and_people(tmp_path):
    path = write(tmp_path, "dets.csv", "note,score,y2,x2,y1,x1,frame,class,note\n"
                                      "a,0.5,30,10,2,1,2,person,b\n"
                                      " , , , , , , , , \n"
                                      "c,0.25,40,20,4,3,1,0,d\n"
                                      "e,0.125,40,20,4,3,1,3,f\n")
    table = read_detection_file(path)
    assert table.format == "csv"
    assert table.frames.tolist() == [1, 2]
    assert table.boxes.tolist() == [[3, 4, 20, 40], [1, 2, 10, 30]]
    assert table.scores.tolist() == [0.25, 0.5]
    assert table.lines.tolist() == [4, 2]


def test_csv_with_a_header_only_is_an_empty_table_with_typed_columns(tmp_path):
    for header in (HEADER, HEADER + ",class"):
        table = read_detection_file(write(tmp_path, "dets.csv", header + "\n"))
        assert len(table) == 0 and table.boxes.shape == (0, 4)
        assert table.lines.dtype == np.int64 and table.frames.dtype == np.int64


# ------------------------------------------------------------------------- row checks shared by csv and jsonl

@pytest.mark.parametrize("fmt", ["csv", "jsonl"])
def test_row_checks_name_the_bad_row(tmp_path, fmt):
    made = iter(range(100))

    def file_of(frame: str, box: list[str], score: str) -> Path:
        name = f"d{next(made)}"
        if fmt == "csv":
            return write(tmp_path, name + ".csv", f"{HEADER}\n1,1,2,3,4,0.5\n{frame},{','.join(box)},{score}\n")
        return write(tmp_path, name + ".jsonl", f'{ROW}\n{{"frame": {frame}, "box": [{", ".join(box)}], "score": {score}}}\n')

    nan = "nan" if fmt == "csv" else "NaN"
    cases = [
        (file_of(nan, ["1", "2", "3", "4"], "1"), "the frame number is NaN or infinite"),
        (file_of("1.5", ["1", "2", "3", "4"], "1"), "the frame number is not an integer (frame 1.5)"),
        (file_of("0", ["1", "2", "3", "4"], "1"), "frame numbers start at 1 (frame 0)"),
        (file_of("2", ["1", nan, "3", "4"], "1"), "a box coordinate is NaN or infinite"),
        (file_of("2", ["1", "2", "3", "4"], nan), "the score is NaN or infinite"),
        (file_of("2", ["5", "2", "3", "4"], "1"), "x2 < x1: boxes are x1, y1, x2, y2 (right edge before left edge)"),
        (file_of("2", ["1", "5", "3", "4"], "1"), "y2 < y1: boxes are x1, y1, x2, y2 (bottom edge above top edge)"),
    ]
    line = 3 if fmt == "csv" else 2
    for path, message in cases:
        assert error_of(read_detection_file, path) == f"{path}:{line}: {message}"
    # a zero-width, zero-height box is a box (x2 == x1 and y2 == y1 are allowed)
    table = read_detection_file(file_of("2", ["3", "4", "3", "4"], "1"))
    assert table.boxes[1].tolist() == [3, 4, 3, 4]


def test_format_detection_and_its_errors(tmp_path):
    p = Path("x")
    assert detect_format(p.with_suffix(".csv"), "1,2") == "csv"
    for suffix in (".jsonl", ".ndjson", ".json", ".JSONL"):
        assert detect_format(p.with_suffix(suffix), "frame") == "jsonl"
    assert detect_format(p.with_suffix(".CSV"), "1,2") == "csv"
    assert detect_format(p.with_suffix(".txt"), '\n {"frame": 1}') == "jsonl"
    assert detect_format(p.with_suffix(".txt"), "1\t-1,2") == "mot"
    assert detect_format(p.with_suffix(".txt"), "1, -1, 2") == "mot"
    assert detect_format(p.with_suffix(".txt"), "frame,1,2") == "csv"
    assert error_of(read_detection_file, tmp_path / "x.txt", format="xml") == \
        "format: unknown detection format 'xml'; expected one of auto, mot, csv, jsonl"
    empty = write(tmp_path, "e.txt", "\n  \n")
    assert error_of(read_detection_file, empty) == f"{empty}:1: no detections: the file is empty"


def test_mot_lines_follow_the_stable_frame_sort(tmp_path):
    # 300 rows in frames 3, 1, 2 repeating: a sort that is not stable reorders rows within a frame
    rows = [f"{(k % 3 + 2) % 3 + 1},-1,{k},0,10,20,{k / 1000:.3f}" for k in range(300)]
    path = write(tmp_path, "det.txt", "\n".join(rows[:150]) + "\n\n" + "\n".join(rows[150:]) + "\n")
    table = read_detection_file(path)
    assert table.format == "mot" and table.path == path
    file_lines = np.array([k + 1 if k < 150 else k + 2 for k in range(300)])
    frames = np.array([(k % 3 + 2) % 3 + 1 for k in range(300)])
    expect = np.concatenate([np.flatnonzero(frames == f) for f in (1, 2, 3)])
    assert table.lines.tolist() == file_lines[expect].tolist()
    assert table.boxes[:, 0].tolist() == expect.tolist()  # x is the row number: the detections in file order
    plain = read_detections(path)
    assert plain.boxes[:, 0].tolist() == expect.tolist()


def test_check_frames_names_the_first_row_beyond_in_file_order(tmp_path):
    table = read_detection_file(write(tmp_path, "d.csv", f"{HEADER}\n9,1,2,3,4,1\n5,1,2,3,4,1\n7,1,2,3,4,1\n"))
    assert table.lines.tolist() == [3, 4, 2]  # sorted by frame: 5, 7, 9
    assert error_of(check_frames, table, 6, table.path) == \
        f"{table.path}:2: detection for frame 9, but the source has only 6 frames (last detection frame 9)"
    assert error_of(check_frames, table, 8, "src") == \
        "src:2: detection for frame 9, but the source has only 8 frames (last detection frame 9)"
    check_frames(table, 9, "src")  # frame == n_frames is inside
    check_frames(table, 0, "src")  # unknown length: nothing to check
    plain = DetectionTable(table.frames, table.boxes, table.scores)  # no lines: the first row beyond, no line
    assert error_of(check_frames, plain, 6, "src") == \
        "src: detection for frame 7, but the source has only 6 frames (last detection frame 9)"


# ---------------------------------------------------------------------------------------- MOT det / gt / results

def test_det_txt_line_of_the_first_frame_beyond_seqlength(tmp_path):
    seq = SequenceInfo(name="S", frame_rate=25.0, length=5, width=640, height=480)
    path = write(tmp_path, "det.txt", "1,-1,1,2,3,4,1\n\n5,-1,1,2,3,4,1\n6,-1,1,2,3,4,1\n")
    assert error_of(read_detections, path, seq) == f"{path}:4: frame 6 is beyond seqLength 5 of seqinfo.ini"
    last = write(tmp_path, "last.txt", f"{MAX_SEQ_LENGTH},-1,1,2,3,4,1\n")  # the limit itself is allowed
    assert read_detections(last).frames.tolist() == [MAX_SEQ_LENGTH]
    over = write(tmp_path, "over.txt", f"1,-1,1,2,3,4,1\n{MAX_SEQ_LENGTH + 1},-1,1,2,3,4,1\n")
    assert error_of(read_detections, over) == f"{over}:2: frame number beyond {MAX_SEQ_LENGTH} (MAX_SEQ_LENGTH)"


def test_det_txt_with_a_comment_mark_is_refused_not_cut(tmp_path):
    path = write(tmp_path, "det.txt", "1,-1,1,2,3,4,1\n2,-1,1,2,3,4,0.5#,x\n")
    assert error_of(read_detections, path) == f"{path}:2: expected a number, got '0.5#'"


def test_gt_is_padded_to_nine_columns_and_cut_there(tmp_path):
    six = read_gt(write(tmp_path, "gt6.txt", "1,2,3,4,5,6\n"))
    assert six.tolist() == [[1, 2, 3, 4, 5, 6, 1, 1, 1]]
    nine = read_gt(write(tmp_path, "gt9.txt", "1,2,3,4,5,6,0,7,0.5\n"))
    assert nine.tolist() == [[1, 2, 3, 4, 5, 6, 0, 7, 0.5]]
    ten = read_gt(write(tmp_path, "gt10.txt", "1,2,3,4,5,6,0,7,0.5,9\n"))
    assert ten.tolist() == [[1, 2, 3, 4, 5, 6, 0, 7, 0.5]]


def test_result_lines_round_every_coordinate_to_two_decimals():
    rows = np.array([[2, 1, 10.004, 20.456, 30.123, 50.789, 0.98766],
                     [1, 3, -0.001, 0.5049, 7.25, 9.995, 0.5]])
    assert format_results(rows) == ("1,3,0.00,0.50,7.25,9.49,0.5000,-1,-1,-1\n"
                                    "2,1,10.00,20.46,20.12,30.33,0.9877,-1,-1,-1\n")


# --------------------------------------------------------------------------------------------- sequence folders

def _sequence(root: Path, name: str, ini_name: str | None = None, det: bool = True) -> Path:
    seq = root / name
    seq.mkdir(parents=True)
    if ini_name is not None:
        (seq / "seqinfo.ini").write_text(f"[Sequence]\nname={ini_name}\nframeRate=25\nseqLength=3\nimWidth=64\n"
                                         "imHeight=48\n", encoding="utf-8")
    if det:
        (seq / "det").mkdir()
        (seq / "det" / "det.txt").write_text("1,-1,1,2,3,4,1\n", encoding="utf-8")
    return seq


def test_find_sequences_takes_folders_with_seqinfo_or_det(tmp_path):
    a = _sequence(tmp_path, "B-seq", "B-seq", det=False)  # seqinfo.ini only
    b = _sequence(tmp_path, "A-seq", None, det=True)  # det/ only
    (tmp_path / "notes").mkdir()  # neither: not a sequence
    (tmp_path / "file.txt").write_text("x", encoding="utf-8")
    assert find_sequences(tmp_path) == [b, a]
    assert find_sequences(a) == [a] and find_sequences(b) == [b]
    assert error_of(find_sequences, tmp_path / "file.txt") == \
        f"{tmp_path / 'file.txt'}: expected a sequence folder or a folder of sequences"
    assert error_of(find_sequences, tmp_path / "notes") == \
        f"{tmp_path / 'notes'}: no sequences found: expected sub-folders with seqinfo.ini and det/det.txt"


def test_two_folders_with_one_sequence_name_are_refused(tmp_path):
    one = _sequence(tmp_path, "one", "SAME")
    two = _sequence(tmp_path, "two", "SAME")
    assert error_of(check_sequence_names, [one, two]) == (
        f"{two / 'seqinfo.ini'}: name: sequence name 'SAME' is used by two folders, {one} and {two}; "
        "each writes SAME.txt, so one result would overwrite the other")
    assert [i.name for i in check_sequence_names([one])] == ["SAME"]


def test_seqinfo_keys_are_read_by_their_exact_names(tmp_path):
    seq = tmp_path / "S"
    (seq / "pics").mkdir(parents=True)
    (seq / "pics" / "000002.png").write_bytes(b"x")
    (seq / "pics" / "000001.png").write_bytes(b"x")
    (seq / "seqinfo.ini").write_text("[Sequence]\nname=Given\nimDir=pics\nimExt=.png\nframeRate=12.5\nseqLength=1\n"
                                     "imWidth=1\nimHeight=1\n", encoding="utf-8")
    info = read_seqinfo(seq)
    assert (info.name, info.frame_rate, info.length, info.width, info.height) == ("Given", 12.5, 1, 1, 1)
    assert info.image_dir == seq / "pics" and info.image_ext == ".png"
    assert first_image_path(info) == seq / "pics" / "000001.png"
    (seq / "pics" / "000001.png").unlink()  # no frame-1 image: the first image in sorted order
    (seq / "pics" / "000003.png").write_bytes(b"x")
    assert first_image_path(info) == seq / "pics" / "000002.png"
    for key, raw, message in (("frameRate", "2.5", None), ("imWidth", "2.5", "expected a whole number, got '2.5'"),
                              ("imHeight", "2.5", "expected a whole number, got '2.5'"),
                              ("seqLength", "0", "expected a positive number, got '0'")):
        text = (seq / "seqinfo.ini").read_text(encoding="utf-8")
        (seq / "seqinfo.ini").write_text("\n".join(f"{key}={raw}" if line.startswith(key + "=") else line
                                                   for line in text.splitlines()) + "\n", encoding="utf-8")
        if message is None:
            assert read_seqinfo(seq).frame_rate == 2.5
        else:
            assert error_of(read_seqinfo, seq) == f"{seq / 'seqinfo.ini'}: {key}: {message}"
        (seq / "seqinfo.ini").write_text(text, encoding="utf-8")
    long_dir = "d" * 100 + "/x"
    (seq / "seqinfo.ini").write_text(f"[Sequence]\nname=S\nimDir={long_dir}\nframeRate=1\nseqLength=1\nimWidth=1\n"
                                     "imHeight=1\n", encoding="utf-8")
    assert error_of(read_seqinfo, seq) == (f"{seq / 'seqinfo.ini'}: imDir: expected a sub-folder name like img1, "
                                           f"got {long_dir[:80]!r}: contains a path separator")
    ext = ".j" + "p" * 100
    (seq / "seqinfo.ini").write_text(f"[Sequence]\nname=S\nimExt={ext}\nframeRate=1\nseqLength=1\nimWidth=1\n"
                                     "imHeight=1\n", encoding="utf-8")
    assert error_of(read_seqinfo, seq) == (f"{seq / 'seqinfo.ini'}: imExt: expected a file extension like .jpg, "
                                           f"got {ext[:80]!r}")


def test_a_frame_rate_below_one_is_positive(tmp_path):
    seq = tmp_path / "S"
    seq.mkdir()
    (seq / "seqinfo.ini").write_text("[Sequence]\nname=S\nframeRate=0.5\nseqLength=1\nimWidth=1\nimHeight=1\n",
                                     encoding="utf-8")
    assert read_seqinfo(seq).frame_rate == 0.5


# ------------------------------------------------------------------------------------------ names and outputs

NAME_PROBLEMS = [
    (3, "expected a string, got int"),
    (" ", "empty name"),
    (" a", "leading or trailing whitespace"),
    ("a\x00b", "contains a NUL character"),
    ("a\x1fb", "contains a control character"),
    ("a\x7fb", "contains a control character"),
    ("a/b", "contains a path separator"),
    ("a\\b", "contains a path separator"),
    ("a..b", "contains '..'"),
    (".a", "starts with '.' (hidden file)"),
    ("C:x", "is an absolute path"),
    ("z:x", "is an absolute path"),
    ("é" * 101, "longer than 200 bytes (MAX_NAME_BYTES)"),  # 202 bytes in 101 characters
]


@pytest.mark.parametrize("name, problem", NAME_PROBLEMS, ids=[p for _, p in NAME_PROBLEMS])
def test_name_problem_says_why(name, problem):
    assert paths.name_problem(name) == problem


def test_names_at_the_limits_are_safe():
    assert paths.name_problem("a" * 200) is None  # exactly MAX_NAME_BYTES
    assert paths.name_problem("a" * 201) == "longer than 200 bytes (MAX_NAME_BYTES)"
    assert paths.name_problem("a.b-c_1:2") is None  # a colon after the first character is no drive
    assert paths.name_problem("1:x") is None
    assert paths.check_name("MOT17-05-FRCNN") == "MOT17-05-FRCNN"


def test_check_name_shows_the_name_shortened_to_80_characters():
    suffix = "; expected a bare file name like MOT17-05-FRCNN"
    short = "/" + "a" * 76  # repr is 79 characters
    edge = "/" + "a" * 77  # repr is exactly 80: shown whole
    over = "/" + "a" * 78  # 81: cut to 77 and "..."
    assert error_of(paths.check_name, short, key="k") == f"k: unsafe sequence name {short!r}: contains a path separator{suffix}"
    assert error_of(paths.check_name, edge, file="f.ini") == \
        f"f.ini: unsafe sequence name {edge!r}: contains a path separator{suffix}"
    assert error_of(paths.check_name, over) == \
        f"unsafe sequence name {repr(over)[:77]}...: contains a path separator{suffix}"


def test_safe_output_path_refuses_suffixes_with_separators_and_names_outside(tmp_path):
    assert paths.safe_output_path(tmp_path, "S") == tmp_path / "S"
    assert paths.safe_output_path(tmp_path, "S", ".txt") == tmp_path / "S.txt"
    for suffix in ("/x", "\\x", "\x00", "a/b\\c"):
        with pytest.raises(ValueError, match="must not contain a separator") as info:
            paths.safe_output_path(tmp_path, "S", suffix)
        assert str(info.value) == f"suffix {suffix!r} must not contain a separator"
    assert paths.safe_output_path(tmp_path, "S", "..") == tmp_path / "S.."  # not a parent: one file name


def test_output_folder_checks_say_what_is_wrong(tmp_path):
    assert paths.check_output_dir(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    long_part = tmp_path / ("p" * 256)
    assert error_of(paths.check_output_dir, long_part) == \
        f"{str(long_part)[:117]}...: --out: a component of the output path is longer than 255 bytes"
    assert paths.check_output_dir(tmp_path / ("p" * 255)) == tmp_path / ("p" * 255)
    deep = Path("/" + "/".join(["d" * 200] * 21))  # over 4000 bytes, each part allowed
    assert error_of(paths.check_output_dir, deep, key="--to") == "--to: output path is too long"
    afile = tmp_path / "afile"
    afile.write_text("x", encoding="utf-8")
    assert error_of(paths.check_output_dir, afile) == \
        f"{afile}: --out: output folder is a file; expected a folder (or a path that can be created)"
    assert error_of(paths.check_output_dir, afile / "sub" / "x", key="--report") == (
        f"{afile / 'sub' / 'x'}: --report: output folder lies under the file {afile}; expected a folder "
        "(or a path that can be created)")


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_unwritable_output_folder_and_file(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    target = locked / "out.txt"
    target.write_text("x", encoding="utf-8")
    target.chmod(0o444)
    locked.chmod(0o555)
    try:
        assert error_of(paths.check_output_dir, locked / "sub") == \
            f"{locked / 'sub'}: --out: output folder is not writable: no write permission on {locked}"
        assert error_of(paths.check_output_file, target, key="--x").startswith(f"{target}: --x: output folder is")
    finally:
        locked.chmod(0o755)


def test_output_file_checks(tmp_path):
    assert error_of(paths.check_output_file, tmp_path, key="--report") == \
        f"{tmp_path}: --report: is a folder; expected a file name"
    assert error_of(paths.check_output_file, Path("x") / "..", key="--report") in (
        "x/..: --report: expected a file name", "x/..: --report: is a folder; expected a file name")
    assert paths.check_output_file(tmp_path / "new" / "page.html", key="--report") == tmp_path / "new" / "page.html"
    afile = tmp_path / "afile"
    afile.write_text("x", encoding="utf-8")
    assert error_of(paths.check_output_file, afile / "page.html", key="--report") == (
        f"{afile}: --report: output folder is a file; expected a folder (or a path that can be created)")
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:  # a bare file name: its folder is the current one
        assert paths.check_output_file(Path("page.html"), key="--report") == Path("page.html")
    finally:
        os.chdir(cwd)
    readonly = tmp_path / "ro.html"
    readonly.write_text("x", encoding="utf-8")
    readonly.chmod(0o444)  # the folder is writable: the atomic rename can replace it
    assert paths.check_output_file(readonly, key="--report") == readonly


def test_csv_and_jsonl_rows_keep_file_order_within_a_frame(tmp_path):
    # 300 rows in frames 3, 1, 2 repeating: a sort that is not stable reorders rows within a frame
    frames = [(k % 3 + 2) % 3 + 1 for k in range(300)]
    csv_path = write(tmp_path, "d.csv", HEADER + "\n" + "".join(f"{f},{k},0,{k + 5},10,0.5\n"
                                                                  for k, f in enumerate(frames)))
    jsonl_path = write(tmp_path, "d.jsonl", "".join(f'{{"frame": {f}, "box": [{k}, 0, {k + 5}, 10], "score": 0.5}}\n'
                                                    for k, f in enumerate(frames)))
    expect = np.concatenate([np.flatnonzero(np.array(frames) == f) for f in (1, 2, 3)])
    for path, first_line in ((csv_path, 2), (jsonl_path, 1)):
        table = read_detection_file(path)
        assert table.boxes[:, 0].tolist() == expect.tolist()
        assert table.lines.tolist() == (expect + first_line).tolist()


def test_two_duplicated_columns_are_both_named(tmp_path):
    path = write(tmp_path, "d.csv", HEADER + ",x1,score\n")
    assert error_of(read_detection_file, path) == f"{path}:1: column(s) score, x1 appear more than once in the header"


def test_check_frames_at_one_row_and_one_frame(tmp_path):
    one = read_detection_file(write(tmp_path, "d.csv", f"{HEADER}\n2,1,2,3,4,1\n"))
    assert error_of(check_frames, one, 1, "src") == \
        "src:2: detection for frame 2, but the source has only 1 frames (last detection frame 2)"


def test_det_txt_with_trailing_commas_reads_like_the_clean_file(tmp_path):
    clean = write(tmp_path, "clean.txt", "2,-1,5,6,10,20,0.5\n1,-1,1,2,3,4,0.9\n")
    trailing = write(tmp_path, "trailing.txt", "2,-1,5,6,10,20,0.5,\n1,-1,1,2,3,4,0.9,\n")  # the fast parser refuses it
    a, b = read_detections(clean), read_detections(trailing)
    assert b.frames.tolist() == a.frames.tolist() == [1, 2]
    assert b.boxes.tolist() == a.boxes.tolist() == [[1, 2, 4, 6], [5, 6, 15, 26]]
    assert b.scores.tolist() == a.scores.tolist() == [0.9, 0.5]
    assert b.boxes.dtype == np.float64 and b.frames.dtype == np.int64
    mixed = write(tmp_path, "mixed.txt", "1,-1,1,2,3,4,0.9,\n1,-1,1,2,3,4,0.9,-1,-1,-1,\n")
    assert error_of(read_detections, mixed) == f"{mixed}:2: expected 7 columns like the first row, got 10"


def test_preflight_finds_a_frame_beyond_seqlength_in_a_later_sequence(tmp_path):
    from mifkit.io.mot import preflight_sequences

    good = _sequence(tmp_path, "A", "A")
    bad = _sequence(tmp_path, "B", "B")
    (bad / "det" / "det.txt").write_text("1,-1,1,2,3,4,1\n4,-1,1,2,3,4,1\n", encoding="utf-8")  # seqLength=3
    assert error_of(preflight_sequences, [good, bad]) == \
        f"{bad / 'det' / 'det.txt'}:2: frame 4 is beyond seqLength 3 of seqinfo.ini"


def test_an_ini_line_without_a_value_is_a_located_error(tmp_path):
    seq = _sequence(tmp_path, "S", "S")
    ini = seq / "seqinfo.ini"
    ini.write_text(ini.read_text(encoding="utf-8") + "novalue\n", encoding="utf-8")  # configparser: no lineno
    assert error_of(read_seqinfo, seq) == f"{ini}: not a valid ini file: ParsingError"


def _path_of_bytes(root: Path, total: int) -> Path:
    """A path under root whose absolute form is exactly `total` bytes, every part under 255 bytes."""
    path = Path(os.path.abspath(root))
    while len(os.fsencode(path)) < total:
        room = total - len(os.fsencode(path)) - 1  # one byte for the separator
        path = path / ("d" * min(200, room) if room > 0 else "d")
    assert len(os.fsencode(path)) == total
    return path


def test_output_path_length_limit_is_4000_bytes_inclusive(tmp_path):
    at_limit = _path_of_bytes(tmp_path, 4000)
    assert paths.check_output_dir(at_limit) == at_limit
    over = _path_of_bytes(tmp_path, 4001)
    assert error_of(paths.check_output_dir, over) == "--out: output path is too long"


def test_short_keeps_120_characters_and_cuts_121():
    assert paths._short(Path("a" * 120)) == "a" * 120
    assert paths._short(Path("a" * 121)) == "a" * 117 + "..."
    # in a message: 34 + 86 characters, the 86 three-byte characters one 258-byte part
    exact = Path("a" * 33) / ("\u20ac" * 86)
    assert len(str(exact)) == 120
    assert error_of(paths.check_output_dir, exact) == \
        f"{exact}: --out: a component of the output path is longer than 255 bytes"


def test_an_unreadable_first_image_names_the_image_and_the_error(tmp_path):
    images = tmp_path / "img1"
    images.mkdir()
    bad = images / "000001.jpg"
    bad.write_bytes(b"not an image")
    seq = SequenceInfo(name="S", frame_rate=25.0, length=1, width=64, height=48, image_dir=images)
    from mifkit.io.mot import check_image_size
    assert error_of(check_image_size, seq) == f"{bad}: cannot read image: UnidentifiedImageError"
