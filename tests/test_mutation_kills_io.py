"""mifkit.geometry and mifkit.io cases the other tests left open: IoU on boxes whose x and y
coordinates differ (the hand case in test_boundaries has square, diagonal boxes, so swapping x2 for
y2 went unseen), overlaps under one pixel, degenerate boxes, NMS chains, and the atomic writer's
error messages and stale-part rule. Each one was a surviving mutant of `scripts/mutation_testing.py`."""

from __future__ import annotations

import errno
import os

import numpy as np
import pytest

from mifkit.geometry import iou_matrix, nms, pair_iou
from mifkit.io import atomic
from mifkit.io.atomic import OutputError, atomic_write_text, remove_stale_parts

# No box is square and no box has x1 == y1 or x2 == y2: every coordinate index matters.
A = np.array([[1.0, 3.0, 7.0, 11.0],  # 6 x 8 = 48
              [20.0, 2.0, 24.0, 4.5]])  # 4 x 2.5 = 10
B = np.array([[4.0, 5.0, 10.0, 9.0],  # 6 x 4 = 24; with A0: 3 x 4 = 12
              [7.5, 3.0, 12.0, 11.0],  # right of A0 (gap 0.5), overlaps it in y
              [2.0, 11.5, 6.0, 13.0],  # below A0 (gap 0.5), overlaps it in x
              [23.5, 4.0, 30.0, 9.0]])  # with A1: 0.5 x 0.5 = 0.25
EXPECTED = np.array([
    [12 / (48 + 24 - 12), 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.25 / (10 + 6.5 * 5 - 0.25)],
])


def test_iou_of_rectangles_with_distinct_coordinates():
    np.testing.assert_allclose(iou_matrix(A, B), EXPECTED, rtol=1e-12, atol=0)
    np.testing.assert_allclose(iou_matrix(B, A), EXPECTED.T, rtol=1e-12, atol=0)
    ia, ib = (g.ravel() for g in np.meshgrid(np.arange(len(A)), np.arange(len(B)), indexing="ij"))
    np.testing.assert_allclose(pair_iou(A[ia], B[ib]), EXPECTED.ravel(), rtol=1e-12, atol=0)
    np.testing.assert_allclose(pair_iou(B[ib], A[ia]), EXPECTED.ravel(), rtol=1e-12, atol=0)


def test_iou_of_tiny_and_degenerate_boxes():
    tiny = np.array([[0.0, 0.0, 0.5, 0.4]])  # area 0.2 < 1
    half = np.array([[0.25, 0.0, 0.75, 0.4]])  # overlap 0.25 x 0.4 = 0.1 of union 0.3
    assert iou_matrix(tiny, half)[0, 0] == pytest.approx(1 / 3, rel=1e-12)
    assert pair_iou(tiny, half)[0] == pytest.approx(1 / 3, rel=1e-12)
    # Zero-area boxes have no union: IoU 0, not NaN, for both forms and in a mixed batch.
    point = np.array([[3.0, 3.0, 3.0, 3.0]])
    with np.errstate(all="raise"):
        assert iou_matrix(point, point).tolist() == [[0.0]]
        assert pair_iou(point, point).tolist() == [0.0]
        mixed = pair_iou(np.r_[point, tiny], np.r_[point, half])
    np.testing.assert_allclose(mixed, [0.0, 1 / 3], rtol=1e-12)


def test_nms_of_one_box_and_of_none():
    kept = nms(np.zeros((0, 4)), np.zeros(0), 0.5)
    assert kept.dtype == np.intp and kept.shape == (0,)
    assert nms(np.array([[0.0, 0.0, 2.0, 5.0]]), np.array([0.3]), 0.5).tolist() == [0]


def test_nms_suppression_is_kept_through_the_chain():
    boxes = np.array([[0, 0, 10, 20],  # 0: the best
                      [30, 0, 40, 20],  # 1: apart from all: kept
                      [1, 0, 11, 20],  # 2: overlaps 0 (IoU 9/11): removed
                      [2, 0, 12, 20],  # 3: overlaps 0 (8/12) and 2; removed by 0
                      [60, 0, 70, 20],  # 4: apart: kept after a removed box
                      [61, 0, 71, 20]], dtype=float)  # 5: overlaps 4: removed
    scores = np.array([0.9, 0.8, 0.7, 0.6, 0.5, 0.4])
    assert nms(boxes, scores, 0.5).tolist() == [0, 1, 4]


def _error(err, path):
    with pytest.raises(OutputError) as info:
        raise atomic._output_error(err, path)
    return info.value


