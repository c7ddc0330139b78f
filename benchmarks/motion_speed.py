"""Frames/s of the update loop of a pipeline against a baseline, measured in the same process.

    python benchmarks/motion_speed.py --data ../shared/data/MOT17/train \
        --camera-motion ../shared/data/gmc/MOTChallenge [--pipeline pipelines/mi.yaml] \
        [--baseline pipelines/kalman.yaml] [--repeats 3]

The loop time is the time spent inside `Tracker.update` (the frame loop only: no file reading or
writing). `runner_v0` is the pipeline again through the frame loop as the runner ran it before the
`Tracker` existed (`runner_loop_v0.py`, frozen): the ratio pipeline / runner_v0 is the cost of the
public per-frame API as `mifkit run` uses it (per-frame preprocessing, the returned `Tracks`; the
input checks are skipped with `check_input=False`, since its files were validated when read).
A plain-numpy SORT loop (`PlainSort`, no mifkit stages, same detections as the baseline) is timed
as a second, implementation-independent reference. Pipeline and baselines are run alternately
`repeats` times: each sequence goes through the four loops back to back (in an order rotated per
repeat), and each loop's figure is the sum over sequences of its least disturbed run of each
sequence (other processes on a shared machine disturb one sequence at a time); the median of the
repeats' whole-pass totals is printed beside it.

`--interleave frames` times only the pipeline's `Tracker.update` against its v0 loop, the two run
frame by frame in turn (each frame's first alternates), and prints the ratio of each whole pass:
other load on a shared machine then slows both loops alike, where the per-sequence order only
spreads it. `--check-input` times `update` with its per-frame input checks on, as a user's own
detection loop calls it.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))


class PlainSort:
    """A plain-numpy SORT loop (independent of mifkit's stages): the reference for the speed ratio.

    Full 8x8 constant-velocity Kalman filter batched over tracks (np.linalg.inv of S, as a textbook
    implementation does), dense IoU matrix, lap.lapjv with a cost limit, min_hits / max_age."""

    def __init__(self, min_iou: float = 0.3, max_age: int = 30, min_hits: int = 3) -> None:
        self.min_iou, self.max_age, self.min_hits = min_iou, max_age, min_hits
        self.F = np.eye(8)
        self.F[:4, 4:] = np.eye(4)
        self.H = np.eye(4, 8)

    def run(self, boxes_per_frame: list[np.ndarray]) -> int:
        import lap

        from mifkit.geometry import iou_matrix

        F, H = self.F, self.H
        x = np.zeros((0, 8))
        P = np.zeros((0, 8, 8))
        hits = np.zeros(0, dtype=np.int64)
        lost = np.zeros(0, dtype=np.int64)
        reported = 0
        for dets in boxes_per_frame:
            h = np.maximum(x[:, 3], 1.0)
            x = x @ F.T
            Q = np.zeros_like(P)
            Q[:, range(4), range(4)] = ((h / 20) ** 2)[:, None]
            Q[:, range(4, 8), range(4, 8)] = ((h / 160) ** 2)[:, None]
            P = F @ P @ F.T + Q
            lost += 1
            pred = np.concatenate([x[:, :2] - x[:, 2:4] / 2, x[:, :2] + x[:, 2:4] / 2], axis=1)
            z = np.concatenate([(dets[:, :2] + dets[:, 2:]) / 2, dets[:, 2:] - dets[:, :2]], axis=1)
            mr = md = np.zeros(0, dtype=np.intp)
            if len(x) and len(dets):
                _, col, _ = lap.lapjv(1.0 - iou_matrix(pred, dets), extend_cost=True, cost_limit=1 - self.min_iou)
                mr = np.flatnonzero(col >= 0)
                md = col[mr]
            if len(mr):
                Pm = P[mr]
                S = Pm[:, :4, :4] + ((np.maximum(x[mr, 3], 1.0) / 20) ** 2)[:, None, None] * np.eye(4)
                K = Pm @ H.T @ np.linalg.inv(S)
                x[mr] += (K @ (z[md] - x[mr, :4])[:, :, None])[:, :, 0]
                P[mr] = Pm - K @ H @ Pm
                hits[mr] += 1
                lost[mr] = 0
            new = np.ones(len(dets), dtype=bool)
            new[md] = False
            if new.any():
                n = int(new.sum())
                x = np.concatenate([x, np.concatenate([z[new], np.zeros((n, 4))], axis=1)])
                hn = np.maximum(z[new, 3], 1.0)
                Pn = np.zeros((n, 8, 8))
                Pn[:, range(4), range(4)] = ((hn / 10) ** 2)[:, None]
                Pn[:, range(4, 8), range(4, 8)] = ((hn / 16) ** 2)[:, None]
                P = np.concatenate([P, Pn])
                hits = np.concatenate([hits, np.ones(n, dtype=np.int64)])
                lost = np.concatenate([lost, np.zeros(n, dtype=np.int64)])
            reported += int(((lost == 0) & (hits >= self.min_hits)).sum())
            keep = lost <= self.max_age
            if not keep.all():
                x, P, hits, lost = x[keep], P[keep], hits[keep], lost[keep]
        return reported


def plain_sort_seconds(pipeline, seq_dir) -> tuple[int, float]:
    """Frames and loop seconds of PlainSort over the same preprocessed detections as `pipeline`."""
    from mifkit.io.mot import read_detections, read_seqinfo
    from mifkit.runner import preprocess_detections, sequence_score_scale

    seq = read_seqinfo(seq_dir)
    table = preprocess_detections(read_detections(seq_dir / "det" / "det.txt", seq), pipeline.detections,
                                  sequence_score_scale(pipeline, seq))
    bounds = np.searchsorted(table.frames, np.arange(1, seq.length + 2), side="left")
    per_frame = [table.boxes[bounds[f]:bounds[f + 1]] for f in range(seq.length)]
    t0 = time.perf_counter()
    PlainSort().run(per_frame)
    return seq.length, time.perf_counter() - t0


def legacy_seconds(pipeline, registry, seq_dir, options, expected: dict | None = None) -> tuple[int, float]:
    """The pre-Tracker loop on one sequence; with `expected`, checks it gives the same rows."""
    from runner_loop_v0 import legacy_track

    n, loop, rows = legacy_track(seq_dir, pipeline, registry, options)
    if expected is not None and seq_dir in expected and not np.array_equal(rows, expected[seq_dir]):
        raise SystemExit(f"runner_v0 and Tracker disagree on {seq_dir.name}: not the same work")
    return n, loop


def tracker_seconds(pipeline, registry, seq_dir, options, keep: dict | None = None) -> tuple[int, float]:
    from mifkit.runner import track_sequence

    r = track_sequence(seq_dir, pipeline, registry, options)
    if keep is not None:
        keep[seq_dir] = r.rows
    return r.frames, r.loop_seconds


def interleaved_seconds(pipeline, registry, seq_dir, options, first: int,
                        check_input: bool = False) -> tuple[int, float, float]:
    """(frames, Tracker seconds, v0 seconds) of `Tracker.update` and the v0 loop run frame by frame in
    turn (which one goes first alternates per frame, from `first`): both meet the same machine state
    at once, so other load on a shared machine slows both alike. Fed as `track_sequence` feeds it
    (files validated once: `check_input=False`), or with `check_input` as a user's own loop does."""
    from runner_loop_v0 import legacy_frames

    from mifkit.io.mot import read_detections, read_seqinfo
    from mifkit.runner import CameraMotionSource, sequence_score_scale
    from mifkit.tracker import Tracker

    seq = read_seqinfo(seq_dir)
    table = read_detections(seq_dir / "det" / "det.txt", seq)
    tracker = Tracker(pipeline, frame_size=(seq.width, seq.height), fps=seq.frame_rate, name=seq.name,
                      score_scale=sequence_score_scale(pipeline, seq), registry=registry)
    cached = CameraMotionSource(tracker.stages["camera"], seq, options.camera_motion_dir,
                                pipeline.stages["motion"].name).cached if tracker.uses_camera_motion else None
    if tracker.uses_camera_motion and cached is None:
        raise SystemExit(f"{seq_dir.name}: --interleave frames reads camera motion from files")
    bounds = np.searchsorted(table.frames, np.arange(1, seq.length + 2), side="left").tolist()
    v0 = legacy_frames(seq_dir, pipeline, registry, options)
    v0_seconds = 0.0
    for f in range(1, seq.length + 1):
        lo, hi = bounds[f - 1], bounds[f]
        warp = None if cached is None else cached[f - 1]
        if (f + first) % 2:
            tracker.update(table.boxes[lo:hi], table.scores[lo:hi], camera_warp=warp, check_input=check_input)
            v0_seconds += next(v0)
        else:
            v0_seconds += next(v0)
            tracker.update(table.boxes[lo:hi], table.scores[lo:hi], camera_warp=warp, check_input=check_input)
    try:
        next(v0)
        raise SystemExit(f"{seq_dir.name}: the v0 loop has more frames than the sequence")
    except StopIteration as done:
        v0_rows = done.value[1]
    if not np.array_equal(tracker.finish(), v0_rows):
        raise SystemExit(f"runner_v0 and Tracker disagree on {seq_dir.name}: not the same work")
    return seq.length, tracker.timings.loop_seconds, v0_seconds


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="folder of MOTChallenge sequences")
    ap.add_argument("--camera-motion", default=str(REPO.parent / "shared" / "data" / "gmc" / "MOTChallenge"),
                    help="folder of GMC-<seq>.txt files (for camera-aware pipelines)")
    ap.add_argument("--pipeline", default=str(REPO / "pipelines" / "mi.yaml"))
    ap.add_argument("--baseline", default=str(REPO / "pipelines" / "kalman.yaml"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="cpu: time loops by this thread's CPU time, which a loaded machine disturbs less")
    ap.add_argument("--interleave", choices=("sequences", "frames"), default="sequences",
                    help="frames: only the pipeline's Tracker against its v0 loop, frame by frame in turn "
                         "(steadier on a loaded machine)")
    ap.add_argument("--check-input", action="store_true",
                    help="with --interleave frames: Tracker.update checks every frame's arrays, as for a "
                         "user's own loop (mifkit run passes check_input=False: its files are validated once)")
    args = ap.parse_args(argv)
    if args.clock == "cpu":  # every loop timer (Tracker, the v0 loop, PlainSort) reads time.perf_counter
        time.perf_counter = time.thread_time

    from mifkit.config import resolve_pipeline
    from mifkit.io.mot import find_sequences
    from mifkit.plugins import build_registry
    from mifkit.runner import RunOptions

    registry = build_registry()
    cm = Path(args.camera_motion) if args.camera_motion and Path(args.camera_motion).is_dir() else None
    options = RunOptions(camera_motion_dir=cm, progress=False)
    seq_dirs = find_sequences(Path(args.data))
    named = {"pipeline": resolve_pipeline(args.pipeline, registry),
             "baseline": resolve_pipeline(args.baseline, registry)}
    if args.interleave == "frames":
        return frames_main(named["pipeline"], registry, seq_dirs, options, args.repeats, args.check_input)
    keys = (*named, "runner_v0", "plain_sort")
    rows: dict = {}
    runs = {  # one sequence through one loop: (frames, loop seconds)
        "pipeline": lambda d: tracker_seconds(named["pipeline"], registry, d, options, rows),
        "baseline": lambda d: tracker_seconds(named["baseline"], registry, d, options),
        "runner_v0": lambda d: legacy_seconds(named["pipeline"], registry, d, options, rows),
        "plain_sort": lambda d: plain_sort_seconds(named["baseline"], d),
    }
    # seconds[key][repeat][sequence]; every sequence runs through all four loops back to back (the
    # order rotated from the second repeat on), so each comparison is made under one machine state
    seconds: dict[str, list[list[float]]] = {k: [] for k in keys}
    frames = 0
    for rep in range(max(1, args.repeats)):
        for k in keys:
            seconds[k].append([])
        frames = 0
        for i, seq_dir in enumerate(seq_dirs):
            shift = 0 if rep == 0 else (rep + i) % len(keys)  # the first pass in order: rows before v0's check
            order = keys[shift:] + keys[:shift]
            for k in order:
                n, s = runs[k](seq_dir)
                seconds[k][-1].append(s)
            frames += n
    # best: each sequence's least disturbed run, summed (a disturbance hits one sequence of one loop,
    # not a whole pass); median: of the repeats' whole-pass totals
    best = {k: frames / sum(min(col) for col in zip(*v)) for k, v in seconds.items()}
    median = {k: frames / statistics.median(sum(r) for r in v) for k, v in seconds.items()}
    names = {k: p.name for k, p in named.items()} | {"plain_sort": "plain-numpy SORT",
                                                      "runner_v0": f"{named['pipeline'].name} (v0 loop)"}
    for key in keys:
        print(f"{key:<10} {names[key]:<17} {best[key]:8.0f} frames/s (per-sequence best of {args.repeats}; "
              f"median pass {median[key]:.0f}) over {frames} frames")
    for base in ("runner_v0", "baseline", "plain_sort"):
        print(f"ratio {names['pipeline']} / {names[base]}: {best['pipeline'] / best[base]:.2f} "
              f"(median passes: {median['pipeline'] / median[base]:.2f})")
    return 0


def frames_main(pipeline, registry, seq_dirs, options, repeats: int, check_input: bool) -> int:
    """--interleave frames: per repeat, every sequence through both loops at once; the ratio per pass."""
    ratios = []
    for rep in range(max(1, repeats)):
        frames, tracker, v0 = 0, 0.0, 0.0
        for i, seq_dir in enumerate(seq_dirs):
            n, t, v = interleaved_seconds(pipeline, registry, seq_dir, options, first=rep + i,
                                          check_input=check_input)
            frames, tracker, v0 = frames + n, tracker + t, v0 + v
        ratios.append(v0 / tracker)
        print(f"pass {rep + 1}: {pipeline.name} Tracker {frames / tracker:.0f} frames/s, v0 loop {frames / v0:.0f} "
              f"frames/s over {frames} frames, frame-interleaved, check_input={check_input}; ratio {v0 / tracker:.3f}",
              flush=True)
    print(f"ratio {pipeline.name} / {pipeline.name} (v0 loop), frame-interleaved: median of {len(ratios)} "
          f"passes {statistics.median(ratios):.3f} (range {min(ratios):.3f}-{max(ratios):.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
