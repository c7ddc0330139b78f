"""Drawing tracks on their frames: boxes, ids, trails, ground truth and CLEAR error events.

`render_results()` streams a sequence frame by frame (one decoded image, one drawn image and the
trails' last N centres per live id are all it holds) into an mp4 (cv2's VideoWriter), a folder of
JPEG frames, or a GIF (for docs; the GIF writer keeps its palette frames, so it is meant for
clips). Every output is written under a temporary name beside the target and renamed when
complete, so a failed render never leaves a file that looks finished.

Colours: each id gets a hue from the golden-ratio sequence (consecutive ids land far apart on the
colour wheel) with saturation and value below full, so no id colour equals an event marker colour:
pure red for a false positive's cross, magenta for a missed gt box (hollow), yellow for an identity
switch (its box and an `old>new` tag, held for `hold` frames so it can be seen).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from mifkit.errors import MifkitError

__all__ = ["render_results", "rendered_frames", "load_results", "id_colours", "FP_COLOUR", "MISS_COLOUR",
           "SWITCH_COLOUR", "GT_COLOUR"]

FP_COLOUR = (0, 0, 255)        # BGR pure red: the cross over a false positive
MISS_COLOUR = (255, 0, 255)    # magenta: a missed gt box, hollow
SWITCH_COLOUR = (0, 255, 255)  # yellow: an identity switch, box and old>new tag
GT_COLOUR = (255, 255, 255)    # ground truth, 1 px
_GOLDEN = 0.6180339887498949
_FONT = cv2.FONT_HERSHEY_SIMPLEX
VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".m4v")


def id_colours(ids: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 BGR colours, the same for an id in every frame and every run.

    Hue steps by the golden ratio per id; saturation alternates between two levels and value stays
    at 225, so every channel is below 255 and never matches a marker colour."""
    ids = np.asarray(ids, dtype=np.int64)
    hue = (ids * _GOLDEN) % 1.0 * 6.0
    sat = np.where(ids % 2 == 0, 0.85, 0.6)
    val = 225.0
    sector = np.floor(hue).astype(np.int64) % 6
    frac = hue - np.floor(hue)
    p = val * (1 - sat)
    q = val * (1 - sat * frac)
    t = val * (1 - sat * (1 - frac))
    v = np.full_like(p, val)
    rgb = np.select([sector[:, None] == k for k in range(6)],
                    [np.stack(c, axis=1) for c in ((v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q))])
    return np.round(rgb[:, ::-1]).astype(np.uint8)


def load_results(path: str | Path, *, name: str, length: int, width: int | None = None,
                 height: int | None = None) -> np.ndarray:
    """A MOTChallenge result file as (R, 7) rows frame, id, x1, y1, x2, y2, conf, sorted by frame.

    Validated by the evaluator's own reader (frames within 1..length, integer ids, no id twice in
    a frame: file:line errors); with the image size given, a box wholly outside the image is an
    error too (the file most likely belongs to another sequence)."""
    from mifkit.evaluation import _normalised_results, _Sequence
    from mifkit.io.mot import _line_of

    path = Path(path)
    text = _normalised_results(path, _Sequence(name, path.parent, int(length), "MOT17"))
    if not text:
        return np.zeros((0, 7))
    rows = np.array([line.split(",")[:7] for line in text.splitlines()], dtype=np.float64)
    rows[:, 4:6] += rows[:, 2:4]
    if width is not None and height is not None:
        outside = (rows[:, 2] >= width) | (rows[:, 3] >= height) | (rows[:, 4] <= 0) | (rows[:, 5] <= 0)
        if outside.any():
            i = int(np.argmax(outside))
            raise MifkitError(f"box x1={rows[i, 2]:.1f} y1={rows[i, 3]:.1f} x2={rows[i, 4]:.1f} y2={rows[i, 5]:.1f} "
                              f"lies outside the {width}x{height} frames of '{name}' (results for another "
                              "sequence?)", file=path, line=_line_of(path, i))
    return rows[np.argsort(rows[:, 0], kind="stable")]


