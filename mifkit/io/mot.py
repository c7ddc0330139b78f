"""MOTChallenge sequence folders: seqinfo.ini, det/det.txt, gt/gt.txt, img1/, and result files."""

from __future__ import annotations

import configparser
import io
import math
import re
import warnings
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from mifkit.errors import MifkitError, read_text_file
from mifkit.io.atomic import atomic_write_text
from mifkit.io.paths import check_name, name_problem
from mifkit.stages import SequenceInfo

DETECTOR_SUFFIX = re.compile(r"-(DPM|FRCNN|SDP)(?:-|$)")


def find_sequences(path: str | Path) -> list[Path]:
    """`path` is one sequence folder (with seqinfo.ini or det/) or a folder of them; sorted by name."""
    path = Path(path)
    if not path.is_dir():
        raise MifkitError("expected a sequence folder or a folder of sequences", file=path)
    if (path / "seqinfo.ini").is_file() or (path / "det").is_dir():
        return [path]
    seqs = sorted(p for p in path.iterdir() if p.is_dir() and ((p / "seqinfo.ini").is_file() or (p / "det").is_dir()))
    if not seqs:
        raise MifkitError("no sequences found: expected sub-folders with seqinfo.ini and det/det.txt", file=path)
    return seqs


# Bounds on what a small metadata file may ask for: the runner allocates per frame, and a stage per
# pixel, so a typo or a hostile seqinfo.ini must not turn 100 bytes into gigabytes.
MAX_SEQ_LENGTH = 1_000_000  # frames: over 9 hours at 30 frames/s
MAX_IMAGE_SIDE = 16_384  # pixels, imWidth and imHeight
MAX_FRAME_RATE = 1_000.0
MAX_SEQINFO_BYTES = 64 * 1024
# Bounds on det.txt values: a box or score beyond these is a broken file, and would overflow the
# float arithmetic of the motion models (1e308 squared is inf) or print as `inf` in the results.
MAX_COORDINATE = 1e6  # pixels, |x|, |y|, w, h
MAX_ABS_SCORE = 1e6

_IMAGE_EXT = re.compile(r"\.[A-Za-z0-9]{1,10}")


def read_seqinfo(seq_dir: Path) -> SequenceInfo:
    """seqinfo.ini checked against the bounds above; a bad key is a MifkitError naming file and key."""
    ini = seq_dir / "seqinfo.ini"
    if not ini.is_file():
        raise MifkitError("missing seqinfo.ini (expected [Sequence] with name, frameRate, seqLength, imWidth, "
                          "imHeight)", file=ini)
    text = read_text_file(ini, "seqinfo.ini", encoding="utf-8-sig", max_bytes=MAX_SEQINFO_BYTES)
    parser = configparser.ConfigParser(interpolation=None)
    try:
        parser.read_string(text, source=str(ini))
    except configparser.Error as err:
        line = getattr(err, "lineno", None)
        raise MifkitError(f"not a valid ini file: {err.__class__.__name__}", file=ini, line=line) from None
    if "Sequence" not in parser:
        raise MifkitError("missing [Sequence] section", file=ini)
    sec = parser["Sequence"]

    def number(key: str, kind: type, upper: float) -> float | int:
        if key not in sec:
            raise MifkitError("missing key", file=ini, key=key)
        raw = sec[key]
        try:
            value = float(raw)
        except ValueError:
            raise MifkitError(f"expected a number, got {raw!r}", file=ini, key=key) from None
        if not math.isfinite(value) or value <= 0:
            raise MifkitError(f"expected a positive number, got {raw!r}", file=ini, key=key)
        if kind is int and not value.is_integer():
            raise MifkitError(f"expected a whole number, got {raw!r}", file=ini, key=key)
        if value > upper:
            raise MifkitError(f"{raw.strip()} is larger than the limit {upper:g}", file=ini, key=key)
        return int(value) if kind is int else value

    name = check_name(sec.get("name", seq_dir.name), file=ini, key="name")
    im_dir_name = sec.get("imDir", "img1")
    problem = name_problem(im_dir_name)
    if problem is not None:
        raise MifkitError(f"expected a sub-folder name like img1, got {im_dir_name[:80]!r}: {problem}",
                          file=ini, key="imDir")
    im_ext = sec.get("imExt", ".jpg")
    if not _IMAGE_EXT.fullmatch(im_ext):
        raise MifkitError(f"expected a file extension like .jpg, got {im_ext[:80]!r}", file=ini, key="imExt")
    im_dir = seq_dir / im_dir_name
    has_images = im_dir.is_dir() and any(im_dir.glob(f"*{im_ext}"))
    m = DETECTOR_SUFFIX.search(name)
    return SequenceInfo(
        name=name,
        frame_rate=float(number("frameRate", float, MAX_FRAME_RATE)),
        length=int(number("seqLength", int, MAX_SEQ_LENGTH)),
        width=int(number("imWidth", int, MAX_IMAGE_SIDE)),
        height=int(number("imHeight", int, MAX_IMAGE_SIDE)),
        image_dir=im_dir if has_images else None,
        image_ext=im_ext,
        detector=m.group(1) if m else None,
    )


