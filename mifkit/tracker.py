"""`mifkit.Tracker`: the one home of the frame loop.

    tracker = Tracker("mift", frame_size=(1920, 1080), fps=30)
    for image, boxes, scores in my_detector_loop():
        tracks = tracker.update(boxes, scores, image=image)   # confirmed tracks of this frame
    rows = tracker.finish()                                   # what `mifkit run` writes

Per frame: detection preprocessing (score scale, thresholds, NMS) -> camera warp (given, or
estimated from the image by the camera stage) -> motion predict -> ReID -> blocking -> distances ->
association -> update of matched tracks -> lifecycle (births, report, deaths). `update` returns
only confirmed tracks, final at once. `finish` applies the lifecycle's offline post-processing
(backfilled tentative frames, short-track removal, gap interpolation) to the whole run, and is
exactly what `mifkit run` writes. `mifkit run`, `mifkit track`, ablations and tuning are clients.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, is_dataclass
from pathlib import Path
from typing import Callable, Iterable, Union, cast

import numpy as np

from mifkit.config import DetectionParams, Pipeline
from mifkit.geometry import cover_matrix, iou_matrix, nms, pair_iou
from mifkit.plugins import Registry
from mifkit.scores import ScoreScale, make_score_scale
from mifkit.stages import (
    KINDS,
    AppearanceStage,
    AssociationInput,
    AssociationStage,
    BlockingStage,
    CameraStage,
    Candidates,
    Detections,
    Embeddings,
    Frame,
    LifecycleStage,
    Matches,
    MotionStage,
    RefinePolicy,
    RefineStage,
    ReIDStage,
    SequenceInfo,
    Stage,
    TrackView,
)
from mifkit.tracks import TrackStore

TIMED = ("camera", "motion", "refine", "blocking", "reid", "appearance", "association", "lifecycle")
ImageInput = Union[np.ndarray, Callable[[], np.ndarray], None]
_EMPTY_IDX = np.zeros(0, dtype=np.intp)
_SIDES = np.array([[-1.0, 0.0], [0.0, -1.0], [1.0, 0.0], [0.0, 1.0]])  # x1 y1 x2 y2 -> width, height


@dataclass(slots=True)
class Tracks:
    """The confirmed tracks of one frame, final. The arrays are read-only views of the tracker's own
    rows (copy them to modify): the tracker never changes them afterwards."""

    frame: int
    ids: np.ndarray  # (N,) int64
    boxes: np.ndarray  # (N, 4) float64 x1, y1, x2, y2
    scores: np.ndarray  # (N,) float64 raw score of the matched detection
    det_index: np.ndarray  # (N,) intp row of the update's input each track came from; -1: predicted box

    def __len__(self) -> int:
        return self.ids.shape[0]

    def rows(self) -> np.ndarray:
        """(N, 7) frame, id, x1, y1, x2, y2, score: the MOTChallenge row form."""
        out = np.empty((len(self), 7))
        out[:, 0] = self.frame
        out[:, 1] = self.ids
        out[:, 2:6] = self.boxes
        out[:, 6] = self.scores
        return out


@dataclass
class FrameTimings:
    """Seconds spent per stage kind over all frames so far, and in the whole `update` calls."""

    frames: int = 0
    loop_seconds: float = 0.0
    stage_seconds: dict[str, float] = field(default_factory=lambda: dict.fromkeys(TIMED, 0.0))


def build_stages(pipeline: Pipeline, registry: Registry, seq: SequenceInfo) -> dict[str, Stage]:
    """One fresh instance of each of the pipeline's stages, for one sequence or stream."""
    stages = {}
    for kind in KINDS:
        spec = pipeline.stages[kind]
        cls = registry.get(kind, spec.name).cls  # type: ignore[union-attr]
        stages[kind] = cls(spec.params, seq)
    return stages


def stage_params_record(params) -> dict:
    """A stage's parameters as a plain dict (e.g. for the camera-motion cache's source record)."""
    return asdict(params) if is_dataclass(params) and not isinstance(params, type) else {}