@dataclass
class _Layer:
    """Rows of one kind for one panel, sorted by frame, with per-frame slices found by search."""

    rows: np.ndarray  # first column is the frame
    starts: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.rows = self.rows[np.argsort(self.rows[:, 0], kind="stable")] if len(self.rows) else self.rows
        self.starts = self.rows[:, 0].astype(np.int64) if len(self.rows) else np.zeros(0, np.int64)

    def at(self, frame: int) -> np.ndarray:
        lo, hi = np.searchsorted(self.starts, [frame, frame + 1])
        return self.rows[lo:hi]

    def between(self, first: int, last: int) -> np.ndarray:
        lo, hi = np.searchsorted(self.starts, [first, last + 1])
        return self.rows[lo:hi]


class _Panel:
    """One result drawn on its frames: tracks with trails, optionally gt and events."""

    def __init__(self, rows: np.ndarray, *, title: str | None, trail: int, gt: np.ndarray | None,
                 events=None, hold: int = 15) -> None:
        self.tracks = _Layer(rows)
        self.title = title
        self.trail_len = int(trail)
        self.trails: dict[int, deque] = {}
        self.gt = _Layer(gt) if gt is not None else None
        self.events = events
        self.hold = int(hold)
        if events is not None:
            self.fps = _Layer(events.false_positives)
            self.misses = _Layer(events.misses)
            self.switches = _Layer(events.switches)

    def advance(self, frame: int) -> None:
        """Record this frame's centres in the trails and forget ids unseen for `trail` frames
        (runs on every frame, drawn or not, so trails do not depend on --every)."""
        rows = self.tracks.at(frame)
        if self.trail_len > 0:
            centres = np.round((rows[:, 2:4] + rows[:, 4:6]) / 2).astype(np.int32)
            for tid, centre in zip(rows[:, 1].astype(np.int64).tolist(), centres):
                self.trails.setdefault(tid, deque(maxlen=self.trail_len)).append((frame, centre))
            horizon = frame - self.trail_len
            for tid in [t for t, d in self.trails.items() if d[-1][0] <= horizon]:
                del self.trails[tid]

    def draw(self, image: np.ndarray, frame: int) -> np.ndarray:
        rows = self.tracks.at(frame)
        if self.gt is not None:
            for x1, y1, x2, y2 in np.round(self.gt.at(frame)[:, 2:6]).astype(np.int32).tolist():
                cv2.rectangle(image, (x1, y1), (x2, y2), GT_COLOUR, 1, cv2.LINE_4)
        if self.trail_len > 1 and self.trails:
            ids = np.fromiter(self.trails, dtype=np.int64, count=len(self.trails))
            for tid, colour in zip(ids.tolist(), id_colours(ids).tolist()):
                points = [c for f, c in self.trails[tid] if f > frame - self.trail_len]
                if len(points) > 1:
                    cv2.polylines(image, [np.asarray(points, np.int32)], False, colour, 2, cv2.LINE_8)
        ids = rows[:, 1].astype(np.int64)
        boxes = np.round(rows[:, 2:6]).astype(np.int32)
        for tid, (x1, y1, x2, y2), colour in zip(ids.tolist(), boxes.tolist(), id_colours(ids).tolist()):
            cv2.rectangle(image, (x1, y1), (x2, y2), colour, 2, cv2.LINE_4)
            _tag(image, str(tid), x1, y1, colour)
        if self.events is not None:
            self._draw_events(image, frame, rows)
        if self.title:
            _tag(image, self.title, 4, 24, (40, 40, 40), scale=0.6)
        return image

    def _draw_events(self, image: np.ndarray, frame: int, rows: np.ndarray) -> None:
        for x1, y1, x2, y2 in np.round(self.misses.at(frame)[:, 2:6]).astype(np.int32).tolist():
            cv2.rectangle(image, (x1, y1), (x2, y2), MISS_COLOUR, 2, cv2.LINE_4)
        for x1, y1, x2, y2 in np.round(self.fps.at(frame)[:, 2:6]).astype(np.int32).tolist():
            cv2.line(image, (x1, y1), (x2, y2), FP_COLOUR, 2, cv2.LINE_4)
            cv2.line(image, (x1, y2), (x2, y1), FP_COLOUR, 2, cv2.LINE_4)
        # A switch stays visible for `hold` frames, on the new id's box of the frame drawn.
        for sw in self.switches.between(frame - self.hold + 1, frame):
            box = sw[4:8]
            current = rows[rows[:, 1] == sw[3]]
            if len(current):
                box = current[0, 2:6]
            x1, y1, x2, y2 = np.round(box).astype(np.int32).tolist()
            cv2.rectangle(image, (x1 - 3, y1 - 3), (x2 + 3, y2 + 3), SWITCH_COLOUR, 2, cv2.LINE_4)
            _tag(image, f"{int(sw[2])}>{int(sw[3])}", x1 - 3, y2 + 24, SWITCH_COLOUR)


