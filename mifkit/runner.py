"""The runner: owns the frame loop and the track store, and calls one stage per kind.

Per frame: camera warp (if the motion stage uses it) -> motion predict -> blocking candidates ->
ReID embeddings -> motion / appearance distances for candidate pairs -> association -> update of
matched tracks -> lifecycle (births, report, deaths). After the last frame the lifecycle stage
post-processes the whole result, and one MOTChallenge file per sequence is written atomically.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, is_dataclass
from pathlib import Path

import numpy as np

from mifkit.config import DetectionParams, Pipeline
from mifkit.errors import MifkitError
from mifkit.geometry import nms
from mifkit.io.mot import DetectionTable, ImageLoader, find_sequences, read_detections, read_seqinfo, write_results
from mifkit.plugins import Registry
from mifkit.stages import (KINDS, AssociationInput, Detections, Frame, Matches, SequenceInfo, Stage)
from mifkit.tracks import TrackStore

TIMED = ("camera", "motion", "blocking", "reid", "appearance", "association", "lifecycle")


@dataclass
class RunOptions:
    camera_motion_dir: Path | None = None
    progress: bool = True


@dataclass
class SequenceResult:
    name: str
    rows: np.ndarray  # (R, 7) frame, id, x1, y1, x2, y2, score
    frames: int
    loop_seconds: float  # the frame loop only (no file reading or writing)
    stage_seconds: dict[str, float] = field(default_factory=dict)
    stats: dict[str, float | int] = field(default_factory=dict)


def preprocess_detections(table: DetectionTable, params: DetectionParams, seq: SequenceInfo) -> DetectionTable:
    """Score threshold, minimum height and optional per-frame NMS, as the pipeline declares."""
    threshold = params.min_score
    if seq.detector is not None and seq.detector in params.min_score_per_detector:
        threshold = params.min_score_per_detector[seq.detector]
    keep = np.ones(len(table), dtype=bool)
    if threshold is not None:
        keep &= table.scores >= threshold
    if params.min_height > 0:
        keep &= (table.boxes[:, 3] - table.boxes[:, 1]) >= params.min_height
    table = table.select(keep)
    if params.nms_iou is not None and len(table):
        bounds = np.searchsorted(table.frames, np.unique(table.frames), side="left").tolist() + [len(table)]
        kept = [start + nms(table.boxes[start:end], table.scores[start:end], params.nms_iou)
                for start, end in zip(bounds[:-1], bounds[1:])]
        table = table.select(np.concatenate(kept))
    return table


def build_stages(pipeline: Pipeline, registry: Registry, seq: SequenceInfo) -> dict[str, Stage]:
    stages = {}
    for kind in KINDS:
        spec = pipeline.stages[kind]
        cls = registry.get(kind, spec.name).cls  # type: ignore[union-attr]
        if cls.needs_images and cls.active and not seq.has_images:
            raise MifkitError(f"{kind} stage '{spec.name}' needs images, but sequence '{seq.name}' has none "
                              f"(no {seq.image_ext} files in its image folder)", key=f"{kind}.use")
        stages[kind] = cls(spec.params, seq)
    return stages


class CameraMotionSource:
    """Per-frame camera warps: from a camera-motion file when one exists, else from the camera stage.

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
        self.quantize = files.quantize_warp
        self.cached: np.ndarray | None = None
        self.computed: list[np.ndarray] = []
        self.path = None
        self.stale = False  # a cache of other camera settings was found and is recomputed
        self.source = files.canonical_source({"use": stage.name, "params": _params_record(stage.params)}) \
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
                where = f" and no {files.camera_motion_filename(seq.name)} in {directory}" if directory else ""
                raise MifkitError(f"motion stage '{motion_name}' uses camera motion, but the camera stage is "
                                  f"'none'{where}; set camera.use (e.g. ecc) or pass --camera-motion DIR",
                                  key="camera.use")
            if not seq.has_images:
                if self.stale:
                    where = f"{self.path} was computed with other camera settings ({files.source_path(self.path)})"
                elif directory:
                    where = f"no {files.camera_motion_filename(seq.name)} in {directory}"
                else:
                    where = "no --camera-motion folder was given"
                raise MifkitError(f"motion stage '{motion_name}' needs camera motion for sequence '{seq.name}': "
                                  f"it has no images and {where}", key="--camera-motion")

    def warp(self, frame: Frame, detections: Detections) -> np.ndarray:
        if self.cached is not None:
            return self.cached[frame.index - 1]
        warp = self.quantize(self.stage.estimate(frame, detections))  # type: ignore[attr-defined]
        self.computed.append(warp)
        return warp

    def finish(self) -> None:
        if self.cached is None and self.directory is not None and len(self.computed) == self.seq.length:
            from mifkit.camera import files

            target = Path(self.directory) / files.camera_motion_filename(self.seq.name)
            try:
                # An empty record (matches no camera stage) while the warps are replaced, then the real
                # one: a crash in between never leaves a record that vouches for the wrong warps.
                files.write_camera_source(target, {})
                files.write_camera_motion(target, np.stack(self.computed))
                files.write_camera_source(target, self.source)
            except OSError:
                pass  # a read-only cache folder is fine: the run's result does not depend on it


