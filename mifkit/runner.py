"""`mifkit run`: MOTChallenge sequence folders through a `Tracker`, one result file per sequence.

A thin client of `mifkit.tracker.Tracker`: it reads seqinfo.ini and det/det.txt, hands each frame's
detections (and, lazily, its image and any cached camera warp) to `Tracker.update`, and writes
`Tracker.finish()` atomically. The camera-motion cache (GMC files) is a file concern and lives here.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from mifkit.config import DetectionParams, Pipeline
from mifkit.errors import MifkitError
from mifkit.io.mot import (
    DetectionTable,
    ImageLoader,
    find_sequences,
    preflight_sequences,
    read_detections,
    read_seqinfo,
    write_results,
)
from mifkit.io.paths import safe_output_path
from mifkit.plugins import Registry
from mifkit.scores import make_score_scale, scale_for_detector
from mifkit.stages import SequenceInfo, Stage
from mifkit.tracker import TIMED, DetectionFilter, Tracker, stage_params_record

__all__ = ["TIMED", "RunOptions", "SequenceResult", "CameraMotionSource", "preprocess_detections",
           "track_sequence", "run", "timing_table"]


@dataclass
class RunOptions:
    camera_motion_dir: Path | None = None
    progress: bool = True


@dataclass
class SequenceResult:
    name: str
    rows: np.ndarray  # (R, 7) frame, id, x1, y1, x2, y2, score
    frames: int
    loop_seconds: float  # time inside Tracker.update (no file reading or writing)
    stage_seconds: dict[str, float] = field(default_factory=dict)
    stats: dict[str, float | int] = field(default_factory=dict)


def preprocess_detections(table: DetectionTable, params: DetectionParams, score_scale: str = "auto") -> DetectionTable:
    """The detections a Tracker keeps from a whole table (the per-frame `DetectionFilter`, frame by
    frame), for clients that need them without tracking (benchmarks' baselines)."""
    filt = DetectionFilter(params, make_score_scale(score_scale, params.score_anchors))
    bounds = np.searchsorted(table.frames, np.unique(table.frames), side="left").tolist() + [len(table)]
    kept = []
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        rows = filt(table.boxes[lo:hi], table.scores[lo:hi])[2]
        kept.append(lo + (np.arange(hi - lo) if rows is None else rows))
    return table.select(np.concatenate(kept) if kept else np.zeros(0, dtype=np.intp))

class CameraMotionSource:
    """Per-frame camera warps: from a camera-motion file when one exists, else from the camera stage,
    else (camera stage 'none') the identity: a static camera, with `identity` set for the notice.

    With a camera-motion folder given, warps computed from images are written there afterwards
    (same format) with a source record of the camera stage and its parameters, so a second run with
    the same settings reads them instead of recomputing, and a run with other settings recomputes
    (and replaces them) instead of using stale warps. A file without a source record is an input
    (the shared GMC files): it is used as given."""

    def __init__(self, stage: Stage, seq: SequenceInfo, directory: Path | None, motion_name: str) -> None:
        from mifkit.camera import files

        self.stage = stage
        self.seq = seq
        self.directory = directory
        self.cached: np.ndarray | None = None
        self.computed: list[np.ndarray] = []
        self.path = None
        self.stale = False  # a cache of other camera settings was found and is recomputed
        # No camera stage and no file: every warp is the identity (Ic = 0, a static camera), which the
        # Tracker does itself (stat camera.identity_warps); `mifkit run` prints a one-line notice.
        self.identity = False
        self.source = files.canonical_source({"use": stage.name, "params": stage_params_record(stage.params)}) \
            if stage.active else None
        if directory is not None:
            self.path = files.find_camera_motion(directory, seq.name)
            if self.path is not None:
                recorded = files.read_camera_source(self.path)
                self.stale = recorded is not None and self.source is not None and recorded != self.source
                if not self.stale:
                    self.cached = files.read_camera_motion(self.path, n_frames=seq.length)
        if self.cached is None:
            if not stage.active:
                self.identity = True
            elif not seq.has_images:
                if self.stale:
                    where = f"{self.path} was computed with other camera settings ({files.source_path(self.path)})"  # type: ignore[arg-type]
                elif directory:
                    where = f"no {files.camera_motion_filename(seq.name)} in {directory}"
                else:
                    where = "no --camera-motion folder was given"
                raise MifkitError(f"motion stage '{motion_name}' needs camera motion for sequence '{seq.name}': "
                                  f"it has no images and {where}", key="--camera-motion")

    def record(self, warp: np.ndarray | None) -> None:
        if self.cached is None and warp is not None:
            self.computed.append(warp)

    def finish(self) -> None:
        if self.cached is None and self.directory is not None and len(self.computed) == self.seq.length:
            from mifkit.camera import files

            target = Path(self.directory) / files.camera_motion_filename(self.seq.name)
            try:
                # An empty record (matches no camera stage) while the warps are replaced, then the real
                # one: a crash in between never leaves a record that vouches for the wrong warps.
                files.write_camera_source(target, {})
                files.write_camera_motion(target, np.stack(self.computed))
                files.write_camera_source(target, self.source)  # type: ignore[arg-type]
            except OSError:
                pass  # a read-only cache folder is fine: the run's result does not depend on it


def sequence_score_scale(pipeline: Pipeline, seq: SequenceInfo) -> str:
    """The pipeline's score scale, made concrete for MOT17's named detectors (DPM, FRCNN, SDP)."""
    return scale_for_detector(pipeline.detections.score_scale, seq.detector)


def check_images(stages: dict[str, Stage], seq: SequenceInfo) -> None:
    for kind, stage in stages.items():
        if stage.needs_images and stage.active and not seq.has_images:
            raise MifkitError(f"{kind} stage '{stage.name}' needs images, but sequence '{seq.name}' has none "
                              f"(no {seq.image_ext} files in its image folder)", key=f"{kind}.use")


def track_sequence(seq_dir: Path, pipeline: Pipeline, registry: Registry, options: RunOptions,
                   progress=None) -> SequenceResult:
    seq = read_seqinfo(seq_dir)
    table = read_detections(seq_dir / "det" / "det.txt", seq)
    tracker = Tracker(pipeline, frame_size=(seq.width, seq.height), fps=seq.frame_rate, name=seq.name,
                      score_scale=sequence_score_scale(pipeline, seq), registry=registry, image_dir=seq.image_dir)
    check_images(tracker.stages, seq)
    cameras = CameraMotionSource(tracker.stages["camera"], seq, options.camera_motion_dir,
                                 pipeline.stages["motion"].name) if tracker.uses_camera_motion else None
    loader = ImageLoader(seq) if seq.has_images else None
    bounds = np.searchsorted(table.frames, np.arange(1, seq.length + 2), side="left").tolist()
    boxes, scores = table.boxes, table.scores
    update = tracker.update
    cached = cameras.cached if cameras is not None else None  # warps read from a file, else estimated
    for f in range(1, seq.length + 1):
        lo, hi = bounds[f - 1], bounds[f]
        image = partial(loader, f) if loader is not None else None
        # read_detections and read_camera_motion validated the whole files, with file:line errors
        update(boxes[lo:hi], scores[lo:hi], image=image, camera_warp=None if cached is None else cached[f - 1],
               check_input=False)
        if cameras is not None and cached is None:
            cameras.record(tracker.last_camera_warp)
        if progress is not None and f % 50 == 0:
            progress.update(50)
    if progress is not None:
        progress.update(seq.length % 50)
    if loader is not None:
        loader.close()
    if cameras is not None:
        cameras.finish()
    rows = tracker.finish()
    stats = tracker.stats()
    if cameras is not None and cameras.stale:
        stats["camera_motion.stale_cache_recomputed"] = 1
    if cameras is not None and cameras.identity:
        stats["camera_motion.static_assumed"] = 1  # sequences run with Ic = 0 (no camera stage, no file)
    t = tracker.timings
    return SequenceResult(seq.name, rows, seq.length, t.loop_seconds, dict(t.stage_seconds), stats)


def _worker(args) -> SequenceResult:
    seq_dir, pipeline_path, overrides, options, allow = args
    from mifkit.config import resolve_pipeline
    from mifkit.plugins import build_registry

    if allow is not None:
        os.environ["MIFKIT_PLUGINS"] = allow
    registry = build_registry()
    pipeline = resolve_pipeline(pipeline_path, registry, overrides)
    return track_sequence(seq_dir, pipeline, registry, options)


def run(pipeline: Pipeline, registry: Registry, data: Path, out_dir: Path, options: RunOptions, *,
        jobs: int = 1, overrides: list[str] | None = None, executor=None) -> list[SequenceResult]:
    """Track every sequence under `data`, writing OUT/<sequence>.txt; returns per-sequence results.

    `executor` (`mifkit.executors`: local or Ray) tracks one sequence per task; results come back
    in sequence order and are written here, so they do not depend on the executor."""
    seq_dirs = find_sequences(data)
    # every input checked before any tracking work or result file: names unique, image sizes, det files
    total = sum(info.length for info in preflight_sequences(seq_dirs))
    results: list[SequenceResult] = []
    bar = None
    if options.progress:
        from tqdm import tqdm

        bar = tqdm(total=total, unit="frame", desc=pipeline.name, leave=False, disable=None)
    try:
        remote = executor is not None and executor.remote
        if (remote or (jobs > 1 and len(seq_dirs) > 1)) and pipeline.source is not None:
            from mifkit.executors import LocalExecutor

            allow = os.environ.get("MIFKIT_PLUGINS")
            tasks = [(s, pipeline.source, list(overrides or []), options, allow) for s in seq_dirs]
            pool = executor if remote else LocalExecutor(jobs)
            for result in pool.map(_worker, tasks):
                write_results(safe_output_path(out_dir, result.name, ".txt"), result.rows)
                results.append(result)
                if bar is not None:
                    bar.update(result.frames)
        else:
            for seq_dir in seq_dirs:
                result = track_sequence(seq_dir, pipeline, registry, options, progress=bar)
                write_results(safe_output_path(out_dir, result.name, ".txt"), result.rows)
                results.append(result)
    finally:
        if bar is not None:
            bar.close()
    return results


def print_stats(stats_per_run) -> dict[str, float | int]:
    """The stage counters of several runs added up and printed one per line, sorted; returned too
    (the callers add notices for some of them)."""
    total: dict[str, float | int] = {}
    for stats in stats_per_run:
        for k, v in stats.items():
            total[k] = total.get(k, 0) + v
    for k in sorted(total):
        print(f"{k}: {total[k]}")
    return total


def timing_table(results: list[SequenceResult]) -> str:
    """ms/frame of each stage and the frame loop's frames/s, over all sequences."""
    frames = sum(r.frames for r in results)
    loop = sum(r.loop_seconds for r in results)
    lines = [f"{'stage':<12} {'ms/frame':>9}"]
    for kind in TIMED:
        total = sum(r.stage_seconds.get(kind, 0.0) for r in results)
        lines.append(f"{kind:<12} {1000 * total / max(frames, 1):9.3f}")
    lines.append(f"{'loop':<12} {1000 * loop / max(frames, 1):9.3f}   ({frames / loop if loop > 0 else 0:.0f} frames/s "
                 f"over {frames} frames)")
    return "\n".join(lines)
