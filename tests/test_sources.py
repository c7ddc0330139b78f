"""Frame sources: MOTChallenge folder, video file, image folder / glob, the camera/stream path, prefetch."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from helpers import ROOT
from mifkit.errors import MifkitError
from mifkit.sources import PREFETCH, _open_capture, natural_key, open_source, redact_url, safe_name

TUD = ROOT / "examples" / "data" / "TUD-Campus"
N_FRAMES = 30


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    """An mp4 (mp4v) of the first 30 TUD-Campus frames at 25 fps."""
    path = tmp_path_factory.mktemp("video") / "TUD Campus clip.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (640, 480))
    assert writer.isOpened()
    for i in range(1, N_FRAMES + 1):
        writer.write(cv2.imread(str(TUD / "img1" / f"{i:06d}.jpg")))
    writer.release()
    return path


def jpeg(i):
    return cv2.imread(str(TUD / "img1" / f"{i:06d}.jpg")).astype(np.int16)


def test_video_file_frames_size_rate_and_pixels(video):
    with open_source(video) as src:
        assert src.total == N_FRAMES and src.info.length == N_FRAMES
        assert (src.info.width, src.info.height, src.info.frame_rate) == (640, 480, 25.0)
        assert src.info.name == "TUD_Campus_clip" and not src.info.has_images
        frames = list(src)
    assert [i for i, _ in frames] == list(range(1, N_FRAMES + 1))
    assert all(img.shape == (480, 640, 3) and img.dtype == np.uint8 for _, img in frames)
    for i in (1, N_FRAMES):  # lossy codec: close to the JPEG, not equal
        diff = np.abs(frames[i - 1][1].astype(np.int16) - jpeg(i))
        assert diff.mean() < 6.0, diff.mean()
    assert np.abs(frames[0][1].astype(np.int16) - jpeg(N_FRAMES)).mean() > diff.mean()  # frames are in order
    assert open_source(video, fps=10).info.frame_rate == 10.0


def test_camera_and_stream_path_reports_no_total(video):
    # A camera index or URL goes through the same cv2.VideoCapture code as here, with live=True.
    with _open_capture(str(video), "camera 0", "camera0", None, live=True) as src:
        assert src.total is None and src.info.length == 0 and src.info.name == "camera0"
        assert sum(1 for _ in src) == N_FRAMES


def test_mot_folder_gives_the_exact_jpegs():
    with open_source(TUD) as src:
        assert src.total == 71 and src.info.name == "TUD-Campus" and src.info.frame_rate == 25.0
        it = iter(src)
        first = next(it)
        assert first[0] == 1 and np.array_equal(first[1], jpeg(1).astype(np.uint8))
        assert [i for i, _ in it][-1] == 71


def write_pngs(folder, names, size=(40, 30)):
    folder.mkdir(parents=True, exist_ok=True)
    for value, name in enumerate(names):
        cv2.imwrite(str(folder / name), np.full((size[1], size[0], 3), value * 10, np.uint8))


def test_image_folder_and_glob_in_natural_order(tmp_path):
    names = ["f10.png", "f2.png", "f1.png", "f100.png"]  # written values 0, 10, 20, 30
    write_pngs(tmp_path / "frames", names)
    (tmp_path / "frames" / "notes.txt").write_text("not an image")
    for spec in (tmp_path / "frames", str(tmp_path / "frames" / "*.png")):
        with open_source(spec) as src:
            assert src.total == 4 and (src.info.width, src.info.height) == (40, 30)
            assert src.info.name == "frames" and src.info.frame_rate == 30.0
            assert [int(img[0, 0, 0]) for _, img in src] == [20, 10, 0, 30]  # f1, f2, f10, f100
    assert sorted(["a10", "a9", "b1"], key=natural_key) == ["a9", "a10", "b1"]


def test_inconsistent_image_size_names_the_file(tmp_path):
    write_pngs(tmp_path / "frames", ["1.png", "2.png"])
    write_pngs(tmp_path / "frames", ["3.png"], size=(50, 30))
    with open_source(tmp_path / "frames") as src, pytest.raises(MifkitError) as err:
        list(src)
    assert str(err.value) == f"{tmp_path / 'frames' / '3.png'}: image is 50x30, expected 40x30 like the sequence's " \
                             "other frames"


@pytest.mark.parametrize("make, expect", [
    (lambda p: (p / "bad.mp4").write_bytes(b"\0not a video" * 500) and p / "bad.mp4", "cannot open the video"),
    (lambda p: (p / "empty.mp4").write_bytes(b"") is not None and p / "empty.mp4", "cannot open the video"),
    (lambda p: p / "missing" / "*.jpg", "the pattern matches no files"),
    (lambda p: p / "nothing-here", "no such file or folder"),
    (lambda p: (p / "x.txt").write_text("hi") and p / "x.txt", "not a video"),
    (lambda p: (p / "emptydir").mkdir() or p / "emptydir", "no images"),
    (lambda p: "9", "cannot open the camera"),
])
def test_bad_sources_are_one_line_errors_naming_them(tmp_path, make, expect):
    spec = make(tmp_path)
    with pytest.raises(MifkitError) as err:
        open_source(spec)
    text = str(err.value)
    assert expect in text and "\n" not in text
    assert text.startswith(str(spec) if spec != "9" else "camera 9")


def test_prefetch_is_bounded_and_close_stops_the_thread(video):
    src = open_source(video)
    it = iter(src)
    assert next(it)[0] == 1
    deadline = time.monotonic() + 5
    while src._queue.qsize() < PREFETCH and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.05)
    assert src._queue.qsize() == PREFETCH  # decoded ahead, but never more than the bound
    src.close()
    assert not src._thread.is_alive()
    assert src.capture.isOpened() is False
    src.close()  # idempotent
    with pytest.raises(MifkitError, match="closed"):
        iter(src)


def test_ctrl_c_inside_the_loop_stops_decoding(video):
    with pytest.raises(KeyboardInterrupt):
        with open_source(video) as src:
            for index, _ in src:
                if index == 3:
                    raise KeyboardInterrupt
    assert not src._thread.is_alive()
    with open_source(video) as again:
        list(again)
        with pytest.raises(MifkitError, match="only once"):
            iter(again)


def test_names_and_urls():
    assert safe_name("my clip (1).mp4") == "my_clip_1_.mp4" and safe_name("...") == "sequence"
    assert redact_url("rtsp://user:secret@cam.local:554/live") == "rtsp://user:***@cam.local:554/live"
    assert redact_url("http://host/x") == "http://host/x"
    with pytest.raises(MifkitError) as err:
        open_source("rtsp://admin:hunter2@127.0.0.1:1/stream")
    assert "hunter2" not in str(err.value) and "rtsp://admin:***@127.0.0.1:1/stream" in str(err.value)
