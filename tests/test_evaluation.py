"""Behaviour of mifkit.evaluation on small generated MOTChallenge data."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mifkit.errors import MifkitError
from mifkit.evaluation import COMBINED, evaluate, format_table, write_json

FRAMES = 20


def box(obj: int, frame: int) -> tuple[float, float, float, float]:
    """Well separated, slowly moving boxes (no two objects ever overlap)."""
    return (100.0 + 300.0 * obj + 2.0 * frame, 200.0 + 0.5 * frame, 60.0, 150.0)


def gt_rows(objects=(1, 2), frames=FRAMES, cls=1, flag=1):
    return [(f, o, *box(o, f), flag, cls, 1.0) for f in range(1, frames + 1) for o in objects]


def make_seq(root: Path, name: str, rows, length: int = FRAMES, with_gt: bool = True) -> Path:
    folder = root / name
    (folder / "gt").mkdir(parents=True)
    (folder / "seqinfo.ini").write_text(
        f"[Sequence]\nname={name}\nimDir=img1\nframeRate=30\nseqLength={length}\n"
        f"imWidth=1920\nimHeight=1080\nimExt=.jpg\n")
    if with_gt:
        (folder / "gt" / "gt.txt").write_text("".join(",".join(str(v) for v in r) + "\n" for r in rows))
    return folder


def write_results(results: Path, name: str, rows) -> Path:
    """rows: (frame, id, x, y, w, h); written in the MOTChallenge result format."""
    results.mkdir(parents=True, exist_ok=True)
    path = results / f"{name}.txt"
    path.write_text("".join(f"{f},{i},{x},{y},{w},{h},1,-1,-1,-1\n" for f, i, x, y, w, h in rows))
    return path


def perfect(rows):
    return [(r[0], r[1], *r[2:6]) for r in rows]


@pytest.fixture
def dirs(tmp_path):
    return tmp_path / "gt", tmp_path / "results"


def test_perfect_tracker_scores_100(dirs):
    gt, res = dirs
    rows = gt_rows()
    make_seq(gt, "MOT17-90-SYN", rows)
    write_results(res, "MOT17-90-SYN", perfect(rows))
    out = evaluate(res, gt)
    assert list(out) == ["MOT17-90-SYN", COMBINED]
    c = out[COMBINED]
    for key in ("MOTA", "IDF1", "HOTA", "DetA", "AssA", "IDP", "IDR", "Recall", "Precision", "MOTP"):
        assert c[key] == pytest.approx(100.0, abs=1e-9), key
    assert (c["IDSW"], c["FP"], c["FN"], c["Frag"], c["MT"], c["ML"]) == (0, 0, 0, 0, 2, 0)
    assert c["TP"] == c["GT_Dets"] == len(rows)
    for key in ("IDSW", "FP", "FN", "Frag", "MT", "ML", "TP", "IDTP", "GT_IDs"):
        assert type(c[key]) is int, key
    assert out["MOT17-90-SYN"] == c  # one sequence: COMBINED is that sequence


def test_one_identity_switch(dirs):
    gt, res = dirs
    rows = gt_rows()
    make_seq(gt, "MOT17-90-SYN", rows)
    tracked = [(f, 7 if (o == 1 and f > 10) else o, x, y, w, h) for f, o, x, y, w, h in perfect(rows)]
    write_results(res, "MOT17-90-SYN", tracked)
    c = evaluate(res, gt)[COMBINED]
    assert c["IDSW"] == 1
    assert c["IDF1"] < 100.0
    assert c["IDF1"] == pytest.approx(100.0 * 30 / 40)  # IDTP 30 of 40 gt / 40 tracker boxes
    assert c["MOTA"] == pytest.approx(100.0 * (40 - 1) / 40)
    assert c["HOTA"] < 100.0 and c["DetA"] == pytest.approx(100.0)


def test_two_tracks_exchanging_identities_is_two_switches(dirs):
    gt, res = dirs
    rows = gt_rows()
    make_seq(gt, "MOT17-90-SYN", rows)
    tracked = [(f, (3 - o) if f > 10 else o, x, y, w, h) for f, o, x, y, w, h in perfect(rows)]
    write_results(res, "MOT17-90-SYN", tracked)
    c = evaluate(res, gt)[COMBINED]
    assert c["IDSW"] == 2
    assert c["IDF1"] == pytest.approx(50.0)


def test_missing_result_file_is_named(dirs):
    gt, res = dirs
    make_seq(gt, "SEQ-A", gt_rows(cls=-1))
    make_seq(gt, "SEQ-B", gt_rows(cls=-1))
    write_results(res, "SEQ-A", perfect(gt_rows()))
    with pytest.raises(MifkitError) as info:
        evaluate(res, gt)
    assert "SEQ-B.txt" in str(info.value) and "SEQ-A.txt" not in str(info.value)
    # restricting the set to the sequence that has results works
    out = evaluate(res, gt, sequences=["SEQ-A"])
    assert list(out) == ["SEQ-A", COMBINED]


def test_empty_result_file_is_all_misses(dirs):
    gt, res = dirs
    rows = gt_rows()
    make_seq(gt, "MOT17-90-SYN", rows)
    res.mkdir()
    (res / "MOT17-90-SYN.txt").write_text("")
    c = evaluate(res, gt)[COMBINED]
    assert c["MOTA"] <= 0
    assert c["FN"] == len(rows)
    assert (c["FP"], c["TP"], c["IDSW"], c["ML"]) == (0, 0, 0, 2)
    assert c["HOTA"] == 0.0 and c["IDF1"] == 0.0


@pytest.mark.parametrize("line, fragment", [
    ("2,1,abc,200,60,150,1,-1,-1,-1", "x (column 3) is not a number"),
    ("2,1,100,200,60", "at least 7"),
    ("2,1,100,200,60,150", "found 6"),
    ("0,1,100,200,60,150,1,-1,-1,-1", "frame must be an integer from 1 to 20"),
    ("21,1,100,200,60,150,1,-1,-1,-1", "frame must be an integer from 1 to 20"),
    ("2.5,1,100,200,60,150,1,-1,-1,-1", "frame must be an integer"),
    ("2,-4,100,200,60,150,1,-1,-1,-1", "track id must be a non-negative integer"),
    ("2,1,100,200,nan,150,1,-1,-1,-1", "not finite"),
    ("2,1,100,200,-60,150,1,-1,-1,-1", "must not be negative"),
    ("2,1,100,200,60,150,1,3,-1,-1", "class (column 8)"),
    ("2,2,900,200,60,150,1,-1,-1,-1", "track id 2 appears twice in frame 2 (first on line 2)"),
])
def test_malformed_result_row_names_file_and_line(dirs, line, fragment):
    gt, res = dirs
    make_seq(gt, "MOT17-90-SYN", gt_rows())
    res.mkdir()
    path = res / "MOT17-90-SYN.txt"
    path.write_text("1,1,100,200,60,150,1,-1,-1,-1\n2,2,100,200,60,150,1,-1,-1,-1\n" + line + "\n"
                    "3,1,100,200,60,150,1,-1,-1,-1\n")
    with pytest.raises(MifkitError) as info:
        evaluate(res, gt)
    err = info.value
    assert err.file == str(path) and err.line == 3
    assert str(err).startswith(f"{path}:3: ")
    assert fragment in str(err)


def test_lenient_formatting_gives_same_figures(dirs):
    gt, res = dirs
    rows = gt_rows()
    make_seq(gt, "MOT17-90-SYN", rows)
    lines = [f"{f}, {i}.0, {x}, {y}, {w}, {h}, 1, -1, -1, -1," for f, i, x, y, w, h in perfect(rows)]
    res.mkdir()
    (res / "MOT17-90-SYN.txt").write_bytes(("\ufeff" + "\r\n".join(lines[:5]) + "\r\n\r\n"
                                            + "\r\n".join(lines[5:]) + "\r\n\r\n").encode("utf-8"))
    messy = evaluate(res, gt)
    write_results(res, "MOT17-90-SYN", perfect(rows))
    assert evaluate(res, gt) == messy


def test_gt_folder_without_sequences(tmp_path):
    (tmp_path / "gt" / "nothing-here").mkdir(parents=True)
    (tmp_path / "results").mkdir()
    with pytest.raises(MifkitError) as info:
        evaluate(tmp_path / "results", tmp_path / "gt")
    assert info.value.file == str(tmp_path / "gt")
    assert "no ground truth" in str(info.value)


def test_missing_folders_are_user_errors(dirs):
    gt, res = dirs
    make_seq(gt, "MOT17-90-SYN", gt_rows())
    with pytest.raises(MifkitError, match="results folder not found"):
        evaluate(res, gt)
    res.mkdir()
    with pytest.raises(MifkitError, match="ground-truth folder not found"):
        evaluate(res, gt / "absent")


def test_single_sequence_folder_and_sequences_without_gt(dirs):
    gt, res = dirs
    rows = gt_rows()
    seq = make_seq(gt, "MOT17-90-SYN", rows)
    make_seq(gt, "MOT17-91-SYN", [], with_gt=False)  # a test sequence: no gt, skipped
    write_results(res, "MOT17-90-SYN", perfect(rows))
    write_results(res, "unrelated", [])  # results without gt are ignored
    assert list(evaluate(res, gt)) == ["MOT17-90-SYN", COMBINED]
    assert evaluate(res, seq) == evaluate(res, gt)
    with pytest.raises(MifkitError, match="without gt/gt.txt"):
        evaluate(res, gt / "MOT17-91-SYN")


def test_unknown_selected_sequence(dirs):
    gt, res = dirs
    make_seq(gt, "MOT17-90-SYN", gt_rows())
    write_results(res, "MOT17-90-SYN", [])
    with pytest.raises(MifkitError) as info:
        evaluate(res, gt, sequences=["MOT17-90-SYN", "MOT17-99-XX"])
    assert "MOT17-99-XX" in str(info.value) and info.value.key == "sequences"


def test_bad_seqinfo(dirs):
    gt, res = dirs
    seq = make_seq(gt, "MOT17-90-SYN", gt_rows())
    (seq / "seqinfo.ini").write_text("[Sequence]\nname=MOT17-90-SYN\nseqLength=twenty\n")
    res.mkdir()
    with pytest.raises(MifkitError) as info:
        evaluate(res, gt)
    assert info.value.file == str(seq / "seqinfo.ini") and info.value.key == "seqLength"


def test_mot15_style_gt_without_classes(dirs):
    # gt with class -1 (MOT15 style): evaluated without class filtering, only flag-0 rows dropped.
    gt, res = dirs
    rows = gt_rows(cls=-1) + [(5, 9, 900.0, 900.0, 50.0, 100.0, 0, -1, -1)]
    make_seq(gt, "MyCampus", rows)
    write_results(res, "MyCampus", perfect(gt_rows()))
    c = evaluate(res, gt)[COMBINED]
    assert c["MOTA"] == pytest.approx(100.0) and c["HOTA"] == pytest.approx(100.0)
    assert c["GT_Dets"] == 2 * FRAMES


def test_mot17_name_with_classless_gt_is_a_user_error(dirs):
    gt, res = dirs
    make_seq(gt, "MOT17-90-SYN", gt_rows(cls=-1))
    write_results(res, "MOT17-90-SYN", perfect(gt_rows()))
    with pytest.raises(MifkitError, match="invalid gt classes"):
        evaluate(res, gt)


def test_distractors_and_zero_marked_gt(dirs):
    # A static person (class 7) is a distractor: a tracker box on it is neither TP nor FP.
    # A pedestrian marked consider=0 is not counted as a miss. A car (class 3) box is an FP.
    gt, res = dirs
    extra_gt = [(f, 20, 50.0, 700.0, 40.0, 100.0, 0, 7, 1.0) for f in range(1, 6)]
    extra_gt += [(f, 21, 1500.0, 700.0, 40.0, 100.0, 0, 1, 0.1) for f in range(1, 6)]
    extra_gt += [(f, 22, 1700.0, 900.0, 120.0, 60.0, 0, 3, 1.0) for f in range(1, 3)]
    rows = gt_rows() + extra_gt
    make_seq(gt, "MOT17-90-SYN", rows)
    tracked = perfect(gt_rows()) + [(f, 50, 50.0, 700.0, 40.0, 100.0) for f in range(1, 6)]
    tracked += [(f, 51, 1700.0, 900.0, 120.0, 60.0) for f in range(1, 3)]
    write_results(res, "MOT17-90-SYN", tracked)
    c = evaluate(res, gt)[COMBINED]
    assert (c["FP"], c["FN"], c["TP"]) == (2, 0, 2 * FRAMES)
    assert c["GT_Dets"] == 2 * FRAMES


def test_mot20_treats_non_mot_vehicles_as_distractors(dirs):
    gt, res = dirs
    vehicle = [(f, 30, 1500.0, 600.0, 200.0, 100.0, 0, 6, 1.0) for f in range(1, 4)]
    tracked = perfect(gt_rows()) + [(f, 60, 1500.0, 600.0, 200.0, 100.0) for f in range(1, 4)]
    for name in ("MOT20-90", "MOT17-90-SYN"):
        make_seq(gt, name, gt_rows() + vehicle)
        write_results(res, name, tracked)
    out = evaluate(res, gt)
    assert out["MOT20-90"]["FP"] == 0
    assert out["MOT17-90-SYN"]["FP"] == 3
    assert out[COMBINED]["FP"] == 3 and out[COMBINED]["TP"] == 4 * FRAMES


def test_combined_over_sequences(dirs):
    gt, res = dirs
    rows = gt_rows()
    for name in ("MOT17-90-SYN", "MOT17-91-SYN"):
        make_seq(gt, name, rows)
    write_results(res, "MOT17-90-SYN", perfect(rows))
    write_results(res, "MOT17-91-SYN", [])
    out = evaluate(res, gt)
    assert list(out) == ["MOT17-90-SYN", "MOT17-91-SYN", COMBINED]
    assert out[COMBINED]["MOTA"] == pytest.approx(50.0)
    assert out[COMBINED]["FN"] == len(rows) and out[COMBINED]["TP"] == len(rows)
    assert evaluate(res, gt, jobs=2) == out


def test_evaluate_prints_nothing(dirs, capfd):
    gt, res = dirs
    rows = gt_rows()
    make_seq(gt, "MOT17-90-SYN", rows)
    write_results(res, "MOT17-90-SYN", perfect(rows))
    capfd.readouterr()
    evaluate(res, gt)
    evaluate(res, gt, jobs=2)
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_bad_jobs(dirs):
    gt, res = dirs
    with pytest.raises(MifkitError, match="jobs"):
        evaluate(res, gt, jobs=0)


SAMPLE = {
    "MOT17-90-SYN": {"HOTA": 61.904462485, "MOTA": 64.4, "IDF1": 71.2, "IDSW": 3, "FP": 10, "FN": 1234},
    "B-seq": {"HOTA": 5.0, "MOTA": -12.345, "IDF1": 0.0, "IDSW": 0, "FP": 0, "FN": 7},
    COMBINED: {"HOTA": 50.0, "MOTA": 60.0, "IDF1": 70.0, "IDSW": 3, "FP": 10, "FN": 1241},
}


def test_format_table():
    text = format_table(SAMPLE)
    lines = text.splitlines()
    assert lines[0].split()[:4] == ["Sequence", "HOTA", "DetA", "AssA"]
    rows = [line for line in lines if line and not set(line) <= {"-", " "}]
    assert [r.split()[0] for r in rows] == ["Sequence", "MOT17-90-SYN", "B-seq", COMBINED]
    cells = rows[1].split()
    header = rows[0].split()
    assert cells[header.index("HOTA")] == "61.90" and cells[header.index("FN")] == "1234"
    assert cells[header.index("DetA")] == "-"  # absent keys
    assert rows[2].split()[header.index("MOTA")] == "-12.35"
    # right-aligned columns: every row ends at the same column
    assert len({len(r) for r in rows}) == 1


def test_write_json(tmp_path):
    path = tmp_path / "out" / "metrics.json"
    write_json(SAMPLE, path)
    text = path.read_text()
    data = json.loads(text)
    assert data["MOT17-90-SYN"]["HOTA"] == 61.904462
    assert data[COMBINED]["FN"] == 1241 and isinstance(data[COMBINED]["FN"], int)
    assert list(data) == sorted(data) and list(data["B-seq"]) == sorted(data["B-seq"])
    assert text.endswith("\n")
    write_json(SAMPLE, path)
    assert path.read_text() == text
    assert [p.name for p in path.parent.iterdir()] == ["metrics.json"]  # no temp file left


def test_write_json_of_real_results(dirs, tmp_path):
    gt, res = dirs
    rows = gt_rows()
    make_seq(gt, "MOT17-90-SYN", rows)
    write_results(res, "MOT17-90-SYN", perfect(rows))
    out = evaluate(res, gt)
    path = tmp_path / "m.json"
    write_json(out, path)
    data = json.loads(path.read_text())
    assert data[COMBINED]["MOTA"] == 100.0 and data[COMBINED]["IDSW"] == 0
    assert set(data) == {"MOT17-90-SYN", COMBINED}