def _tag(image: np.ndarray, text: str, x: int, y: int, colour, *, scale: float = 0.45) -> None:
    """`text` on a filled box of `colour` whose bottom-left corner is (x, y - 2): above a box."""
    (w, h), base = cv2.getTextSize(text, _FONT, scale, 1)
    top = max(y - h - base - 4, 0)
    bottom = top + h + base + 2
    cv2.rectangle(image, (x, top), (x + w + 4, bottom), colour, cv2.FILLED)
    ink = (0, 0, 0) if (0.114 * colour[0] + 0.587 * colour[1] + 0.299 * colour[2]) > 140 else (255, 255, 255)
    cv2.putText(image, text, (x + 2, bottom - base - 1), _FONT, scale, ink, 1, cv2.LINE_AA)


# --------------------------------------------------------------------------------------------
# inputs


def _open_frames(frames: str | Path):
    from mifkit.sources import open_source

    source = open_source(frames)
    files = getattr(source, "files", None)
    if files is not None:  # a sequence folder: a missing frame fails now, before any output exists
        absent = next((p for p in files if not Path(p).is_file()), None)
        if absent is not None:
            source.close()
            raise MifkitError(f"missing frame image ({len(files)} frames expected)", file=absent)
    return source


def _gt_rows(gt: str | Path, name: str) -> tuple[np.ndarray, Path]:
    """Considered gt rows of sequence `name` (frame, id, x1, y1, x2, y2) and its sequence folder."""
    from mifkit.io.mot import read_gt

    gt = Path(gt)
    folder = gt if (gt / "gt" / "gt.txt").is_file() else gt / name
    path = folder / "gt" / "gt.txt"
    if not path.is_file():
        raise MifkitError(f"no ground truth for sequence '{name}' (expected {path})", file=gt, key="--gt")
    rows = read_gt(path)
    rows = rows[rows[:, 6] != 0][:, :6].copy()
    rows[:, 4:6] += rows[:, 2:4]
    return rows, folder


def _results_path(results: str | Path, name: str) -> Path:
    path = Path(results)
    if path.is_dir():
        path = path / f"{name}.txt"
    if not path.is_file():
        raise MifkitError(f"result file not found (expected a file or a folder with {name}.txt)", file=path)
    return path


def _prepare(results, info, *, trail: int, gt, events: bool, title: str | None, hold: int,
             tmp: Path) -> _Panel:
    """A panel from a result file, a results folder or (R, 7) rows, validated against the frames."""
    from mifkit.io.mot import format_results

    if isinstance(results, np.ndarray):
        rows = np.asarray(results, dtype=np.float64).reshape(-1, 7)
        path = tmp / f"{info.name}-{id(results)}.txt"
        path.write_text(format_results(rows), encoding="utf-8")
    else:
        path = _results_path(results, info.name)
    rows = load_results(path, name=info.name, length=info.length, width=info.width, height=info.height)
    gt_rows, seq_events = None, None
    if gt is not None:
        gt_rows, gt_folder = _gt_rows(gt, info.name)
        if events:
            from mifkit.events import clear_events

            seq_events = clear_events(tmp, gt_folder, result_files={gt_folder.name: path})[gt_folder.name]
    elif events:
        raise MifkitError("--events needs --gt (the events are matches against the ground truth)", key="--events")
    return _Panel(rows, title=title, trail=trail, gt=gt_rows, events=seq_events, hold=hold)


def _frame_range(frames_range, length: int) -> tuple[int, int]:
    if frames_range is None:
        return 1, length
    if isinstance(frames_range, str):
        try:
            a, b = (int(p) if p else None for p in frames_range.split(":"))
        except ValueError:
            raise MifkitError(f"expected A:B frame numbers (e.g. 10:200), got {frames_range!r}",
                              key="--frames") from None
    else:
        a, b = frames_range
    a = 1 if a is None else a
    b = length if b is None else b
    if not 1 <= a <= b <= length:
        raise MifkitError(f"frames {a}:{b} are not within 1:{length} of the sequence", key="--frames")
    return a, b