def test_output_error_reasons(tmp_path):
    path = tmp_path / "SEQ.txt"
    e = _error(OSError(errno.ENOSPC, "No space left on device"), path)
    assert str(e) == f"{path}: cannot write output file: no space left on device"
    assert e.errno == errno.ENOSPC and e.file == str(path)
    assert str(_error(OSError(errno.EROFS, "x"), path)).endswith(": read-only file system")
    assert str(_error(OSError(errno.EISDIR, "x"), path)).endswith(": a folder is in the way")
    assert str(_error(OSError(errno.EACCES, "Permission denied"), path)).endswith(": Permission denied")
    assert str(_error(OSError("plain"), path)).endswith(": plain")  # no strerror: the message
    # ENOTDIR / EEXIST mean a file in the way only where the folder is missing.
    blocked = tmp_path / "afile" / "SEQ.txt"
    (tmp_path / "afile").write_text("")
    for code in (errno.ENOTDIR, errno.EEXIST):
        assert str(_error(OSError(code, "Not a directory"), blocked)).endswith(": a file is in the way of its folder")
        assert str(_error(OSError(code, "File exists"), path)).endswith(": File exists")
    assert str(_error(OSError(errno.EACCES, "denied"), blocked)).endswith(": denied")


def test_writing_onto_a_folder_or_under_a_file_says_which(tmp_path):
    (tmp_path / "SEQ.txt").mkdir()
    with pytest.raises(OutputError, match=r"SEQ.txt: cannot write output file: a folder is in the way$"):
        atomic_write_text(tmp_path / "SEQ.txt", "x")
    (tmp_path / "afile").write_text("")
    with pytest.raises(OutputError, match=r"cannot write output file: a file is in the way of its folder$"):
        atomic_write_text(tmp_path / "afile" / "SEQ.txt", "x")


def test_stale_parts_removed_are_returned_and_links_are_left(tmp_path):
    target = tmp_path / "SEQ.txt"
    stale = tmp_path / ".SEQ.txt.abcd1234.part"
    stale.write_text("half")
    elsewhere = tmp_path / "keep.txt"
    elsewhere.write_text("keep")
    link = tmp_path / ".SEQ.txt.zzzz9999.part"
    link.symlink_to(elsewhere)
    upper = tmp_path / ".SEQ.txt.abcd1234.PART"
    upper.write_text("not ours")
    assert remove_stale_parts(target) == [stale]
    assert not stale.exists() and link.is_symlink() and elsewhere.read_text() == "keep" and upper.exists()
    assert remove_stale_parts(tmp_path / "missing" / "SEQ.txt") == []  # no folder: nothing to do


def test_umask_without_proc(monkeypatch):
    real_open = open

    def no_proc(path, *args, **kwargs):
        if str(path).startswith("/proc/"):
            raise FileNotFoundError(errno.ENOENT, "no /proc", path)
        return real_open(path, *args, **kwargs)

    monkeypatch.setattr("builtins.open", no_proc)
    old = os.umask(0o037)
    try:
        assert atomic.current_umask() == 0o037
        assert os.umask(0o037) == 0o037  # left as it was
    finally:
        os.umask(old)


# ------------------------------------------------------------------------------------ seqinfo.ini

GOOD = {"name": "MOT17-02-FRCNN", "frameRate": "30", "seqLength": "600", "imWidth": "1920", "imHeight": "1080"}


def _seq(tmp_path, keys=None, *, text=None, images=()):
    seq = tmp_path / "MOT17-02-FRCNN"
    seq.mkdir()
    if text is None:
        text = "[Sequence]\n" + "".join(f"{k}={v}\n" for k, v in (GOOD if keys is None else keys).items())
    (seq / "seqinfo.ini").write_text(text, encoding="utf-8")
    for name in images:
        (seq / name).parent.mkdir(parents=True, exist_ok=True)
        (seq / name).write_bytes(b"")
    return seq


def test_seqinfo_values_and_defaults(tmp_path):
    from mifkit.io.mot import read_seqinfo

    seq = _seq(tmp_path, {**GOOD, "frameRate": "14.5", "imDir": "frames", "imExt": ".png"},
               images=["frames/000001.png"])
    info = read_seqinfo(seq)
    assert (info.name, info.frame_rate, info.length, info.width, info.height) == ("MOT17-02-FRCNN", 14.5, 600,
                                                                                    1920, 1080)
    assert isinstance(info.length, int) and isinstance(info.width, int) and isinstance(info.frame_rate, float)
    assert info.image_dir == seq / "frames" and info.image_ext == ".png" and info.detector == "FRCNN"