def check_sequence_names(seq_dirs: list[Path]) -> list[SequenceInfo]:
    """Every sequence's seqinfo.ini, read and checked before any work: two folders with the same
    `name=` would write one result file twice, so that is an error naming both folders."""
    infos = [read_seqinfo(Path(d)) for d in seq_dirs]
    first: dict[str, Path] = {}
    for seq_dir, info in zip(seq_dirs, infos):
        other = first.setdefault(info.name, Path(seq_dir))
        if other != Path(seq_dir):
            raise MifkitError(f"sequence name {info.name!r} is used by two folders, {other} and {seq_dir}; "
                              f"each writes {info.name}.txt, so one result would overwrite the other",
                              file=Path(seq_dir) / "seqinfo.ini", key="name")
    return infos


def preflight_sequences(seq_dirs: list[Path]) -> list[SequenceInfo]:
    """Every input of a run checked before the first result is written: seqinfo.ini of each sequence
    (names unique), the first image's size against imWidth x imHeight, and every det/det.txt. A bad
    file in the third sequence is then found before two results exist, not after."""
    infos = check_sequence_names(seq_dirs)
    for seq_dir, info in zip(seq_dirs, infos):
        check_image_size(info)
        read_detections(Path(seq_dir) / "det" / "det.txt", info)
    return infos


def first_image_path(seq: SequenceInfo) -> Path | None:
    """The image of frame 1 (the runner's name for it), or the first image file in sorted order."""
    if seq.image_dir is None:
        return None
    frame_one = seq.image_dir / f"{1:06d}{seq.image_ext}"
    if frame_one.is_file():
        return frame_one
    return next(iter(sorted(seq.image_dir.glob(f"*{seq.image_ext}"))), None)


def check_image_size(seq: SequenceInfo) -> None:
    """The first image must have seqinfo's imWidth x imHeight: stages scale and clip by those, so a
    mismatch silently changes (or empties) every result. Reads the image header only."""
    path = first_image_path(seq)
    if path is None:
        return
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as image:
            width, height = image.size
    except (OSError, UnidentifiedImageError, ValueError) as err:
        raise MifkitError(f"cannot read image: {type(err).__name__}", file=path) from None
    if (width, height) != (seq.width, seq.height):
        raise MifkitError(f"image is {width}x{height}, but seqinfo.ini says imWidth={seq.width} "
                          f"imHeight={seq.height}", file=path)


@dataclass
class DetectionTable:
    """All detections of a sequence, sorted by (frame, original row); boxes x1, y1, x2, y2."""

    frames: np.ndarray  # (R,) int64
    boxes: np.ndarray  # (R, 4) float64
    scores: np.ndarray  # (R,) float64

    def __len__(self) -> int:
        return self.frames.shape[0]

    def select(self, mask: np.ndarray) -> "DetectionTable":
        return DetectionTable(self.frames[mask], self.boxes[mask], self.scores[mask])