def rendered_frames(results, frames: str | Path, *, trail: int = 30, gt=None, events: bool = False,
                    every: int = 1, frames_range=None, compare=None, names: tuple[str, str] | None = None,
                    hold: int = 15, scale: float = 1.0, progress: bool = False, on_open=None,
                    _tmp: Path | None = None):
    """Yield `(frame_number, image)` for every drawn frame (see `render_results` for the options);
    `on_open(info)` is called with the frame source's SequenceInfo once it is open."""
    if not isinstance(every, int) or every < 1:
        raise MifkitError(f"expected a positive integer, got {every!r}", key="--every")
    if not isinstance(trail, int) or trail < 0:
        raise MifkitError(f"expected a non-negative number of frames, got {trail!r}", key="--trail")
    if not scale > 0:
        raise MifkitError(f"expected a positive scale, got {scale!r}", key="--scale")
    own_tmp = _tmp is None
    tmp = Path(tempfile.mkdtemp(prefix="mifkit-render-")) if _tmp is None else _tmp
    source = _open_frames(frames)
    try:
        info = source.info
        if on_open is not None:
            on_open(info)
        if not info.length:
            raise MifkitError("the frame source reports no length (a live stream cannot be rendered)", file=frames)
        first, last = _frame_range(frames_range, info.length)
        titles = names or ((_label(results), _label(compare)) if compare is not None else (None, None))
        panels = [_prepare(results, info, trail=trail, gt=gt, events=events, title=titles[0], hold=hold, tmp=tmp)]
        if compare is not None:
            panels.append(_prepare(compare, info, trail=trail, gt=gt, events=events, title=titles[1], hold=hold,
                                   tmp=tmp))
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(range(first, last + 1, every)), unit="frame", desc=f"render {info.name}",
                       leave=False, disable=None)
        try:
            for frame, image in source:
                for panel in panels:
                    panel.advance(frame)
                if frame >= first and (frame - first) % every == 0:
                    drawn = [p.draw(image.copy() if len(panels) > 1 else image, frame) for p in panels]
                    out = drawn[0] if len(drawn) == 1 else np.hstack(drawn)
                    if scale != 1.0:
                        out = cv2.resize(out, (round(out.shape[1] * scale), round(out.shape[0] * scale)),
                                         interpolation=cv2.INTER_AREA)
                    yield frame, out
                    if bar is not None:
                        bar.update(1)
                if frame >= last:
                    break
            else:
                if frame < last:
                    raise MifkitError(f"the frames end at {frame}, before frame {last} (seqLength "
                                      f"{info.length})", file=frames)
        finally:
            if bar is not None:
                bar.close()
    finally:
        source.close()
        if own_tmp:
            shutil.rmtree(tmp, ignore_errors=True)


def _label(results) -> str:
    if isinstance(results, np.ndarray):
        return "tracks"
    path = Path(results)
    return path.name if path.is_dir() else path.parent.name or path.stem


# --------------------------------------------------------------------------------------------
# writers


class _Sink:
    """Writes frames under a temporary name beside `out`; `commit()` renames it into place."""

    def __init__(self, out: Path, fps: float) -> None:
        self.out = out
        self.fps = fps
        if out.exists() and out.is_dir() != (self.kind == "frames"):
            raise MifkitError("a folder is in the way" if out.is_dir() else "a file is in the way", file=out)
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            self.tmp = Path(self._make_tmp())
        except OSError as err:
            raise MifkitError(f"cannot write output: {err.strerror or err}", file=out) from None

    kind = "file"

    def _make_tmp(self) -> str:
        fd, name = tempfile.mkstemp(prefix=f".{self.out.stem}.", suffix=f".part{self.out.suffix}",
                                    dir=self.out.parent)
        os.close(fd)
        return name

    def write(self, image: np.ndarray) -> None:
        raise NotImplementedError

    def finish(self) -> None:
        """Flush what is buffered into the temporary output."""

    def commit(self) -> Path:
        self.finish()
        _plain_mode(self.tmp)
        os.replace(self.tmp, self.out)
        return self.out

    def abort(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True) if self.tmp.is_dir() else self.tmp.unlink(missing_ok=True)


