"""`mifkit track SOURCE...`: videos, image folders, cameras or streams, with a detector, through a `Tracker`.

Writes OUT/<name>.txt (MOTChallenge rows of `Tracker.finish()`, what `mifkit eval` scores) and
OUT/<name>.jsonl (the online output, one line per frame: what a live client saw) per source.

One source is tracked in this process and its online output is streamed to a temporary file and
renamed into place at the end, so memory does not grow with a live stream; Ctrl-C stops cleanly:
what was tracked so far is post-processed and written, and the exit status is 130.

Several sources (several SOURCE arguments, a folder of videos or of sequence folders, a glob of
videos) are one task each, handed to an executor (`--executor local|ray`, `--jobs N`, the same
engines as `mifkit run`); each task returns its rows and online lines and this process writes
them in source order, so the files do not depend on the executor or on the order tasks finish.
"""

from __future__ import annotations

import glob as globlib
import io
import json
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Callable
from urllib.parse import urlsplit

import numpy as np

from mifkit.errors import MifkitError

DEFAULT_PIPELINE = "mift"
DETECTION_SUFFIXES = (".txt", ".csv", ".jsonl")
"""Per-source detection files looked up in a `--detections` folder: <name>.txt (MOT), .csv, .jsonl."""


def build_detector(name: str, settings: list[str], registry, info):
    """The detector stage `name` with `key=value` settings, validated like a pipeline's params."""
    from mifkit.config import check_stage_params, parse_override
    from mifkit.params import build_params

    entry = registry.get("detector", name)
    if entry is None:
        import difflib

        names = registry.names("detector")
        close = difflib.get_close_matches(name, names, n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise MifkitError(f"unknown detector {name!r}; available: {', '.join(names) or '(none)'}{hint}",
                          key="--detector")
    raw: dict = {}
    for text in settings:
        key, value = parse_override(text)
        if len(key) != 1:
            raise MifkitError(f"expected a parameter name of detector '{name}', got {'.'.join(key)!r}",
                              key="--detector-set")
        raw[key[0]] = value
    params = build_params(entry.cls.Params, raw, prefix="detector.params")
    check_stage_params(entry.cls, params, "detector.params")
    return entry.cls(params, info)


def _given(image: np.ndarray) -> Callable[[int], np.ndarray]:
    """A `Frame` loader for an image the source already decoded."""
    return lambda _index: image


def _frame_json(tracks) -> str:
    return json.dumps({"frame": tracks.frame, "tracks": [
        {"id": int(i), "box": [round(float(v), 2) for v in b], "score": round(float(s), 4), "det_index": int(d)}
        for i, b, s, d in zip(tracks.ids.tolist(), tracks.boxes, tracks.scores.tolist(), tracks.det_index.tolist())]},
        separators=(",", ":"))


# ------------------------------------------------------------------------------------------- settings

@dataclass(frozen=True)
class TrackSettings:
    """Everything a task needs besides its source, as plain picklable values (paths absolute, so a
    worker in another process or on a Ray node resolves them the same way)."""

    pipeline: str
    overrides: tuple[str, ...] = ()
    detector: str | None = None
    detector_set: tuple[str, ...] = ()
    detections_format: str = "auto"
    score_scale: str | None = None
    fps: float | None = None
    max_frames: int | None = None
    plugins: str | None = None  # MIFKIT_PLUGINS of the command, handed to workers
    online_only: bool = False  # no rows kept for Tracker.finish (bounded memory on a live stream)


@dataclass
class SourceResult:
    name: str
    rows: np.ndarray  # (R, 7) of Tracker.finish()
    frames: int
    loop_seconds: float
    stage_seconds: dict[str, float] = field(default_factory=dict)
    stats: dict[str, float | int] = field(default_factory=dict)
    interrupted: bool = False
    online: bytes | None = None  # the .jsonl lines, when the task returns them instead of streaming


def _settings(args) -> TrackSettings:
    pipeline = args.pipeline
    if Path(pipeline).is_file():
        pipeline = os.path.abspath(pipeline)
    return TrackSettings(pipeline=pipeline, overrides=tuple(args.set), detector=args.detector,
                         detector_set=tuple(args.detector_set), detections_format=args.detections_format,
                         score_scale=args.score_scale, fps=args.fps, max_frames=args.max_frames,
                         plugins=os.environ.get("MIFKIT_PLUGINS"), online_only=args.online_only)


def _build(info, settings: TrackSettings, detections: str | None, registry, pipeline):
    """(detector, tracker) of one source; built before any output file is opened, so a bad
    detector or detection file writes nothing."""
    from mifkit.tracker import Tracker

    if detections is not None:
        detector = build_detector("file", [f"path={detections}", f"format={settings.detections_format}",
                                           *settings.detector_set], registry, info)
    else:
        detector = build_detector(settings.detector or "hog", list(settings.detector_set), registry, info)
    tracker = Tracker(pipeline, frame_size=(info.width, info.height), fps=info.frame_rate, name=info.name,
                      score_scale=settings.score_scale, registry=registry, offline=not settings.online_only)
    return detector, tracker


def _track_source(source, detector, tracker, settings: TrackSettings, write: Callable[[bytes], None],
                  progress: bool) -> SourceResult:
    """Track an opened source to its end (or `max_frames`, or Ctrl-C): online lines to `write`."""
    from mifkit.stages import Frame

    info = source.info
    pipeline = tracker.pipeline
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=source.total, unit="frame", desc=f"{pipeline.name} {info.name}", leave=False, disable=None)
    interrupted = False
    frames = 0
    try:
        for index, image in source:
            if settings.max_frames is not None and index > settings.max_frames:
                break
            dets = detector.detect(Frame(index, info, _given(image)))
            tracks = tracker.update(dets.boxes, dets.scores, image=image)
            write(_frame_json(tracks).encode("utf-8") + b"\n")
            frames = index
            if bar is not None:
                bar.update(1)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if bar is not None:
            bar.close()
    rows = tracker.finish() if tracker.offline else np.zeros((0, 7))
    t = tracker.timings
    stats = tracker.stats() | {f"detector.{k}": v for k, v in detector.stats().items()}
    return SourceResult(info.name, rows, frames, t.loop_seconds, dict(t.stage_seconds), stats, interrupted)


