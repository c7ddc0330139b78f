"""`mifkit track SOURCE`: a video, image folder, camera or stream, with a detector, through a `Tracker`.

Writes OUT/<name>.txt (MOTChallenge rows of `Tracker.finish()`, what `mifkit eval` scores) and
OUT/<name>.jsonl (the online output, one line per frame: what a live client saw, streamed to a
temporary file and renamed into place at the end, so memory does not grow with a live stream). Ctrl-C stops
cleanly: what was tracked so far is post-processed and written, and the exit status is 130.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Callable

import numpy as np

from mifkit.errors import MifkitError

DEFAULT_PIPELINE = "mift"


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


def cmd_track(args) -> int:
    from mifkit.config import resolve_pipeline
    from mifkit.io.atomic import atomic_stream, atomic_write_text
    from mifkit.io.mot import format_results
    from mifkit.io.paths import check_output_dir, safe_output_path
    from mifkit.plugins import build_registry
    from mifkit.sources import open_source
    from mifkit.stages import Frame
    from mifkit.tracker import Tracker

    if args.detections and args.detector:
        raise MifkitError("give either --detections FILE or --detector NAME, not both", key="--detections")
    registry = build_registry()
    pipeline = resolve_pipeline(args.pipeline, registry, args.set)
    out_dir = Path(args.out)
    check_output_dir(out_dir)
    source = open_source(args.source, fps=args.fps)
    with source:
        info = source.info
        if args.detections:
            detector = build_detector("file", [f"path={args.detections}", f"format={args.detections_format}"]
                                      + args.detector_set, registry, info)
        else:
            detector = build_detector(args.detector or "hog", args.detector_set, registry, info)
        tracker = Tracker(pipeline, frame_size=(info.width, info.height), fps=info.frame_rate, name=info.name,
                          score_scale=args.score_scale, registry=registry)
        result_path = safe_output_path(out_dir, info.name, ".txt")
        online_path = safe_output_path(out_dir, info.name, ".jsonl")
        bar = None
        if not args.quiet:
            from tqdm import tqdm

            bar = tqdm(total=source.total, unit="frame", desc=f"{pipeline.name} {info.name}", leave=False,
                       disable=None)
        interrupted = False
        frames = 0
        with atomic_stream(online_path) as online:  # the online output is written as it is produced
            try:
                for index, image in source:
                    if args.max_frames is not None and index > args.max_frames:
                        break
                    dets = detector.detect(Frame(index, info, _given(image)))
                    tracks = tracker.update(dets.boxes, dets.scores, image=image)
                    online.write(_frame_json(tracks).encode("utf-8") + b"\n")
                    online.flush()  # a frame's line is readable (tail -f the .part file) once it is tracked
                    frames = index
                    if bar is not None:
                        bar.update(1)
            except KeyboardInterrupt:
                interrupted = True
            finally:
                if bar is not None:
                    bar.close()
            rows = tracker.finish()
            atomic_write_text(result_path, format_results(rows))
    t = tracker.timings
    fps = t.frames / t.loop_seconds if t.loop_seconds > 0 else 0.0
    print(f"{pipeline.name}: {info.name}, {frames} frame(s), {len(np.unique(rows[:, 1])) if len(rows) else 0} "
          f"track(s) -> {result_path} and {online_path.name} ({fps:.1f} frames/s in the tracker)")
    from mifkit.runner import SequenceResult, timing_table

    print(timing_table([SequenceResult(info.name, rows, t.frames, t.loop_seconds, dict(t.stage_seconds))]))
    stats = tracker.stats() | {f"detector.{k}": v for k, v in detector.stats().items()}
    for k in sorted(stats):
        print(f"{k}: {stats[k]}")
    if stats.get("camera.identity_warps"):
        print(f"notice: motion stage '{pipeline.stages['motion'].name}' uses camera motion, but the pipeline has "
              f"no camera stage: a static camera was assumed (--set camera.use=ecc estimates it from the frames)",
              file=sys.stderr)
    if args.render and not interrupted:
        from mifkit.render import render_results

        render_results(rows, args.source, args.render, progress=not args.quiet)
    if interrupted:
        print(f"mifkit: interrupted after frame {frames}: what was tracked so far is written", file=sys.stderr)
        return 130
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("track", help="track a video, image folder, camera or stream with a detector")
    p.add_argument("source", help="video file, image folder or glob, MOTChallenge sequence folder, camera index "
                                  "(0) or stream URL")
    p.add_argument("--detections", help="detections of the source: MOT det.txt, CSV with a header, or JSON lines")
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
    p.add_argument("--out", required=True, help="folder for <name>.txt (MOT rows) and <name>.jsonl (online output)")
    p.add_argument("--render", help="also draw the tracks into this video (.mp4) or folder of JPEG frames")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_track)
