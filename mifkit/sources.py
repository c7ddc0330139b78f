"""Frame sources: where the images of a sequence come from, for tracking outside MOTChallenge folders.

`open_source(spec)` accepts a MOTChallenge sequence folder (seqinfo.ini + img1/), a video file, an
image folder or a glob, a camera index ("0") or a stream URL (rtsp://, http://, ...). Every source
iterates `(frame_index, image)` pairs, 1-based and BGR uint8, and decodes the next frame on one
background thread (a queue of 2) so that decoding overlaps tracking.
"""

from __future__ import annotations

import glob as globlib
import os
import queue
import re
import threading
from pathlib import Path
from typing import Iterator
from urllib.parse import urlsplit

import cv2
import numpy as np

from mifkit.errors import MifkitError
from mifkit.io.mot import read_seqinfo
from mifkit.stages import SequenceInfo

VIDEO_EXTENSIONS = (".mp4", ".avi", ".mkv", ".mov", ".m4v", ".webm", ".mpg", ".mpeg", ".wmv")
IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")
STREAM_SCHEMES = ("rtsp", "rtsps", "rtmp", "http", "https", "udp", "tcp", "srt")
DEFAULT_FPS = 30.0
"""Frame rate assumed for image folders and streams that report none (pass `fps=` to override)."""

PREFETCH = 2  # decoded frames waiting for the consumer: one being tracked, one ready
_OPEN_TIMEOUT_MS = 10000  # how long a stream may take to answer before it counts as unreachable


class FrameSource:
    """An iterator of `(frame_index, image_bgr_uint8)`, frame indices from 1, plus what is known
    about the sequence (`info`; `total` frames or None for a live or unknown-length source).

    Iterate once; `close()` (or leaving the `with` block, also on Ctrl-C) stops the decoding
    thread and releases the file or device."""

    def __init__(self, info: SequenceInfo, total: int | None, first: np.ndarray) -> None:
        self.info = info
        self.total = total
        self._first: np.ndarray | None = first  # decoded while opening, to learn the size and to fail early
        self._queue: queue.Queue = queue.Queue(maxsize=PREFETCH)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._closed = False

    # -- what a kind of source provides
    def _decode(self) -> Iterator[np.ndarray]:
        """Images after the first one, in order (runs on the background thread)."""
        raise NotImplementedError

    def _release(self) -> None:
        """Free the file or device once the decoding thread has stopped."""

    # -- iteration
    def __iter__(self) -> Iterator[tuple[int, np.ndarray]]:
        if self._closed:
            raise MifkitError(f"frame source '{self.info.name}' is closed")
        if self._thread is not None:
            raise MifkitError(f"frame source '{self.info.name}' can be iterated only once")
        self._thread = threading.Thread(target=self._work, name=f"mifkit-decode-{self.info.name}", daemon=True)
        self._thread.start()
        return self._frames()

    def _frames(self) -> Iterator[tuple[int, np.ndarray]]:
        index = 0
        while True:
            item = self._queue.get()
            if item is _END:
                return
            if isinstance(item, _Failure):
                raise item.error
            index += 1
            yield index, item

    def _work(self) -> None:
        try:
            first, self._first = self._first, None
            if not self._put(first):
                return
            for image in self._decode():
                if not self._put(image):
                    return
            self._put(_END)
        except BaseException as err:  # handed to the consumer, which re-raises it in its own thread
            self._put(_Failure(err))

    def _put(self, item: object) -> bool:
        """Queue `item`, waiting while the queue is full; False once the source is being closed."""
        while not self._stop.is_set():
            try:
                self._queue.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def close(self) -> None:
        """Stop the decoding thread and release the source; safe to call more than once."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        thread = self._thread
        if thread is not None:
            while True:  # drain so a blocked put returns at once
                try:
                    self._queue.get_nowait()
                except queue.Empty:
                    break
            thread.join(timeout=5.0)
            if thread.is_alive():  # a stream read that hangs: leave the daemon thread the device
                return
        self._release()

    def __enter__(self) -> "FrameSource":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_END = object()


class _Failure:
    __slots__ = ("error",)

    def __init__(self, error: BaseException) -> None:
        self.error = error


class ImageFilesSource(FrameSource):
    """Images read from a list of files, frame i = the i-th file; all must have the first one's size."""

    def __init__(self, files: list[Path], info: SequenceInfo, first: np.ndarray) -> None:
        super().__init__(info, len(files), first)
        self.files = files

    def _decode(self) -> Iterator[np.ndarray]:
        for path in self.files[1:]:
            if self._stop.is_set():
                return
            yield _read_image(path, (self.info.width, self.info.height))