def track_task(task: tuple[str, str | None, TrackSettings]) -> SourceResult:
    """One source of a multi-source run, tracked where the executor puts it; returns its rows and
    online lines for the caller to write (so a Ray node needs no access to the output folder)."""
    spec, detections, settings = task
    from mifkit.config import resolve_pipeline
    from mifkit.plugins import build_registry
    from mifkit.sources import open_source

    if settings.plugins is not None:
        os.environ["MIFKIT_PLUGINS"] = settings.plugins
    registry = build_registry()
    pipeline = resolve_pipeline(settings.pipeline, registry, list(settings.overrides))
    buffer = io.BytesIO()

    def write(line: bytes) -> None:
        buffer.write(line)

    with open_source(spec, fps=settings.fps) as source:
        detector, tracker = _build(source.info, settings, detections, registry, pipeline)
        result = _track_source(source, detector, tracker, settings, write, progress=False)
    if result.interrupted:  # a task is all or nothing: Ctrl-C ends the whole run
        raise KeyboardInterrupt
    result.online = buffer.getvalue()
    return result


# -------------------------------------------------------------------------------------------- sources

def is_live(spec: str) -> bool:
    """A camera index or a live stream URL (no end, nothing to preflight twice)."""
    from mifkit.sources import STREAM_SCHEMES

    if Path(spec).expanduser().exists():
        return False
    if re.fullmatch(r"\d+", spec):
        return True
    scheme = urlsplit(spec).scheme.lower()
    return scheme in STREAM_SCHEMES and scheme not in ("http", "https")


def expand_sources(specs: list[str]) -> list[str]:
    """Each SOURCE as given, except that a folder holding no images but videos or MOTChallenge
    sequence folders, and a glob matching only videos, stand for each of those (natural order)."""
    from mifkit.sources import IMAGE_EXTENSIONS, VIDEO_EXTENSIONS, natural_key

    out: list[str] = []
    for spec in specs:
        path = Path(spec).expanduser()
        if path.is_dir() and not (path / "seqinfo.ini").is_file():
            entries = sorted(path.iterdir(), key=natural_key)
            if not any(p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS for p in entries):
                videos = [p for p in entries if p.is_file() and p.suffix.lower() in VIDEO_EXTENSIONS]
                sequences = [p for p in entries if p.is_dir() and (p / "seqinfo.ini").is_file()]
                if videos or sequences:
                    out.extend(str(p) for p in videos + sequences)
                    continue
        elif not path.exists() and any(ch in spec for ch in "*?["):
            files = sorted((Path(p) for p in globlib.glob(str(path), recursive=True) if Path(p).is_file()),
                           key=natural_key)
            if files and all(p.suffix.lower() in VIDEO_EXTENSIONS for p in files):
                out.extend(str(p) for p in files)
                continue
        out.append(spec)
    return out