class _VideoSink(_Sink):
    def __init__(self, out: Path, fps: float) -> None:
        super().__init__(out, fps)
        self.writer: cv2.VideoWriter | None = None

    def write(self, image: np.ndarray) -> None:
        if self.writer is None:
            fourcc = cv2.VideoWriter_fourcc(  # type: ignore[attr-defined]  # not in the stubs
                *("mp4v" if self.out.suffix.lower() in (".mp4", ".m4v", ".mov")
                                              else "MJPG"))
            self.writer = cv2.VideoWriter(str(self.tmp), fourcc, self.fps, (image.shape[1], image.shape[0]))
            if not self.writer.isOpened():
                raise MifkitError("cv2.VideoWriter cannot write this file (codec or folder)", file=self.out)
        self.writer.write(image)

    def finish(self) -> None:
        if self.writer is not None:
            self.writer.release()

    def abort(self) -> None:
        self.finish()
        super().abort()


class _JpegSink(_Sink):
    kind = "frames"

    def _make_tmp(self) -> str:
        return tempfile.mkdtemp(prefix=f".{self.out.name}.", suffix=".part", dir=self.out.parent)

    def write_numbered(self, frame: int, image: np.ndarray) -> None:
        ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
        if not ok:
            raise MifkitError("JPEG encoding failed", file=self.out)
        (self.tmp / f"{frame:06d}.jpg").write_bytes(data.tobytes())

    def commit(self) -> Path:
        _plain_mode(self.tmp)
        if not self.out.exists():
            os.replace(self.tmp, self.out)
            return self.out
        for item in sorted(self.tmp.iterdir()):  # into an existing folder: file by file
            os.replace(item, self.out / item.name)
        self.tmp.rmdir()
        return self.out


class _GifSink(_Sink):
    def __init__(self, out: Path, fps: float) -> None:
        super().__init__(out, fps)
        self.frames: list = []

    def write(self, image: np.ndarray) -> None:
        from PIL import Image

        rgb = Image.fromarray(np.ascontiguousarray(image[:, :, ::-1]))
        self.frames.append(rgb.quantize(colors=128, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE))

    def finish(self) -> None:
        if self.frames:
            self.frames[0].save(self.tmp, format="GIF", save_all=True, append_images=self.frames[1:],
                                duration=round(1000 / self.fps), loop=0, optimize=False)


def _plain_mode(path: Path) -> None:
    """The mode `open()` / `mkdir()` would give (temporary names are created private)."""
    mask = os.umask(0o022)
    os.umask(mask)
    os.chmod(path, (0o777 if path.is_dir() else 0o666) & ~mask)
    if path.is_dir():
        for item in path.iterdir():
            os.chmod(item, 0o666 & ~mask)


def _sink_for(out: Path, fps: float) -> _Sink:
    suffix = out.suffix.lower()
    if suffix == ".gif":
        return _GifSink(out, fps)
    if suffix in VIDEO_SUFFIXES:
        return _VideoSink(out, fps)
    if suffix:
        raise MifkitError(f"unknown output type {suffix!r}: expected a video ({', '.join(VIDEO_SUFFIXES)}), "
                          ".gif, or a folder for JPEG frames", file=out)
    return _JpegSink(out, fps)