def _params_record(params) -> dict:
    """A stage's parameters as a plain dict (for the camera-motion cache's source record)."""
    return asdict(params) if is_dataclass(params) else {}


def track_sequence(seq_dir: Path, pipeline: Pipeline, registry: Registry, options: RunOptions,
                   progress=None) -> SequenceResult:
    seq = read_seqinfo(seq_dir)
    table = read_detections(seq_dir / "det" / "det.txt", seq)
    table = preprocess_detections(table, pipeline.detections, seq)
    stages = build_stages(pipeline, registry, seq)
    camera, motion, blocking, reid = stages["camera"], stages["motion"], stages["blocking"], stages["reid"]
    appearance, association, lifecycle = stages["appearance"], stages["association"], stages["lifecycle"]
    uses_camera = getattr(motion, "uses_camera_motion", False)
    cam_source = CameraMotionSource(camera, seq, options.camera_motion_dir, pipeline.stages["motion"].name) \
        if uses_camera else None
    use_reid = reid.active
    store = TrackStore(("motion", "appearance"))
    mstate = store.columns["motion"]
    astate = store.columns["appearance"]
    loader = ImageLoader(seq) if seq.has_images else None
    timers = dict.fromkeys(TIMED, 0.0)
    clock = time.perf_counter
    out_rows: list[np.ndarray] = []
    use_det_boxes = lifecycle.output_boxes() == "detection"
    dof = getattr(motion, "distance_dof", 4)

    bounds = np.searchsorted(table.frames, np.arange(1, seq.length + 2), side="left")
    loop_start = clock()
    for f in range(1, seq.length + 1):
        lo, hi = bounds[f - 1], bounds[f]
        dets = Detections(table.boxes[lo:hi], table.scores[lo:hi])
        frame = Frame(f, seq, loader)
        n_tracks = len(store)

        t0 = clock()
        if cam_source is not None:
            frame.camera_warp = cam_source.warp(frame, dets)
        t1 = clock()
        timers["camera"] += t1 - t0
        if n_tracks:
            motion.predict(mstate, frame)
            store.core["age"] += 1
            store.core["time_since_update"] += 1
        pred = motion.boxes(mstate) if n_tracks else np.zeros((0, 4))
        t2 = clock()
        timers["motion"] += t2 - t1

        n_dets = len(dets)
        emb = None
        if use_reid and n_dets:
            emb = reid.embed(frame, dets)
        t3 = clock()
        timers["reid"] += t3 - t2

        if n_tracks and n_dets:
            cands = blocking.candidates(pred, dets, frame)
            t4 = clock()
            timers["blocking"] += t4 - t3
            md = motion.distance(mstate, cands, dets) if len(cands) else np.zeros(0)
            t5 = clock()
            timers["motion"] += t5 - t4
            ad = appearance.distance(astate, cands, emb, dets, frame) if (use_reid and len(cands)) else None
            t6 = clock()
            timers["appearance"] += t6 - t5
            matches = association.associate(AssociationInput(
                f, store.view(), pred, dets, cands, md, dof, ad))
            t7 = clock()
            timers["association"] += t7 - t6
        else:
            matches = Matches(np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp))
            t7 = clock()

        m_rows, m_dets = matches.track_idx, matches.det_idx
        if len(m_rows):
            motion.update(mstate, m_rows, dets.boxes[m_dets], frame)
            store.core["hits"][m_rows] += 1
            store.core["time_since_update"][m_rows] = 0
        t8 = clock()
        timers["motion"] += t8 - t7
        if use_reid and len(m_rows):
            appearance.update(astate, m_rows, emb, m_dets, dets, frame)
        t9 = clock()
        timers["appearance"] += t9 - t8

        # births
        if n_dets:
            unmatched = np.ones(n_dets, dtype=bool)
            unmatched[m_dets] = False
            new = lifecycle.spawn(dets, unmatched.nonzero()[0], frame)
            if len(new):
                t10 = clock()
                cols = {"motion": motion.init_state(dets.boxes[new], frame)}
                t11 = clock()
                timers["motion"] += t11 - t10
                if use_reid:
                    cols["appearance"] = appearance.init_state(emb, new, dets, frame)
                timers["appearance"] += clock() - t11
                n_before = len(store)
                store.add(len(new), f, cols)
                m_rows = np.concatenate([m_rows, np.arange(n_before, len(store))])
                m_dets = np.concatenate([m_dets, new])
        t12 = clock()

        # report and prune
        view = store.view()
        if len(store):
            report = lifecycle.report(view, frame)
            rep_rows = report.nonzero()[0]
            if len(rep_rows):
                if use_det_boxes:
                    det_of = np.full(len(store), -1, dtype=np.intp)
                    det_of[m_rows] = m_dets
                    rep_rows = rep_rows[det_of[rep_rows] >= 0]
                    boxes = dets.boxes[det_of[rep_rows]]
                    scores = dets.scores[det_of[rep_rows]]
                else:
                    boxes = motion.boxes(mstate)[rep_rows]
                    score_of = np.ones(len(store))
                    score_of[m_rows] = dets.scores[m_dets] if len(m_rows) else 1.0
                    scores = score_of[rep_rows]
                block = np.empty((len(rep_rows), 7))
                block[:, 0] = f
                block[:, 1] = view.ids[rep_rows]
                block[:, 2:6] = boxes
                block[:, 6] = scores
                out_rows.append(block)
            store.keep(lifecycle.keep(view, frame))
        timers["lifecycle"] += clock() - t12
        if progress is not None and f % 50 == 0:
            progress.update(50)
    loop_seconds = clock() - loop_start
    if progress is not None:
        progress.update(seq.length % 50)
    if cam_source is not None:
        cam_source.finish()

    rows = np.concatenate(out_rows) if out_rows else np.zeros((0, 7))
    rows = lifecycle.finalize(rows)
    stats: dict[str, float | int] = {}
    if cam_source is not None and cam_source.stale:
        stats["camera_motion.stale_cache_recomputed"] = 1
    for kind, stage in stages.items():
        for k, v in stage.stats().items():
            stats[f"{kind}.{k}"] = v
    return SequenceResult(seq.name, rows, seq.length, loop_seconds, timers, stats)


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
        jobs: int = 1, overrides: list[str] | None = None) -> list[SequenceResult]:
    """Track every sequence under `data`, writing OUT/<sequence>.txt; returns per-sequence results."""
    seq_dirs = find_sequences(data)
    for seq_dir in seq_dirs:  # fail fast on bad metadata before any tracking work
        read_seqinfo(seq_dir)
    total = sum(read_seqinfo(s).length for s in seq_dirs)
    results: list[SequenceResult] = []
    bar = None
    if options.progress:
        from tqdm import tqdm

        bar = tqdm(total=total, unit="frame", desc=pipeline.name, leave=False, disable=None)
    try:
        if jobs > 1 and len(seq_dirs) > 1 and pipeline.source is not None:
            allow = os.environ.get("MIFKIT_PLUGINS")
            tasks = [(s, pipeline.source, list(overrides or []), options, allow) for s in seq_dirs]
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                for seq_dir, result in zip(seq_dirs, pool.map(_worker, tasks)):
                    write_results(out_dir / f"{result.name}.txt", result.rows)
                    results.append(result)
                    if bar is not None:
                        bar.update(result.frames)
        else:
            for seq_dir in seq_dirs:
                result = track_sequence(seq_dir, pipeline, registry, options, progress=bar)
                write_results(out_dir / f"{result.name}.txt", result.rows)
                results.append(result)
    finally:
        if bar is not None:
            bar.close()
    return results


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
