"""The frame loop as `mifkit.runner.track_sequence` ran it before the `Tracker` existed (041b8ec):
the baseline that `motion_speed.py` times the `Tracker.update` loop against, in the same process.

Kept here, frozen, only as a speed reference: it calls the same stages in the same order, on
detections preprocessed for the whole table at once, with camera warps read from files. It
returns its result rows so the benchmark can check both loops tracked the same thing.
"""

from __future__ import annotations

import time
from typing import Generator

import numpy as np

from mifkit.io.mot import DetectionTable, read_detections, read_seqinfo
from mifkit.runner import CameraMotionSource, preprocess_detections, sequence_score_scale
from mifkit.scores import make_score_scale
from mifkit.stages import AssociationInput, Detections, Frame, Matches
from mifkit.tracker import TIMED, DetectionFilter, build_stages
from mifkit.tracks import TrackStore


def legacy_track(seq_dir, pipeline, registry, options) -> tuple[int, float, np.ndarray]:
    """(frames, loop seconds, result rows) of the pre-Tracker loop on one sequence folder."""
    frames = legacy_frames(seq_dir, pipeline, registry, options)
    loop = 0.0
    while True:
        try:
            loop += next(frames)
        except StopIteration as done:
            n, rows = done.value
            return n, loop, rows


def legacy_frames(seq_dir, pipeline, registry, options) -> Generator[float, None, tuple[int, np.ndarray]]:
    """The pre-Tracker loop one frame per `next`: yields each frame's seconds (timed like one
    `Tracker.update` call, so both loops are sums of per-frame times), returns (frames, rows)."""
    seq = read_seqinfo(seq_dir)
    table = read_detections(seq_dir / "det" / "det.txt", seq)
    table = preprocess_detections(table, pipeline.detections, sequence_score_scale(pipeline, seq))
    stages = build_stages(pipeline, registry, seq)
    norm = DetectionFilter(pipeline.detections, make_score_scale(sequence_score_scale(pipeline, seq),
                                                                  pipeline.detections.score_anchors))
    raw_scores = table.scores
    table = DetectionTable(table.frames, table.boxes, norm.scale.normalize(table.scores))
    camera, motion, blocking, reid = stages["camera"], stages["motion"], stages["blocking"], stages["reid"]
    appearance, association, lifecycle = stages["appearance"], stages["association"], stages["lifecycle"]
    uses_camera = getattr(motion, "uses_camera_motion", False)
    cam_source = CameraMotionSource(camera, seq, options.camera_motion_dir, pipeline.stages["motion"].name) \
        if uses_camera else None
    assert cam_source is None or cam_source.cached is not None, "the baseline loop reads camera motion from files"
    use_reid = reid.active
    store = TrackStore(("motion", "appearance"))
    mstate = store.columns["motion"]
    astate = store.columns["appearance"]
    loader = None  # MOT17 train has no images; the baseline never decodes
    timers = dict.fromkeys(TIMED, 0.0)
    clock = time.perf_counter
    out_rows: list[np.ndarray] = []
    use_det_boxes = lifecycle.output_boxes() == "detection"
    dof = getattr(motion, "distance_dof", 4)

    bounds = np.searchsorted(table.frames, np.arange(1, seq.length + 2), side="left")
    for f in range(1, seq.length + 1):
        frame_start = clock()
        lo, hi = bounds[f - 1], bounds[f]
        dets = Detections(table.boxes[lo:hi], table.scores[lo:hi])
        raw = raw_scores[lo:hi]
        frame = Frame(f, seq, loader)
        n_tracks = len(store)

        t0 = clock()
        if cam_source is not None:
            frame.camera_warp = cam_source.cached[f - 1]  # type: ignore[index]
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
                    scores = raw[det_of[rep_rows]]
                else:
                    boxes = motion.boxes(mstate)[rep_rows]
                    score_of = np.ones(len(store))
                    score_of[m_rows] = raw[m_dets] if len(m_rows) else 1.0
                    scores = score_of[rep_rows]
                block = np.empty((len(rep_rows), 7))
                block[:, 0] = f
                block[:, 1] = view.ids[rep_rows]
                block[:, 2:6] = boxes
                block[:, 6] = scores
                out_rows.append(block)
            store.keep(lifecycle.keep(view, frame))
        end = clock()
        timers["lifecycle"] += end - t12
        yield end - frame_start

    rows = np.concatenate(out_rows) if out_rows else np.zeros((0, 7))
    return seq.length, lifecycle.finalize(rows)