def _parse_rows(path: Path, min_cols: int, what: str) -> np.ndarray:
    """Parse a comma-separated numeric file strictly; errors name the file and line."""
    text = read_text_file(path, what, encoding="utf-8-sig")  # a BOM is accepted, as eval does
    fast = _parse_fast(text, min_cols)
    if fast is not None:
        return fast
    # The strict line-by-line pass runs only when the fast parse refused the file: it finds the
    # offending line for the error message.
    lines = text.splitlines()
    rows: list[list[float]] = []
    width = None
    for lineno, line in enumerate(lines, start=1):
        line = line.strip()
        if not line:
            continue
        parts = [p.strip() for p in line.replace("\t", ",").split(",")]
        if parts and parts[-1] == "":
            parts = parts[:-1]
        if len(parts) < min_cols:
            raise MifkitError(f"expected at least {min_cols} comma-separated columns, got {len(parts)}",
                              file=path, line=lineno)
        try:
            values = [float(p) for p in parts]
        except ValueError:
            bad = next(p for p in parts if not _is_float(p))
            raise MifkitError(f"expected a number, got {bad!r}", file=path, line=lineno) from None
        if width is None:
            width = len(values)
        elif len(values) != width:
            raise MifkitError(f"expected {width} columns like the first row, got {len(values)}",
                              file=path, line=lineno)
        if not all(math.isfinite(v) for v in values[:min_cols]):
            raise MifkitError("NaN or infinite value", file=path, line=lineno)
        rows.append(values)
    if not rows:
        return np.zeros((0, min_cols), dtype=np.float64)
    return np.asarray(rows, dtype=np.float64)


def _parse_fast(text: str, min_cols: int) -> np.ndarray | None:
    """numpy's parser for well-formed files (the common case); None when anything looks off."""
    body = text.replace("\t", ",")
    if not body.strip():
        return None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            rows = np.loadtxt(io.StringIO(body), delimiter=",", dtype=np.float64, ndmin=2,
                              usecols=None, comments=None)
    except (ValueError, UserWarning):
        return None
    if rows.shape[1] < min_cols or not np.isfinite(rows[:, :min_cols]).all():
        return None
    return rows