class VideoSource(FrameSource):
    """Frames from cv2.VideoCapture: a video file, a camera index or a stream URL."""

    def __init__(self, capture: cv2.VideoCapture, info: SequenceInfo, total: int | None, first: np.ndarray,
                 shown: str) -> None:
        super().__init__(info, total, first)
        self.capture = capture
        self.shown = shown

    def _decode(self) -> Iterator[np.ndarray]:
        while not self._stop.is_set():
            ok, image = self.capture.read()
            if not ok or image is None:
                return
            yield _as_bgr(image, self.shown)

    def _release(self) -> None:
        self.capture.release()


def open_source(spec: str | Path, *, fps: float | None = None) -> FrameSource:
    """The frame source named by `spec`; `fps` overrides the frame rate it reports (or lacks).

    Resolution order: an existing folder (MOTChallenge sequence when it has seqinfo.ini, else a
    folder of images), an existing file (a video), a glob pattern, a camera index, a stream URL."""
    if fps is not None and not (fps > 0 and np.isfinite(fps)):
        raise MifkitError(f"expected a positive frame rate, got {fps!r}", key="fps")
    text = str(spec)
    path = Path(text).expanduser()
    if path.is_dir():
        if (path / "seqinfo.ini").is_file():
            return _open_mot_folder(path, fps)
        return _open_image_files(_images_in(path), path.resolve().name, path, fps)
    if path.is_file():
        if path.suffix.lower() in IMAGE_EXTENSIONS:
            return _open_image_files([path], path.stem, path, fps)
        return _open_video_file(path, fps)
    if any(ch in text for ch in "*?["):
        files = [Path(p) for p in globlib.glob(str(path), recursive=True) if Path(p).is_file()]
        if not files:
            raise MifkitError("the pattern matches no files", file=text)
        files.sort(key=natural_key)
        parent = Path(text).parent
        return _open_image_files(files, parent.resolve().name or "frames", text, fps)
    if re.fullmatch(r"\d+", text):
        return _open_capture(int(text), f"camera {text}", safe_name(f"camera{text}"), fps, live=True)
    scheme = urlsplit(text).scheme.lower()
    if scheme in STREAM_SCHEMES:
        shown = redact_url(text)
        return _open_capture(text, shown, safe_name(_url_stem(text)), fps, live=scheme not in ("http", "https"))
    raise MifkitError("no such file or folder, and not a glob, camera index or stream URL "
                      f"({', '.join(s + '://' for s in STREAM_SCHEMES)})", file=text)


def _open_mot_folder(seq_dir: Path, fps: float | None) -> FrameSource:
    seq = read_seqinfo(seq_dir)
    im_dir = seq_dir / (seq.image_dir.name if seq.image_dir is not None else "img1")
    if seq.image_dir is None:
        raise MifkitError(f"no {seq.image_ext} images in {im_dir.name}/ (a MOTChallenge folder needs its "
                          "frames to be a frame source)", file=im_dir)
    files = [seq.image_dir / f"{i:06d}{seq.image_ext}" for i in range(1, seq.length + 1)]
    if not files[0].is_file():
        raise MifkitError(f"missing image for frame 1 (seqLength {seq.length})", file=files[0])
    first = _read_image(files[0], (seq.width, seq.height))
    info = SequenceInfo(name=safe_name(seq.name), frame_rate=float(fps or seq.frame_rate), length=seq.length,
                        width=seq.width, height=seq.height, image_dir=seq.image_dir, image_ext=seq.image_ext,
                        detector=seq.detector)
    return ImageFilesSource(files, info, first)


def _images_in(folder: Path) -> list[Path]:
    files = [p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS]
    if not files:
        raise MifkitError(f"no images ({', '.join(IMAGE_EXTENSIONS)}) in the folder", file=folder)
    return sorted(files, key=natural_key)


def _open_image_files(files: list[Path], name: str, shown: str | Path, fps: float | None) -> FrameSource:
    first = _read_image(files[0], None)
    height, width = first.shape[:2]
    suffixes = {p.suffix.lower() for p in files}
    folders = {p.parent for p in files}
    info = SequenceInfo(name=safe_name(name), frame_rate=float(fps or DEFAULT_FPS), length=len(files),
                        width=width, height=height,
                        image_dir=folders.pop() if len(folders) == 1 else None,
                        image_ext=suffixes.pop() if len(suffixes) == 1 else ".jpg")
    return ImageFilesSource(files, info, first)