def test_seqinfo_defaults_and_limits_inclusive(tmp_path):
    from mifkit.io.mot import MAX_FRAME_RATE, MAX_IMAGE_SIDE, MAX_SEQ_LENGTH, read_seqinfo

    keys = {"frameRate": f"{MAX_FRAME_RATE:g}", "seqLength": str(MAX_SEQ_LENGTH), "imWidth": str(MAX_IMAGE_SIDE),
            "imHeight": str(MAX_IMAGE_SIDE)}  # no name, imDir, imExt: the folder's name, img1, .jpg
    seq = _seq(tmp_path, keys, images=["img1/000001.jpg"])
    info = read_seqinfo(seq)
    assert info.name == "MOT17-02-FRCNN" and info.image_dir == seq / "img1" and info.image_ext == ".jpg"
    assert (info.frame_rate, info.length, info.width) == (MAX_FRAME_RATE, MAX_SEQ_LENGTH, MAX_IMAGE_SIDE)
    # images of another extension do not count
    other = tmp_path / "other"
    other.mkdir()
    assert read_seqinfo(_seq(other, images=["img1/000001.png"])).image_dir is None
    nodet = tmp_path / "nodet"
    nodet.mkdir()
    assert read_seqinfo(_seq(nodet, {**GOOD, "name": "MOT17-02-X"})).detector is None


@pytest.mark.parametrize("change,message", [
    ({"seqLength": None}, "seqinfo.ini: seqLength: missing key"),
    ({"frameRate": "fast"}, "seqinfo.ini: frameRate: expected a number, got 'fast'"),
    ({"imWidth": "0"}, "seqinfo.ini: imWidth: expected a positive number, got '0'"),
    ({"imWidth": "-5"}, "seqinfo.ini: imWidth: expected a positive number, got '-5'"),
    ({"imHeight": "inf"}, "seqinfo.ini: imHeight: expected a positive number, got 'inf'"),
    ({"seqLength": "12.5"}, "seqinfo.ini: seqLength: expected a whole number, got '12.5'"),
    ({"seqLength": "1000001"}, "seqinfo.ini: seqLength: 1000001 is larger than the limit 1e+06"),
    ({"imWidth": "16385"}, "seqinfo.ini: imWidth: 16385 is larger than the limit 16384"),
    ({"frameRate": "1000.5"}, "seqinfo.ini: frameRate: 1000.5 is larger than the limit 1000"),
    ({"imDir": "../up"}, "seqinfo.ini: imDir: expected a sub-folder name like img1, got '../up': "
                         "contains a path separator"),
    ({"imExt": "jpg"}, "seqinfo.ini: imExt: expected a file extension like .jpg, got 'jpg'"),
    ({"name": "a/b"}, "seqinfo.ini: name: unsafe sequence name 'a/b': contains a path separator; expected a bare "
                      "file name like MOT17-05-FRCNN"),
])
def test_seqinfo_errors_name_the_key_and_what_was_expected(tmp_path, change, message):
    from mifkit.errors import MifkitError
    from mifkit.io.mot import read_seqinfo

    keys = {k: v for k, v in {**GOOD, **change}.items() if v is not None}
    seq = _seq(tmp_path, keys)
    with pytest.raises(MifkitError) as info:
        read_seqinfo(seq)
    assert str(info.value) == f"{seq}/{message}"


@pytest.mark.parametrize("text,message", [
    (None, "missing seqinfo.ini (expected [Sequence] with name, frameRate, seqLength, imWidth, imHeight)"),
    ("[Other]\nname=x\n", "missing [Sequence] section"),
    ("[Sequence]\nname=a\nname=b\n", "not a valid ini file: DuplicateOptionError"),
])
def test_seqinfo_file_errors(tmp_path, text, message):
    from mifkit.errors import MifkitError
    from mifkit.io.mot import read_seqinfo

    if text is None:
        seq = tmp_path / "empty"
        seq.mkdir()
    else:
        seq = _seq(tmp_path, text=text)
    with pytest.raises(MifkitError) as info:
        read_seqinfo(seq)
    assert info.value.message == message and info.value.file == str(seq / "seqinfo.ini")
    if text and "name=b" in text:
        assert info.value.line == 3


# ------------------------------------------------------------------------------ det, gt and results

def test_result_lines_round_once_sort_by_frame_then_id_and_never_print_minus_zero():
    from mifkit.io.mot import format_results

    assert format_results(np.zeros((0, 7))) == ""
    one = np.array([[3, 7, 0.1349, -0.001, 10.1349, 20.0, 0.123449]])
    assert format_results(one) == "3,7,0.13,0.00,10.00,20.00,0.1234,-1,-1,-1\n"
    # same frame: by id, not by x; w, h and score of -0.001 / -0.00001 print as zero
    rows = np.array([[5, 2, 1.0, 2.0, 1.0, 2.0, -0.00001],
                     [5, 1, 9.0, 8.0, 8.999, 7.999, 0.5],
                     [4, 9, 3.0, 3.0, 4.0, 4.0, 1.0]])
    assert format_results(rows).splitlines() == ["4,9,3.00,3.00,1.00,1.00,1.0000,-1,-1,-1",
                                                 "5,1,9.00,8.00,0.00,0.00,0.5000,-1,-1,-1",
                                                 "5,2,1.00,2.00,0.00,0.00,0.0000,-1,-1,-1"]