def render_results(results, frames: str | Path, out: str | Path, *, trail: int = 30, gt=None,
                   events: bool = False, every: int = 1, frames_range=None, compare=None,
                   names: tuple[str, str] | None = None, hold: int = 15, scale: float = 1.0,
                   progress: bool = True) -> Path:
    """Draw `results` on `frames` and write `out`; returns `out`.

    results: a MOT result file, a folder holding `<sequence>.txt`, or (R, 7) rows
        frame, id, x1, y1, x2, y2, conf (what `Tracker.finish()` returns).
    frames: a MOTChallenge sequence folder (img1/) or a video file (anything `open_source` takes
        that has a length).
    out: `*.mp4` (also .avi/.mkv/.mov/.m4v), `*.gif`, or a folder (JPEG frames `000001.jpg`...).
    trail: centres drawn per id (0: none).  gt: a sequence folder or folder of sequences with
        gt/gt.txt, drawn 1 px white.  events: mark CLEAR FP / misses / switches (needs gt).
    every: draw every N-th frame.  frames_range: (A, B) or "A:B", 1-based, inclusive.
    compare: a second result drawn beside the first on the same frames (`names` titles both).
    hold: frames an identity switch stays marked.  scale: resize the drawn frames (e.g. 0.5)."""
    out = Path(out)
    opened: list = []
    with tempfile.TemporaryDirectory(prefix="mifkit-render-") as tmp:
        frames_iter = rendered_frames(results, frames, trail=trail, gt=gt, events=events, every=every,
                                      frames_range=frames_range, compare=compare, names=names, hold=hold,
                                      scale=scale, progress=progress, on_open=opened.append, _tmp=Path(tmp))
        sink = None
        try:
            for frame, image in frames_iter:
                if sink is None:  # inputs are validated by the first frame: only now touch `out`
                    sink = _sink_for(out, max(opened[0].frame_rate / every, 1.0))
                if isinstance(sink, _JpegSink):
                    sink.write_numbered(frame, image)
                else:
                    sink.write(image)
            if sink is None:
                raise MifkitError("no frames to render", file=frames)
            return sink.commit()
        except BaseException as err:
            if sink is not None:
                sink.abort()
            if isinstance(err, OSError) and not isinstance(err, MifkitError):
                raise MifkitError(f"cannot write output: {err.strerror or err}", file=out) from None
            raise
        finally:
            frames_iter.close()


# --------------------------------------------------------------------------------------------
# command line


def cmd_render(args) -> int:
    out = render_results(args.results, args.data, args.out, trail=args.trail, gt=args.gt, events=args.events,
                         every=args.every, frames_range=args.frames, compare=args.compare, hold=args.hold,
                         scale=args.scale, progress=not args.quiet)
    print(f"wrote {out}")
    return 0


def render_run(results_dir: Path, data: Path, out_dir: Path, *, gt: bool = True, progress: bool = True) -> list[Path]:
    """`mifkit run --render DIR`: one `DIR/<sequence>.mp4` per written result whose sequence has
    images (gt drawn where the sequence has it); returns the files written."""
    from mifkit.io.mot import find_sequences, read_seqinfo

    written = []
    for seq_dir in find_sequences(data):
        info = read_seqinfo(seq_dir)
        result = Path(results_dir) / f"{info.name}.txt"
        if info.image_dir is None or not result.is_file():
            print(f"render: {info.name} skipped ({'no images' if info.image_dir is None else 'no result file'})")
            continue
        has_gt = gt and (seq_dir / "gt" / "gt.txt").is_file()
        written.append(render_results(result, seq_dir, Path(out_dir) / f"{info.name}.mp4",
                                      gt=seq_dir if has_gt else None, progress=progress))
    return written


def register(subparsers) -> None:
    p = subparsers.add_parser("render", help="draw tracks (boxes, ids, trails, gt, CLEAR events) on their frames")
    p.add_argument("results", help="a result file <sequence>.txt or a folder holding one for the sequence")
    p.add_argument("--data", required=True, help="the sequence's frames: a MOTChallenge folder (img1/) or a video")
    p.add_argument("--out", required=True, help="FILE.mp4 (.avi .mkv .mov), FILE.gif, or a folder for JPEG frames")
    p.add_argument("--gt", help="sequence folder (or folder of sequences) with gt/gt.txt: drawn 1 px white")
    p.add_argument("--events", action="store_true",
                   help="mark CLEAR events against --gt: false positives (red cross), missed gt (magenta), "
                        "identity switches (yellow, old>new)")
    p.add_argument("--compare", metavar="RESULTS", help="a second result drawn beside the first (side by side)")
    p.add_argument("--trail", type=int, default=30, help="centres drawn per track (0: no trails)")
    p.add_argument("--every", type=int, default=1, help="draw every N-th frame")
    p.add_argument("--frames", metavar="A:B", help="only frames A to B (1-based, inclusive)")
    p.add_argument("--hold", type=int, default=15, help="frames an identity switch stays marked")
    p.add_argument("--scale", type=float, default=1.0, help="resize the drawn frames (e.g. 0.5 for a small GIF)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_render)
