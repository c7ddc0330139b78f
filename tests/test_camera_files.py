"""Camera-motion files: the GMC text format, strict reading, byte-identical atomic writing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mifkit.camera.files import (
    ablation_first_frame,
    camera_motion_filename,
    find_camera_motion,
    format_camera_motion,
    read_camera_motion,
    write_camera_motion,
)
from mifkit.errors import MifkitError

DATA = Path(__file__).parent / "data" / "camera"
IDENTITY_LINE = "0\t1.000000\t0.000000\t0.000000\t0.000000\t1.000000\t0.000000\t\n"


def random_warps(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    warps = np.tile(np.eye(2, 3), (n, 1, 1))
    warps[1:] += rng.normal(scale=[[0.01, 0.01, 5.0], [0.01, 0.01, 5.0]], size=(n - 1, 2, 3))
    return warps


@pytest.mark.parametrize("name, expected", [
    ("MOT17-05-FRCNN", "GMC-MOT17-05.txt"),
    ("MOT17-05-DPM", "GMC-MOT17-05.txt"),
    ("MOT17-13-SDP", "GMC-MOT17-13.txt"),
    ("MOT17-05", "GMC-MOT17-05.txt"),
    ("TUD-Campus", "GMC-TUD-Campus.txt"),
    ("MOT20-01", "GMC-MOT20-01.txt"),
    ("MOT17-05-FRCNN-extra", "GMC-MOT17-05-FRCNN-extra.txt"),  # the suffix only counts at the end
])
def test_camera_motion_filename(name, expected):
    assert camera_motion_filename(name) == expected


@pytest.mark.parametrize("name", ["", "  ", "data/MOT17-05-FRCNN", "..\\x"])
def test_camera_motion_filename_rejects_paths(name):
    with pytest.raises(MifkitError):
        camera_motion_filename(name)


def test_read_fixture_values():
    warps = read_camera_motion(DATA / "GMC-MOT17-05.txt")
    assert warps.shape == (2, 2, 3) and warps.dtype == np.float64
    np.testing.assert_array_equal(warps[0], np.eye(2, 3))
    np.testing.assert_array_equal(warps[1], [[1.004654, -0.003387, 2.570496], [0.003387, 1.004654, -2.006500]])


@pytest.mark.parametrize("fixture", ["GMC-MOT17-05.txt", "GMC-MOT17-04.txt"])
def test_reading_and_rewriting_a_shared_file_is_byte_identical(tmp_path, fixture):
    original = (DATA / fixture).read_bytes()
    out = write_camera_motion(tmp_path / fixture, read_camera_motion(DATA / fixture))
    assert out.read_bytes() == original


def test_round_trip_write_read_write(tmp_path):
    warps = random_warps(50)
    a = write_camera_motion(tmp_path / "a" / "GMC-X.txt", warps)  # creates the folder
    back = read_camera_motion(a)
    np.testing.assert_allclose(back, warps, atol=5e-7)  # 6 decimals
    b = write_camera_motion(tmp_path / "GMC-Y.txt", back)
    c = write_camera_motion(tmp_path / "GMC-Z.txt", warps)
    assert a.read_bytes() == b.read_bytes() == c.read_bytes()


def test_written_format(tmp_path):
    warps = np.stack([np.eye(2, 3), [[1.0, -1e-8, -3.25], [1e-8, 1.0, 1234.5678915]]])
    text = write_camera_motion(tmp_path / "GMC-A.txt", warps).read_text()
    assert text == IDENTITY_LINE + "1\t1.000000\t-0.000000\t-3.250000\t0.000000\t1.000000\t1234.567892\t\n"
    assert [p.name for p in tmp_path.iterdir()] == ["GMC-A.txt"]  # no temporary file left behind


def test_write_rejects_bad_input(tmp_path):
    with pytest.raises(ValueError):
        write_camera_motion(tmp_path / "a.txt", np.zeros((3, 3, 3)))
    bad = random_warps(4)
    bad[2, 1, 2] = np.nan
    with pytest.raises(ValueError, match="warp 2"):
        format_camera_motion(bad)
    assert not (tmp_path / "a.txt").exists()


GOOD = "1\t1.0\t0.0\t2.0\t0.0\t1.0\t-1.0\t\n"


@pytest.mark.parametrize("second_line, bad_line, message", [
    ("1\t1.0\t0.0\t2.0\t0.0\t1.0\t\n", 2, "found 6"),  # a column missing
    ("1\t1.0\t0.0\t2.0\t0.0\t1.0\t-1.0\t7.0\t\n", 2, "found 8"),
    ("1\t1.0\t0.0\tabc\t0.0\t1.0\t-1.0\t\n", 2, "'abc' is not a number"),
    ("1\t1.0\t0.0\tnan\t0.0\t1.0\t-1.0\t\n", 2, "not finite"),
    ("1\t1.0\t0.0\t2.0\t0.0\tinf\t-1.0\t\n", 2, "not finite"),
    ("2\t1.0\t0.0\t2.0\t0.0\t1.0\t-1.0\t\n", 2, "out of order"),
    ("1.5\t1.0\t0.0\t2.0\t0.0\t1.0\t-1.0\t\n", 2, "not an integer"),
    ("\n" + GOOD, 2, "found 0"),  # a blank line inside the file
    (GOOD + "1\t1.0\t0.0\t2.0\t0.0\t1.0\t-1.0\t\n", 3, "out of order"),  # a repeated index
])
def test_malformed_rows_raise_with_file_and_line(tmp_path, second_line, bad_line, message):
    path = tmp_path / "GMC-bad.txt"
    path.write_text(IDENTITY_LINE + second_line)
    with pytest.raises(MifkitError, match=message) as info:
        read_camera_motion(path)
    assert info.value.file == str(path) and info.value.line == bad_line
    assert str(info.value).startswith(f"{path}:{bad_line}: ")


def test_missing_or_binary_file(tmp_path):
    with pytest.raises(MifkitError, match="not found"):
        read_camera_motion(tmp_path / "nope.txt")
    (tmp_path / "bin.txt").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(MifkitError, match="UTF-8"):
        read_camera_motion(tmp_path / "bin.txt")


def test_tolerates_crlf_missing_trailing_tab_and_trailing_blank_lines(tmp_path):
    path = tmp_path / "GMC-ok.txt"
    path.write_text("0 1 0 0 0 1 0\r\n1\t1.0\t0.0\t2.0\t0.0\t1.0\t-1.0\r\n\n\n")
    warps = read_camera_motion(path)
    assert warps.shape == (2, 2, 3) and warps[1, 0, 2] == 2.0


def test_n_frames(tmp_path):
    path = write_camera_motion(tmp_path / "GMC-S.txt", random_warps(5))
    assert read_camera_motion(path, n_frames=5).shape == (5, 2, 3)
    np.testing.assert_array_equal(read_camera_motion(path, n_frames=3), read_camera_motion(path)[:3])
    with pytest.raises(MifkitError) as info:
        read_camera_motion(path, n_frames=8)
    text = str(info.value)
    assert "5 lines" in text and "8 frames" in text and "frames 1..5" in text and "frames 1..8" in text


def test_n_frames_still_validates_the_whole_file(tmp_path):
    path = tmp_path / "GMC-S.txt"
    path.write_text(IDENTITY_LINE + GOOD + "2\t1.0\tx\t2.0\t0.0\t1.0\t-1.0\t\n")
    with pytest.raises(MifkitError) as info:
        read_camera_motion(path, n_frames=2)
    assert info.value.line == 3


def test_ablation_files_first_frame(tmp_path):
    # MOT17-05 has 837 frames; its ablation file has 418 lines for frames 420..837
    assert ablation_first_frame(837) == 420
    assert ablation_first_frame(600) == 302
    first = ablation_first_frame(837)
    warps = random_warps(418, seed=3)
    path = write_camera_motion(tmp_path / "GMC-MOT17-05.txt", warps)
    got = read_camera_motion(path, n_frames=837 - first + 1, first_frame=first)
    np.testing.assert_allclose(got[837 - first], warps[-1], atol=5e-7)  # row f - first_frame is frame f
    with pytest.raises(MifkitError, match=r"418 lines \(frames 420\.\.837\).*419 frames are needed "
                                          r"\(frames 420\.\.838\)"):
        read_camera_motion(path, n_frames=419, first_frame=first)
    path.write_text(IDENTITY_LINE + "3\t1\t0\t0\t0\t1\t0\t\n")
    with pytest.raises(MifkitError, match=r"frame 421"):
        read_camera_motion(path, first_frame=first)


def test_find_camera_motion(tmp_path):
    assert find_camera_motion(tmp_path / "missing", "MOT17-05-FRCNN") is None
    assert find_camera_motion(tmp_path, "MOT17-05-FRCNN") is None
    full = tmp_path / "GMC-MOT17-05-SDP.txt"
    full.write_text(IDENTITY_LINE)
    assert find_camera_motion(tmp_path, "MOT17-05-SDP") == full  # a cache written under the full name
    short = tmp_path / "GMC-MOT17-05.txt"
    short.write_text(IDENTITY_LINE)
    assert find_camera_motion(tmp_path, "MOT17-05-FRCNN") == short
    assert find_camera_motion(tmp_path, "MOT17-05-SDP") == short  # the shared name wins
    assert find_camera_motion(DATA, "TUD-Campus") is None
    assert find_camera_motion(DATA, "MOT17-04-DPM") == DATA / "GMC-MOT17-04.txt"