class DetectionFilter:
    """The pipeline's `detections:` block applied to one frame: score scale, thresholds, NMS."""

    def __init__(self, params: DetectionParams, scale: ScoreScale) -> None:
        self.params = params
        self.scale = scale

    def __call__(self, boxes: np.ndarray, scores: np.ndarray) -> tuple[Detections, np.ndarray, np.ndarray | None]:
        """(kept detections with normalised scores, their raw scores, their input rows or None for all)."""
        p = self.params
        norm = self.scale.normalize(scores)
        rows = None  # None: every input row, in order (the common case costs nothing)
        # most frames keep every box: then the lowest score says so in one cheap call
        if p.min_height > 0 or (p.min_score is not None and len(norm) and norm.item(norm.argmin()) < p.min_score):
            keep = True if p.min_score is None else norm >= p.min_score
            if p.min_height > 0:
                keep = keep & ((boxes[:, 3] - boxes[:, 1]) >= p.min_height)
            rows = keep.nonzero()[0]  # type: ignore[union-attr]
            if len(rows) == len(scores):
                rows = None
            else:
                boxes, norm, scores = boxes[rows], norm[rows], scores[rows]
        if p.nms_iou is not None and len(scores):
            kept = nms(boxes, norm, p.nms_iou)
            rows = kept if rows is None else rows[kept]
            boxes, norm, scores = boxes[kept], norm[kept], scores[kept]
        return Detections(boxes, norm), scores, rows


def _as_boxes(boxes, scores) -> tuple[np.ndarray, np.ndarray]:
    b = np.asarray(boxes, dtype=np.float64)
    s = np.asarray(scores, dtype=np.float64)
    if b.ndim != 2 or b.shape[1] != 4:
        if b.size == 0 and s.size == 0:
            return np.zeros((0, 4)), np.zeros(0)
        raise ValueError(f"boxes_xyxy: expected shape (N, 4) of x1, y1, x2, y2, got {b.shape}")
    if s.shape != (b.shape[0],):
        raise ValueError(f"scores: expected shape ({b.shape[0]},) to match boxes_xyxy, got {s.shape}")
    if not len(s):
        return b, s
    # The common case in a few cheap calls: a finite sum of squares means every value is finite
    # (and below 1e154), no negative width or height means ordered corners (argmin, not min: a
    # ufunc reduction costs 4x more on a frame's few boxes). The detailed checks word the error.
    if not math.isfinite(float(np.vdot(b, b)) + float(np.dot(s, s))):  # Python floats: no overflow warning
        if not math.isfinite(np.vdot(b, b)):
            raise ValueError("boxes_xyxy: NaN, infinite or absurdly large (> 1e154) coordinate")
        if not math.isfinite(np.dot(s, s)):
            raise ValueError("scores: NaN, infinite or absurdly large (> 1e154) score")
        raise ValueError("boxes_xyxy, scores: absurdly large values (sums of squares beyond 1e308)")
    sides = np.dot(b, _SIDES)  # (N, 2); argmin's flat index and item(): no ravel, a Python float
    if sides.item(sides.argmin()) < 0:
        raise ValueError("boxes_xyxy: x2 < x1 or y2 < y1 (expected x1, y1, x2, y2, not x, y, w, h)")
    return b, s