def _is_float(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


def read_detections(path: str | Path, seq: SequenceInfo | None = None) -> DetectionTable:
    """det.txt in its 7- or 10-column form; rows may be unsorted; scores are kept as given (DPM margins)."""
    path = Path(path)
    rows = _parse_rows(path, 7, "detection file det/det.txt")
    if len(rows) == 0:
        raise MifkitError("no detections: the file is empty (expected rows frame, id, x, y, w, h, score)",
                          file=path, line=1)
    frames = rows[:, 0]
    for check, message in (
        (frames != np.round(frames), "frame number is not an integer"),
        (frames < 1, "frame numbers start at 1"),
        (frames > MAX_SEQ_LENGTH, f"frame number beyond {MAX_SEQ_LENGTH} (MAX_SEQ_LENGTH)"),
        (rows[:, 4] < 0, "negative box width"),
        (rows[:, 5] < 0, "negative box height"),
        (np.abs(rows[:, 2:6]).max(axis=1) > MAX_COORDINATE,
         f"box coordinate beyond {MAX_COORDINATE:g} pixels (MAX_COORDINATE)"),
        (np.abs(rows[:, 6]) > MAX_ABS_SCORE, f"score beyond +-{MAX_ABS_SCORE:g} (MAX_ABS_SCORE)"),
    ):
        if check.any():
            raise MifkitError(message, file=path, line=_line_of(path, int(np.argmax(check))))
    if seq is not None and len(rows) and frames.max() > seq.length:
        raise MifkitError(f"frame {int(frames.max())} is beyond seqLength {seq.length} of seqinfo.ini",
                          file=path, line=_line_of(path, int(np.argmax(frames > seq.length))))
    order = np.argsort(frames, kind="stable")
    rows = rows[order]
    boxes = rows[:, 2:6].copy()
    boxes[:, 2:4] += boxes[:, 0:2]
    return DetectionTable(rows[:, 0].astype(np.int64), boxes, rows[:, 6].copy())


def _line_of(path: Path, data_row: int) -> int:
    """1-based line number of the data_row-th non-empty line."""
    count = -1
    with open(path, encoding="utf-8-sig") as handle:
        for lineno, line in enumerate(handle, start=1):
            if line.strip():
                count += 1
                if count == data_row:
                    return lineno
    return data_row + 1


def read_gt(path: str | Path) -> np.ndarray:
    """gt.txt rows: frame, id, x, y, w, h, consider_flag, class, visibility (9 columns, float64)."""
    path = Path(path)
    rows = _parse_rows(path, 6, "ground-truth file gt/gt.txt")
    if rows.shape[1] < 9:
        pad = np.full((len(rows), 9 - rows.shape[1]), 1.0)
        rows = np.hstack([rows, pad])
    return rows[:, :9]


class ImageLoader:
    """Decodes img1/<frame:06d><ext> on demand (lazy: only stages that need images pay for it).

    Each frame is decoded once, in full resolution (stages derive what they need from it: ECC its
    reduced grey image, ReID its crops). With `prefetch`, asking for frame f starts decoding f + 1
    on one background thread, so a pipeline that reads every frame overlaps decoding with tracking
    (cv2 releases the GIL while it decodes); one that never asks never starts the thread."""

    def __init__(self, seq: SequenceInfo, *, prefetch: bool = True) -> None:
        assert seq.image_dir is not None
        self.seq = seq
        self.prefetch = prefetch
        self._pool: ThreadPoolExecutor | None = None
        self._next: tuple[int, Future] | None = None

    def _read(self, frame: int) -> np.ndarray:
        path = self.seq.image_dir / f"{frame:06d}{self.seq.image_ext}"  # type: ignore[operator]
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            raise MifkitError(f"cannot read image for frame {frame}", file=path)
        if image.shape[:2] != (self.seq.height, self.seq.width):
            raise MifkitError(f"image is {image.shape[1]}x{image.shape[0]}, but seqinfo.ini says "
                              f"imWidth={self.seq.width} imHeight={self.seq.height}", file=path)
        return image

    def __call__(self, frame: int) -> np.ndarray:
        pending, self._next = self._next, None
        if pending is not None and pending[0] == frame:
            image = pending[1].result()
        else:
            if pending is not None:
                pending[1].cancel()
            image = self._read(frame)
        if self.prefetch and frame < self.seq.length:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="mifkit-decode")
            self._next = (frame + 1, self._pool.submit(self._read, frame + 1))
        return image

    def close(self) -> None:
        """Stop the prefetch thread (a prefetched frame nobody asked for is dropped)."""
        if self._next is not None:
            self._next[1].cancel()
            self._next = None
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


def format_results(rows: np.ndarray) -> str:
    """MOTChallenge result lines `frame, id, x, y, w, h, conf, -1, -1, -1` from (R, 7) tlbr rows.

    Sorted by (frame, id) with fixed precision, so the same tracking gives byte-identical files."""
    if len(rows) == 0:
        return ""
    order = np.lexsort((rows[:, 1], rows[:, 0]))
    rows = rows[order]
    # Round first and add 0.0 so that -0.001 prints as 0.00, never as -0.00.
    x = np.round(rows[:, 2], 2) + 0.0
    y = np.round(rows[:, 3], 2) + 0.0
    w = np.round(rows[:, 4] - rows[:, 2], 2) + 0.0
    h = np.round(rows[:, 5] - rows[:, 3], 2) + 0.0
    score = np.round(rows[:, 6], 4) + 0.0
    frames = rows[:, 0].astype(np.int64)
    ids = rows[:, 1].astype(np.int64)
    return "".join(f"{f},{i},{a:.2f},{b:.2f},{c:.2f},{d:.2f},{s:.4f},-1,-1,-1\n"
                   for f, i, a, b, c, d, s in zip(frames.tolist(), ids.tolist(), x.tolist(), y.tolist(),
                                                  w.tolist(), h.tolist(), score.tolist()))


def write_results(path: str | Path, rows: np.ndarray) -> Path:
    return atomic_write_text(path, format_results(rows))