def test_gt_is_padded_or_cut_to_nine_columns(tmp_path):
    from mifkit.io.mot import read_gt

    (tmp_path / "six.txt").write_text("1,1,10,20,30,40\n")
    np.testing.assert_array_equal(read_gt(tmp_path / "six.txt"), [[1, 1, 10, 20, 30, 40, 1, 1, 1]])
    (tmp_path / "eight.txt").write_text("1,1,10,20,30,40,0,7\n")
    np.testing.assert_array_equal(read_gt(tmp_path / "eight.txt"), [[1, 1, 10, 20, 30, 40, 0, 7, 1]])
    (tmp_path / "ten.txt").write_text("1,1,10,20,30,40,0,7,0.5,9\n")
    np.testing.assert_array_equal(read_gt(tmp_path / "ten.txt"), [[1, 1, 10, 20, 30, 40, 0, 7, 0.5]])
    from mifkit.errors import MifkitError

    with pytest.raises(MifkitError, match=r"missing\.txt: ground-truth file gt/gt\.txt not found$"):
        read_gt(tmp_path / "missing.txt")
    (tmp_path / "five.txt").write_text("1,1,10,20,30\n")
    with pytest.raises(MifkitError, match=r"five\.txt:1: expected at least 6 comma-separated columns, got 5$"):
        read_gt(tmp_path / "five.txt")


@pytest.mark.parametrize("text,message", [
    ("1,-1,1,2,3,4,0.5\n\n2,-1,1,2,3\n", "3: expected at least 7 comma-separated columns, got 5"),
    ("1,-1,1,2,3,4,0.5\n1,-1,1,2,3,4,x\n", "2: expected a number, got 'x'"),
    ("1,-1,1,2,3,4,0.5\n1,-1,1,2,3,4,0.5,1\n", "2: expected 7 columns like the first row, got 8"),
    ("1,-1,1,2,3,4,0.5\n1,-1,1,2,nan,4,0.5\n", "2: NaN or infinite value"),
    ("1,-1,1,2,3,4,0.5,\n1\t-1\t1\t2\t3\t4\t0.5\n1,-1,1,2,3,4,inf\n", "3: NaN or infinite value"),
    ("\n", "1: no detections: the file is empty (expected rows frame, id, x, y, w, h, score)"),
    ("1,-1,1,2,3,4,0.5\n1.5,-1,1,2,3,4,0.5\n", "2: frame number is not an integer"),
    ("1,-1,1,2,3,4,0.5\n\n0,-1,1,2,3,4,0.5\n", "3: frame numbers start at 1"),
    ("1000001,-1,1,2,3,4,0.5\n", "1: frame number beyond 1000000 (MAX_SEQ_LENGTH)"),
    ("1,-1,1,2,-3,4,0.5\n", "1: negative box width"),
    ("1,-1,1,2,3,-4,0.5\n", "1: negative box height"),
    ("1,-1,1,-1000001,3,4,0.5\n", "1: box coordinate beyond 1e+06 pixels (MAX_COORDINATE)"),
    ("1,-1,1,2,3,4,-1000001\n", "1: score beyond +-1e+06 (MAX_ABS_SCORE)"),
])
def test_detection_file_errors_name_the_line(tmp_path, text, message):
    from mifkit.errors import MifkitError
    from mifkit.io.mot import read_detections

    path = tmp_path / "det.txt"
    path.write_text(text)
    with pytest.raises(MifkitError) as info:
        read_detections(path)
    assert str(info.value) == f"{path}:{message}"


def test_detections_at_the_limits_and_beyond_seq_length(tmp_path):
    from mifkit.errors import MifkitError
    from mifkit.io.mot import read_detections
    from mifkit.stages import SequenceInfo

    path = tmp_path / "det.txt"
    path.write_text("3,-1,1e6,2,0,0,1e6\n1,-1,-1e6,2,3,4,-1e6\n")
    table = read_detections(path)
    assert table.frames.tolist() == [1, 3] and table.frames.dtype == np.int64
    np.testing.assert_array_equal(table.boxes, [[-1e6, 2, -1e6 + 3, 6], [1e6, 2, 1e6, 2]])
    assert table.scores.tolist() == [-1e6, 1e6]
    seq = SequenceInfo("s", 25.0, 2, 640, 480)
    with pytest.raises(MifkitError) as info:
        read_detections(path, seq)
    assert str(info.value) == f"{path}:1: frame 3 is beyond seqLength 2 of seqinfo.ini"
    assert len(read_detections(path, SequenceInfo("s", 25.0, 3, 640, 480))) == 2