def _open_video_file(path: Path, fps: float | None) -> FrameSource:
    if path.suffix.lower() not in VIDEO_EXTENSIONS:
        raise MifkitError(f"not a video ({', '.join(VIDEO_EXTENSIONS)}), an image, a folder or a MOTChallenge "
                          "sequence", file=path)
    return _open_capture(str(path), str(path), safe_name(path.stem), fps, live=False)


def _open_capture(target: int | str, shown: str, name: str, fps: float | None, *, live: bool) -> FrameSource:
    """Open `target` with cv2.VideoCapture and decode its first frame (so a corrupt file fails here).

    One code path for files, cameras and streams; `live` sources report no total. OpenCV's and
    FFmpeg's own console warnings are silenced (FFmpeg's for the process, unless the user set
    OPENCV_FFMPEG_LOGLEVEL): a failure is reported once, as a MifkitError."""
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    old_level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
    try:
        if isinstance(target, str) and "://" in target:
            capture = cv2.VideoCapture(target, cv2.CAP_ANY, [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, _OPEN_TIMEOUT_MS,
                                                              cv2.CAP_PROP_READ_TIMEOUT_MSEC, _OPEN_TIMEOUT_MS])
        else:
            capture = cv2.VideoCapture(target)
    finally:
        cv2.utils.logging.setLogLevel(old_level)
    what = "camera" if isinstance(target, int) else ("stream" if live or "://" in str(target) else "video")
    if not capture.isOpened():
        capture.release()
        raise MifkitError(f"cannot open the {what} (missing, unreachable, corrupt or an unsupported codec)",
                          file=shown)
    ok, first = capture.read()
    if not ok or first is None:
        capture.release()
        raise MifkitError(f"cannot decode a frame of the {what} (corrupt, empty or an unsupported codec)",
                          file=shown)
    first = _as_bgr(first, shown)
    count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    total = count if count > 0 and not live else None
    reported = float(capture.get(cv2.CAP_PROP_FPS) or 0.0)
    rate = float(fps) if fps else (reported if np.isfinite(reported) and reported > 0 else DEFAULT_FPS)
    height, width = first.shape[:2]
    info = SequenceInfo(name=name, frame_rate=rate, length=total or 0, width=width, height=height)
    return VideoSource(capture, info, total, first, shown)


def _read_image(path: Path, size: tuple[int, int] | None) -> np.ndarray:
    """Decode one image; `size` (width, height) is what every frame of the source must have."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise MifkitError("cannot read the image (missing, corrupt or not an image)", file=path)
    if size is not None and (image.shape[1], image.shape[0]) != tuple(size):
        raise MifkitError(f"image is {image.shape[1]}x{image.shape[0]}, expected {size[0]}x{size[1]} like the "
                          "sequence's other frames", file=path)
    return image


def _as_bgr(image: np.ndarray, shown: str) -> np.ndarray:
    """3-channel uint8, whatever the decoder gave (gray cameras, 16-bit or BGRA streams)."""
    if image.dtype != np.uint8:
        if image.dtype == np.uint16:
            image = (image >> 8).astype(np.uint8)
        else:
            raise MifkitError(f"frames of dtype {image.dtype} are not supported (expected 8-bit images)", file=shown)
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    return image


def natural_key(path: str | Path) -> tuple:
    """Sort key that orders `frame2.jpg` before `frame10.jpg` (digit runs compare as numbers)."""
    text = str(path)
    parts = re.split(r"(\d+)", text)
    return tuple((0, int(p), "") if p.isdigit() else (1, 0, p) for p in parts if p) + (text,)


def safe_name(text: str) -> str:
    """A file-name-safe stem: letters, digits, '.', '_' and '-' only, never empty or hidden."""
    cleaned = re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._") or "sequence"
    return cleaned[:120]


def redact_url(url: str) -> str:
    """The URL without its password, for messages (rtsp://user:secret@host -> rtsp://user:***@host)."""
    parts = urlsplit(url)
    if parts.password is None:
        return url
    netloc = parts.netloc.rsplit("@", 1)
    user = netloc[0].split(":", 1)[0]
    return parts._replace(netloc=f"{user}:***@{netloc[1]}").geturl()


def _url_stem(url: str) -> str:
    parts = urlsplit(url)
    host = parts.hostname or "stream"
    path = parts.path.strip("/")
    return f"{host}_{path}" if path else host