class Tracker:
    """An online multi-object tracker built from a pipeline: `update` per frame, `finish` at the end.

    `pipeline`: a shipped pipeline's name (`"mift"`, `"mi"`, `"kalman"`, ...), a YAML path, or a
    resolved `Pipeline`. `frame_size` (w, h) in pixels and `fps` describe the stream; `overrides`
    are `--set`-style `key=value` strings. `score_scale` overrides the pipeline's
    `detections.score_scale` (e.g. the scale a file source knows for its detector). Instances are
    independent: ids count from 1 per instance. `offline=False` is for unbounded live streams: no
    result rows are kept for `finish` (which then raises), so memory stays bounded by the live
    tracks; `update`'s output is the same either way.
    """

    def __init__(self, pipeline: str | Path | Pipeline, *, frame_size: tuple[int, int], fps: float | None = None,
                 overrides: Iterable[str] = (), name: str = "stream", score_scale: str | None = None,
                 registry: Registry | None = None, image_dir: Path | None = None, offline: bool = True) -> None:
        if registry is None:
            from mifkit.plugins import build_registry

            registry = build_registry()
        if not isinstance(pipeline, Pipeline):
            from mifkit.config import resolve_pipeline

            pipeline = resolve_pipeline(pipeline, registry, list(overrides))
        elif list(overrides):
            raise ValueError("overrides: pass a pipeline name or path to apply overrides, not a resolved Pipeline")
        width, height = (int(v) for v in frame_size)
        if width <= 0 or height <= 0:
            raise ValueError(f"frame_size: expected positive (width, height), got {frame_size}")
        if fps is not None and not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"fps: expected a positive number, got {fps}")
        self.pipeline = pipeline
        self.registry = registry
        self.score_scale_name = score_scale or pipeline.detections.score_scale
        self.offline = bool(offline)
        self.sequence = SequenceInfo(name=name, frame_rate=float(fps or 30.0), length=0, width=width,
                                     height=height, image_dir=image_dir, post_processed=self.offline)
        self.reset()

    # ------------------------------------------------------------------ public API

    def reset(self) -> None:
        """Forget every track and start a new stream: fresh stages, ids from 1 again."""
        self.stages = build_stages(self.pipeline, self.registry, self.sequence)
        s = self.stages
        self._camera = cast(CameraStage, s["camera"])
        self._motion = cast(MotionStage, s["motion"])
        self._blocking = cast(BlockingStage, s["blocking"])
        self._reid = cast(ReIDStage, s["reid"])
        self._appearance = cast(AppearanceStage, s["appearance"])
        self._association = cast(AssociationStage, s["association"])
        self._lifecycle = cast(LifecycleStage, s["lifecycle"])
        self.uses_camera_motion = bool(getattr(self._motion, "uses_camera_motion", False))
        self._dof = getattr(self._motion, "distance_dof", 4)
        self._use_reid = self._reid.active
        self._refine = cast(RefineStage, s["refine"])
        self._refine_policy: RefinePolicy | None = self._refine.policy() if self._refine.active else None
        # ids (sorted) of tracks whose last regressions scored below min_person_score, and how many in a row
        self._low_ids, self._low_runs = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        self._use_det_boxes = self._lifecycle.output_boxes() == "detection"
        det = self.pipeline.detections
        self._filter = DetectionFilter(det, make_score_scale(self.score_scale_name, det.score_anchors))
        self._store = TrackStore(("motion", "appearance"))
        self._rows: list[np.ndarray] = []
        self._frame = 0
        self._identity_warps = 0
        self._crops_computed = 0
        self._detections_seen = 0
        self._finished = False
        self.last_camera_warp: np.ndarray | None = None
        self.timings = FrameTimings()

    @property
    def frame_index(self) -> int:
        """1-based index of the last frame given to `update` (0 before the first)."""
        return self._frame

    def update(self, boxes_xyxy, scores, *, image: ImageInput = None,
               camera_warp: np.ndarray | None = None, check_input: bool = True) -> Tracks:
        """Track one frame. `boxes_xyxy` (N, 4) and `scores` (N,) are the frame's detections (raw
        scores, any scale); `image` the BGR frame (or a zero-argument callable returning it,
        decoded only if a stage needs it); `camera_warp` the 2x3 previous -> current warp, else
        the camera stage estimates it from `image`. Returns the confirmed tracks of this frame.

        `check_input=False` skips the checks of `boxes_xyxy`, `scores` and `camera_warp` (as
        scipy's `check_finite=False` does), for a caller whose arrays were validated already:
        float64 (N, 4) x1, y1, x2, y2 with x2 >= x1, y2 >= y1, (N,) scores, a (2, 3) float64
        warp, all finite. mifkit's file readers check a whole file once, with file:line errors,
        so `mifkit run` passes False; anything else invalid then gives undefined results."""
        clock = time.perf_counter
        start = clock()  # the whole call is timed, input checks included
        if self._finished:
            raise RuntimeError("finish() was called: call reset() to track a new stream")
        if check_input:
            boxes, raw = _as_boxes(boxes_xyxy, scores)
            if camera_warp is not None:
                if type(camera_warp) is not np.ndarray or camera_warp.dtype != np.float64:
                    camera_warp = np.asarray(camera_warp, dtype=np.float64)
                if camera_warp.shape != (2, 3) or not math.isfinite(np.vdot(camera_warp, camera_warp)):
                    raise ValueError(f"camera_warp: expected a finite (2, 3) matrix, got shape {camera_warp.shape}")
        else:
            boxes, raw = boxes_xyxy, scores
        timers = self.timings.stage_seconds
        self._frame += 1
        f = self._frame
        dets, raw, input_rows = self._filter(boxes, raw)
        n_dets = dets.boxes.shape[0]
        self._detections_seen += n_dets
        frame = Frame(f, self.sequence, None if image is None else _loader(image, self.sequence))
        policy = self._refine_policy
        det_person = None  # the refine stage's person scores of the detections, when it saw them all
        if policy is not None and policy.regress_detections and n_dets:
            t0 = clock()
            refined_boxes, det_person = self._refined(frame, dets.boxes, "detections")
            dets = Detections(refined_boxes, dets.scores)
            timers["refine"] += clock() - t0
        store = self._store
        mstate, astate = store.columns["motion"], store.columns["appearance"]
        motion, lifecycle, appearance = self._motion, self._lifecycle, self._appearance
        use_reid = self._use_reid
        n_tracks = len(store)

        t1 = clock()
        if self.uses_camera_motion:
            if camera_warp is None:  # estimated: the only camera work worth a timer
                camera_warp = self._estimate_warp(frame, dets)
                t0, t1 = t1, clock()
                timers["camera"] += t1 - t0
            frame.camera_warp = self.last_camera_warp = camera_warp
        if n_tracks:
            motion.predict(mstate, frame)
            store.core["age"] += 1
            store.core["time_since_update"] += 1
        pred = motion.boxes(mstate) if n_tracks else np.zeros((0, 4))
        t2 = clock()
        timers["motion"] += t2 - t1
        # Algorithm 1's B_t, S_t <- Regress_and_Classify: refined boxes replace the predictions for
        # blocking and association; `refined` kept their person score, `doubtful` did not
        refined = doubtful = _EMPTY_IDX
        if policy is not None and n_tracks:
            pred, refined, doubtful = self._regress(frame, pred)
            t2b = clock()
            timers["refine"] += t2b - t2
            t2 = t2b

        emb = None
        view = None  # the store's view while no track is born or dropped (its arrays change in place)
        t3 = t2

        if n_tracks and n_dets:
            cands = self._blocking.candidates(pred, dets, frame)
            t4 = clock()
            timers["blocking"] += t4 - t3
            md = motion.distance(mstate, cands, dets) if len(cands) else np.zeros(0)
            t5 = clock()
            timers["motion"] += t5 - t4
            view = store.view()
            problem = AssociationInput(f, view, pred, dets, cands, md, self._dof, None)
            if use_reid:
                # ReID only where the association is ambiguous after motion gating (the stage says)
                need = self._association.needs_appearance(problem) if len(cands) else None
                emb, spent = self._embed(frame, dets, need, None)
                t5 += spent
                if len(cands):
                    problem.appearance_distance = self._appearance_distance(astate, cands, emb, dets, frame)
            t6 = clock()
            timers["appearance"] += t6 - t5
            matches = self._association.associate(problem)
            t7 = clock()
            timers["association"] += t7 - t6
        else:
            if use_reid and n_dets:
                emb, _ = self._embed(frame, dets, None, None)
            matches = Matches(_EMPTY_IDX, _EMPTY_IDX)
            t7 = clock()

        m_rows, m_dets = matches.track_idx, matches.det_idx
        if len(m_rows):
            motion.update(mstate, m_rows, dets.boxes[m_dets], frame)
            store.core["hits"][m_rows] += 1
            store.core["time_since_update"][m_rows] = 0
            if policy is not None:
                store.core["carried"][m_rows] = 0
        ended = _EMPTY_IDX
        if len(refined) or len(doubtful):
            ended = doubtful[~np.isin(doubtful, m_rows)]  # a detection match overrules the classifier
            if policy is not None and policy.update_unmatched:
                carried = refined[~np.isin(refined, m_rows)]  # Tracktor: the regressed box is the position
                if policy.max_carry is not None and len(carried):
                    carried = carried[store.core["carried"][carried] < policy.max_carry]
                if policy.carry_max_iou < 1.0 and len(carried) and len(m_dets):
                    # hidden behind a person another track just matched, or slid onto that person
                    carried = carried[iou_matrix(pred[carried], dets.boxes[m_dets]).max(axis=1)
                                      <= policy.carry_max_iou]
                if len(carried):
                    motion.update(mstate, carried, pred[carried], frame)
                    store.core["time_since_update"][carried] = 0
                    store.core["carried"][carried] += 1
        t8 = clock()
        timers["motion"] += t8 - t7
        if emb is not None and len(m_rows):
            appearance.update(astate, m_rows, emb, m_dets, dets, frame)
            t9 = clock()
            timers["appearance"] += t9 - t8

        if n_dets:  # births
            unmatched = np.empty(n_dets, dtype=bool)  # np.ones costs 4x more on a frame's few boxes
            unmatched.fill(True)
            unmatched[m_dets] = False
            if policy is not None and len(refined) and unmatched.any():  # NMS([B_t, D_t])
                free = unmatched.nonzero()[0]  # a detection on a refined track's person starts nothing
                covered = iou_matrix(dets.boxes[free], pred[refined]).max(axis=1) > policy.birth_iou
                unmatched[free[covered]] = False
            free = unmatched.nonzero()[0]
            birth_dets = dets
            if policy is not None and policy.classifies_births and len(free):
                t10 = clock()
                free, birth_dets = self._birth_scores(frame, dets, free, pred,
                                                      None if det_person is None else det_person[free])
                t12 = clock()
                timers["refine"] += t12 - t10
            new = lifecycle.spawn(birth_dets, free, frame)
            if len(new):
                t10 = clock()
                cols = {"motion": motion.init_state(dets.boxes[new], frame)}
                t11 = clock()
                timers["motion"] += t11 - t10
                if use_reid:
                    emb, spent = self._embed(frame, dets, new, emb)  # a new track starts with a feature
                    t11 += spent
                    cols["appearance"] = appearance.init_state(emb, new, dets, frame)
                    timers["appearance"] += clock() - t11
                n_before = len(store)
                store.add(len(new), f, cols)
                view = None
                m_rows = np.concatenate([m_rows, np.arange(n_before, len(store))])
                m_dets = np.concatenate([m_dets, new])
        t12 = clock()

        tracks = self._report(frame, view, dets, raw, input_rows, m_rows, m_dets, ended)
        end = clock()
        timers["lifecycle"] += end - t12
        self.timings.frames += 1
        self.timings.loop_seconds += end - start
        return tracks

    def finish(self) -> np.ndarray:
        """(R, 7) frame, id, x1, y1, x2, y2, score of the whole stream after the lifecycle's offline
        post-processing: exactly what `mifkit run` writes. Ends the stream (see `reset`)."""
        if not self.offline:
            raise RuntimeError("finish(): this Tracker was made with offline=False and keeps no rows to "
                               "post-process; its output is what update() returned")
        self._finished = True
        rows = np.concatenate(self._rows) if self._rows else np.zeros((0, 7))
        return self._lifecycle.finalize(rows)

    def stats(self) -> dict[str, float | int]:
        """Counters of the stages (e.g. ECC non-convergences) and of the tracker itself."""
        out: dict[str, float | int] = {}
        if self._identity_warps:
            out["camera.identity_warps"] = self._identity_warps
        if self._use_reid:
            out["reid.crops_computed"] = self._crops_computed
            out["reid.crops_skipped"] = self._detections_seen - self._crops_computed
        for k, v in self._filter.scale.stats().items():
            out[f"detections.{k}"] = v
        for kind, stage in self.stages.items():
            for k, v in stage.stats().items():
                out[f"{kind}.{k}"] = v
        return out

    # ------------------------------------------------------------------ internals

    def _embed(self, frame: Frame, dets: Detections, rows: np.ndarray | None,
               emb: Embeddings | None) -> tuple[Embeddings, float]:
        """(embeddings with detections `rows` computed, seconds spent). `rows` None: every detection;
        a bool mask or indices: those, merged into `emb` (rows already computed are not redone).
        Rows never computed have zero features and `computed` False: appearance stages write
        nothing for them and the association judges their pairs by motion alone."""
        start = time.perf_counter()
        n = len(dets)
        if rows is None:
            if emb is not None and emb.computed is None:
                return emb, 0.0
            rows = np.arange(n)
        elif rows.dtype == bool:
            rows = rows.nonzero()[0]
        if emb is not None and emb.computed is not None:
            rows = rows[~emb.computed[rows]]
        elif emb is not None:
            rows = rows[:0]
        if emb is None and len(rows) == n:  # the common case: one call, no merging
            emb = self._reid.embed(frame, dets)
            self._crops_computed += n
        elif len(rows):
            part = self._reid.embed(frame, Detections(dets.boxes[rows], dets.scores[rows]))
            if emb is None or emb.features.shape[1] != part.features.shape[1]:  # none computed yet
                emb = Embeddings(np.zeros((n, part.features.shape[1]), dtype=np.float32),
                                 None if part.visibility is None else np.zeros(n, dtype=np.float32),
                                 np.zeros(n, dtype=bool) if emb is None else emb.computed)
            emb.features[rows] = part.features
            if emb.visibility is not None and part.visibility is not None:
                emb.visibility[rows] = part.visibility
            assert emb.computed is not None
            emb.computed[rows] = True
            self._crops_computed += len(rows)
        elif emb is None:
            emb = Embeddings(np.zeros((n, 0), dtype=np.float32), None, np.zeros(n, dtype=bool))
        spent = time.perf_counter() - start
        self.timings.stage_seconds["reid"] += spent
        return emb, spent

    def _appearance_distance(self, astate, cands: Candidates, emb: Embeddings, dets: Detections,
                             frame: Frame) -> np.ndarray:
        """(P,) appearance distance; NaN for pairs whose detection was not embedded."""
        if emb.computed is None:
            return self._appearance.distance(astate, cands, emb, dets, frame)
        known = emb.computed[cands.det_idx]
        out = np.full(len(cands), np.nan)
        if known.any():
            sub = Candidates(cands.track_idx[known], cands.det_idx[known], cands.n_tracks, cands.n_dets)
            out[known] = self._appearance.distance(astate, sub, emb, dets, frame)
        return out

    def _estimate_warp(self, frame: Frame, dets: Detections) -> np.ndarray:
        if self._camera.active:
            from mifkit.camera.files import quantize_warp

            # Estimated warps are kept at camera-motion-file precision, so a run that caches them
            # and a rerun that reads the cache give the same bytes.
            warp = quantize_warp(self._camera.estimate(frame, dets))
        else:
            self._identity_warps += 1  # no camera information at all: a static camera is assumed
            warp = np.eye(2, 3)
        return warp

    def _regress(self, frame: Frame, pred: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Refine the confirmed tracks seen within `max_lost` frames: (boxes for association, rows
        whose refined box is kept, rows whose person score fell below `min_person_score`)."""
        policy = self._refine_policy
        assert policy is not None
        view = self._store.view()
        rows = (self._lifecycle.confirmed(view, frame) & (view.time_since_update <= policy.max_lost + 1)).nonzero()[0]
        if not len(rows):
            self._low_ids, self._low_runs = self._low_ids[:0], self._low_runs[:0]
            return pred, _EMPTY_IDX, _EMPTY_IDX
        boxes, person = self._refined(frame, pred[rows], "tracks")
        # trusted: the box replaces the prediction; an untrusted box is dropped, the track keeps its
        # motion prediction (mift's behaviour where the head is unsure)
        good = (person >= policy.trust_score) & (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
        if policy.min_refine_iou > 0.0:
            good &= pair_iou(boxes, pred[rows]) >= policy.min_refine_iou
        # the end rule: min_person_score missed in kill_frames consecutive regressions
        low = person < policy.min_person_score
        ids = view.ids[rows]
        if policy.kill_frames > 1:
            at = np.searchsorted(self._low_ids, ids).clip(max=max(len(self._low_ids) - 1, 0))
            before = np.where(self._low_ids[at] == ids, self._low_runs[at], 0) if len(self._low_ids) else 0
            runs = np.where(low, before + 1, 0)
            # runs of tracks not regressed this frame are forgotten: "in a row" means regression after regression
            order = np.argsort(ids[low], kind="stable")
            self._low_ids, self._low_runs = ids[low][order], runs[low][order]
            low &= runs >= policy.kill_frames
        pred = pred.copy()
        if policy.box_weight < 1.0:  # a step towards the refined box, not all the way (a loose head)
            boxes = pred[rows] + policy.box_weight * (boxes - pred[rows])
        pred[rows[good]] = boxes[good]
        return pred, rows[good], rows[low]

    def _refined(self, frame: Frame, boxes: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
        """The refine stage's (boxes, person scores) for `boxes`, checked: a plugin's wrong shape is
        one error line naming the stage, not an index error further down."""
        out, person = self._refine.refine(frame, boxes)
        out, person = np.asarray(out, dtype=np.float64), np.asarray(person, dtype=np.float64)
        n = len(boxes)
        if out.shape != (n, 4) or person.shape != (n,) or not (np.isfinite(out).all() and np.isfinite(person).all()):
            from mifkit.errors import MifkitError

            raise MifkitError(f"refine stage '{self._refine.name}' returned boxes {out.shape} and scores "
                              f"{person.shape} for {n} {what} (expected finite ({n}, 4) and ({n},))", key="refine.use")
        return out, person

    def _birth_scores(self, frame: Frame, dets: Detections, free: np.ndarray, track_boxes: np.ndarray,
                      person: np.ndarray | None = None) -> tuple[np.ndarray, Detections]:
        """Regress_and_Classify{D_t} for the birth rule: (the free detections not vetoed, the frame's
        detections with every vouched one's score raised to 1) for `lifecycle.spawn`. `track_boxes`:
        the boxes association saw (predicted or refined): a vouched box overlapping one of them, or a
        higher-scored detection of the frame, by more than `vouch_max_iou` is a duplicate, and one with
        more than `vouch_max_cover` of its area inside one of them is a part of that person. `person`:
        the free detections' scores when the stage gave them already (`regress_detections`)."""
        policy = self._refine_policy
        assert policy is not None
        if person is None:
            _, person = self._refined(frame, dets.boxes[free], "detections")
        keep = person >= policy.veto_score
        free, person = free[keep], person[keep]
        if policy.vouch_score is not None:
            sure = person >= policy.vouch_score
            if (policy.vouch_max_iou < 1.0 or policy.vouch_max_cover < 1.0) and sure.any():
                # a duplicate of a tracked person, or of a person a stronger box of this frame shows, or a
                # part of one (legs, a bag: a small box inside theirs)
                cand = free[sure]
                others = dets.boxes
                stronger = dets.scores[None, :] > dets.scores[cand][:, None]
                if len(track_boxes):
                    others = np.concatenate([others, track_boxes])
                    stronger = np.hstack([stronger, np.ones((len(cand), len(track_boxes)), dtype=bool)])
                ok = np.ones(len(cand), dtype=bool)
                if policy.vouch_max_iou < 1.0:
                    ok &= np.where(stronger, iou_matrix(dets.boxes[cand], others), 0.0).max(axis=1) \
                        <= policy.vouch_max_iou
                if policy.vouch_max_cover < 1.0:
                    ok &= np.where(stronger, cover_matrix(dets.boxes[cand], others), 0.0).max(axis=1) \
                        <= policy.vouch_max_cover
                sure[sure] = ok
            vouched = free[sure]
            if len(vouched):
                scores = dets.scores.copy()
                scores[vouched] = 1.0
                dets = Detections(dets.boxes, scores)
        return free, dets

    def _report(self, frame: Frame, view: TrackView | None, dets: Detections, raw: np.ndarray,
                input_rows: np.ndarray | None, m_rows: np.ndarray, m_dets: np.ndarray,
                ended: np.ndarray = _EMPTY_IDX) -> Tracks:
        """Rows of this frame for the offline result, the confirmed ones for the caller; deaths.
        `view`: the store's current view if the caller holds one (None: made here)."""
        store = self._store
        f = frame.index
        if not len(store):
            return _no_tracks(f)
        if view is None:
            view = store.view()
        lifecycle = self._lifecycle
        rep_rows = lifecycle.report(view, frame).nonzero()[0]
        tracks = None
        if len(rep_rows):
            det_of = np.empty(len(store), dtype=np.intp)
            det_of.fill(-1)
            det_of[m_rows] = m_dets
            if self._use_det_boxes:
                rep_rows = rep_rows[det_of[rep_rows] >= 0]
                boxes = dets.boxes[det_of[rep_rows]]
            else:
                boxes = self._motion.boxes(store.columns["motion"])[rep_rows]
            rep_det = det_of[rep_rows]
            ids = view.ids[rep_rows]
            block = np.empty((len(rep_rows), 7))
            block[:, 0] = f
            block[:, 1] = ids
            block[:, 2:6] = boxes
            if rep_det.item(rep_det.argmin()) >= 0:  # the usual case: every reported track was matched
                block[:, 6] = raw[rep_det]
                origin = rep_det if input_rows is None else input_rows[rep_det]
            else:
                block[:, 6] = np.where(rep_det >= 0, raw[rep_det] if len(raw) else 1.0, 1.0)
                origin = rep_det if input_rows is None else np.where(rep_det >= 0, input_rows[rep_det], -1)
            block.setflags(write=False)  # the caller gets views of it; `finish` concatenates copies
            if self.offline:
                self._rows.append(block)
            confirmed = lifecycle.confirmed(view, frame)[rep_rows]
            if confirmed.item(confirmed.argmin()):  # argmin of a bool array: the first False, if any
                tracks = Tracks(f, ids, block[:, 2:6], block[:, 6], origin)
            elif len(shown := confirmed.nonzero()[0]):
                part = block[shown]  # a copy: read-only too, like every `Tracks` array from the tracker
                part.setflags(write=False)
                tracks = Tracks(f, ids[shown], part[:, 2:6], part[:, 6], origin[shown])
        keep = lifecycle.keep(view, frame)
        if len(ended):
            keep = keep.copy()
            keep[ended] = False
        store.keep(keep)
        return tracks if tracks is not None else _no_tracks(f)


_NONE = (np.zeros(0, dtype=np.int64), np.zeros((0, 4)), np.zeros(0), np.zeros(0, dtype=np.intp))
for _array in _NONE:
    _array.flags.writeable = False


def _no_tracks(frame: int) -> Tracks:
    return Tracks(frame, *_NONE)


def _loader(image: np.ndarray | Callable[[], np.ndarray], seq: SequenceInfo) -> Callable[[int], np.ndarray]:
    """The frame's image for `Frame`, checked against the stream's frame size when it is decoded."""

    def checked(array) -> np.ndarray:
        if not isinstance(array, np.ndarray) or array.ndim != 3 or array.shape[2] != 3 or array.dtype != np.uint8:
            raise ValueError("image: expected an (H, W, 3) uint8 BGR array or a callable returning one")
        if array.shape[:2] != (seq.height, seq.width):
            raise ValueError(f"image: {array.shape[1]}x{array.shape[0]} pixels, but frame_size is "
                             f"{seq.width}x{seq.height}")
        return array

    if callable(image):
        return lambda _index: checked(image())
    array = checked(image)
    return lambda _index: array