def detections_for(given: str | None, name: str, many: bool) -> str | None:
    """The detection file of the source `name`: `--detections` itself (one source), a path with
    `{name}` in it, or `<folder>/<name>.txt|.csv|.jsonl`."""
    if given is None:
        return None
    if "{name}" in given:
        path = Path(given.replace("{name}", name))
        if not path.is_file():
            raise MifkitError(f"no detection file for source '{name}'", file=path, key="--detections")
        return os.path.abspath(path)
    folder = Path(given)
    if folder.is_dir():
        found = [folder / f"{name}{s}" for s in DETECTION_SUFFIXES if (folder / f"{name}{s}").is_file()]
        if len(found) != 1:
            what = "none" if not found else " and ".join(p.name for p in found)
            raise MifkitError(f"expected one detection file {name}.txt, {name}.csv or {name}.jsonl for source "
                              f"'{name}', found {what}", file=folder, key="--detections")
        return os.path.abspath(found[0])
    if many:
        raise MifkitError("with several sources, --detections must be a folder of <name>.txt|.csv|.jsonl files "
                          "or a path with {name} in it", file=given, key="--detections")
    return given  # one source: the file as the user named it (its errors name it so)


def _preflight(specs: list[str]) -> list[tuple[str, str]]:
    """(spec, name) of every source, each opened once (its first frame decoded) before any tracking,
    so a broken file or two sources with the same output name fail before work is done."""
    from mifkit.sources import open_source

    named: list[tuple[str, str]] = []
    seen: dict[str, str] = {}
    for spec in specs:
        if is_live(spec):
            raise MifkitError("a camera or live stream is tracked on its own, not as one of several sources",
                              file=spec, key="source")
        with open_source(spec) as source:
            name = source.info.name
        if name in seen:
            raise MifkitError(f"two sources are named '{name}' ({seen[name]} and {spec}), so their outputs "
                              f"{name}.txt / {name}.jsonl would collide; rename one or track them apart",
                              key="source")
        seen[name] = spec
        named.append((spec, name))
    return named


# ---------------------------------------------------------------------------------------------- command

def _report(pipeline_name: str, results: list[SourceResult], out_dir: Path) -> dict[str, float | int]:
    from mifkit.runner import SequenceResult, print_stats, timing_table

    print(timing_table([SequenceResult(r.name, r.rows, r.frames, r.loop_seconds, r.stage_seconds) for r in results]))
    stats = print_stats(r.stats for r in results)
    if stats.get("camera.identity_warps"):
        print(f"notice: motion stage '{pipeline_name}' uses camera motion, but the pipeline has "
              f"no camera stage: a static camera was assumed (--set camera.use=flow estimates it from the frames)",
              file=sys.stderr)
    return stats


def _summary(pipeline_name: str, r: SourceResult, result_path: Path) -> str:
    fps = r.frames / r.loop_seconds if r.loop_seconds > 0 else 0.0
    tracks = len(np.unique(r.rows[:, 1])) if len(r.rows) else 0
    return (f"{pipeline_name}: {r.name}, {r.frames} frame(s), {tracks} track(s) -> {result_path} and "
            f"{result_path.stem}.jsonl ({fps:.1f} frames/s in the tracker)")


def cmd_track(args) -> int:
    from mifkit.config import resolve_pipeline
    from mifkit.io.paths import check_output_dir
    from mifkit.plugins import build_registry

    if args.detections and args.detector:
        raise MifkitError("give either --detections FILE or --detector NAME, not both", key="--detections")
    registry = build_registry()
    pipeline = resolve_pipeline(args.pipeline, registry, args.set)
    out_dir = Path(args.out)
    check_output_dir(out_dir)
    specs = expand_sources([str(s) for s in args.source])
    if args.online_only and (len(specs) > 1 or args.executor != "local" or args.render):
        raise MifkitError("--online-only tracks one source locally and writes only its .jsonl (no --render, "
                          "which draws the offline rows)", key="--online-only")
    if len(specs) == 1 and args.executor == "local":
        return _track_one(args, specs[0], registry, pipeline, out_dir)
    return _track_many(args, specs, pipeline, out_dir)


def _track_one(args, spec: str, registry, pipeline, out_dir: Path) -> int:
    from mifkit.io.atomic import atomic_stream, atomic_write_text
    from mifkit.io.mot import format_results
    from mifkit.io.paths import safe_output_path
    from mifkit.sources import open_source

    settings = _settings(args)
    with open_source(spec, fps=args.fps) as source:
        name = source.info.name
        result_path = safe_output_path(out_dir, name, ".txt")
        online_path = safe_output_path(out_dir, name, ".jsonl")
        detections = detections_for(args.detections, name, many=False)
        detector, tracker = _build(source.info, settings, detections, registry, pipeline)
        with atomic_stream(online_path) as online:  # the online output is written as it is produced
            def write(line: bytes, online: IO[bytes] = online) -> None:
                online.write(line)
                online.flush()  # a frame's line is readable (tail -f the .part file) once it is tracked

            result = _track_source(source, detector, tracker, settings, write, not args.quiet)
            if not settings.online_only:
                atomic_write_text(result_path, format_results(result.rows))
    if settings.online_only:
        print(f"{pipeline.name}: {name}, {result.frames} frame(s) -> {online_path} (online output only)")
    else:
        print(_summary(pipeline.name, result, result_path))
    _report(pipeline.stages["motion"].name, [result], out_dir)
    if args.render and not result.interrupted:
        from mifkit.render import render_results

        render_results(result.rows, spec, args.render, progress=not args.quiet)
    if result.interrupted:
        print(f"mifkit: interrupted after frame {result.frames}: what was tracked so far is written", file=sys.stderr)
        return 130
    return 0


def _track_many(args, specs: list[str], pipeline, out_dir: Path) -> int:
    from mifkit.executors import make_executor
    from mifkit.io.atomic import atomic_write_bytes, atomic_write_text
    from mifkit.io.mot import format_results
    from mifkit.io.paths import safe_output_path

    named = _preflight(specs)
    many = len(named) > 1
    settings = _settings(args)
    tasks = [(os.path.abspath(spec) if Path(spec).exists() else spec, detections_for(args.detections, name, many),
              settings) for spec, name in named]
    paths = [(safe_output_path(out_dir, name, ".txt"), safe_output_path(out_dir, name, ".jsonl")) for _, name in named]
    render_dir = Path(args.render) if args.render else None
    if render_dir is not None and render_dir.suffix:
        raise MifkitError("with several sources, --render names a folder (one <name>.mp4 per source)",
                          file=render_dir, key="--render")
    executor = make_executor(args.executor, jobs=args.jobs, ray_address=args.ray_address)
    results: list[SourceResult] = []
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), unit="source", desc=pipeline.name, leave=False, disable=None)
    try:
        for (result_path, online_path), result, (spec, _, _) in zip(paths, executor.map(track_task, tasks), tasks):
            assert result.online is not None  # track_task always returns the online lines
            atomic_write_bytes(online_path, result.online)
            atomic_write_text(result_path, format_results(result.rows))
            result.online = None
            results.append(result)
            if bar is not None:
                bar.update(1)
            print(_summary(pipeline.name, result, result_path))
            if render_dir is not None:
                from mifkit.render import render_results

                render_results(result.rows, spec, safe_output_path(render_dir, result.name, ".mp4"),
                               progress=not args.quiet)
    except KeyboardInterrupt:
        print(f"mifkit: interrupted: {len(results)} of {len(tasks)} source(s) tracked and written", file=sys.stderr)
        return 130
    finally:
        if bar is not None:
            bar.close()
    print(f"{pipeline.name}: {len(results)} source(s) -> {out_dir}")
    _report(pipeline.stages["motion"].name, results, out_dir)
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("track", help="track videos, image folders, a camera or a stream with a detector")
    p.add_argument("source", nargs="+",
                   help="video file, image folder or glob, MOTChallenge sequence folder, camera index (0) or stream "
                        "URL; several, a folder of videos or sequences, or a glob of videos: one task per source")
    p.add_argument("--detections", help="detections of the source: MOT det.txt, CSV with a header, or JSON lines; "
                                        "for several sources a folder of <name>.txt|.csv|.jsonl or a path with {name}")
    p.add_argument("--detections-format", default="auto", help="auto, mot, csv or jsonl")
    p.add_argument("--detector", help="detector stage (see `mifkit stages --kind detector`); default: hog")
    p.add_argument("--detector-set", action="append", default=[], metavar="KEY=VALUE",
                   help="a parameter of the detector, e.g. model=yolox_s.onnx (repeatable)")
    p.add_argument("--pipeline", default=DEFAULT_PIPELINE, help="shipped pipeline name or YAML (default: mift)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a pipeline key")
    from mifkit.scores import SCALES

    p.add_argument("--score-scale", choices=SCALES,
                   help="how the detector's scores map onto the pipeline's thresholds (default: the pipeline's)")
    p.add_argument("--fps", type=float, help="frame rate, for sources that report none")
    p.add_argument("--max-frames", type=int, help="stop after this many frames (live sources)")
    p.add_argument("--online-only", action="store_true",
                   help="write only <name>.jsonl, the online output, and keep no rows for the offline <name>.txt: "
                        "memory stays bounded on a camera or stream that runs for days")
    p.add_argument("--out", required=True, help="folder for <name>.txt (MOT rows) and <name>.jsonl (online output)")
    p.add_argument("--render", help="also draw the tracks into this video (.mp4) or folder of JPEG frames; "
                                    "for several sources a folder of <name>.mp4")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    from mifkit.cli import positive_int
    from mifkit.executors import add_executor_options

    p.add_argument("--jobs", type=positive_int, default=1, help="sources tracked in parallel (local executor)")
    add_executor_options(p)
    p.set_defaults(func=cmd_track)
