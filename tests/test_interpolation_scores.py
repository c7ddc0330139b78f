"""Gap interpolation only between rows of confident detections, on the normalised score scale
(`lifecycle.params.interpolate_min_score`): the per-row normalised score the lifecycle recovers, and
what it changes on a track."""

from __future__ import annotations

import numpy as np

from helpers import DATA, MINI_SEQ
from mifkit.io.mot import read_detections, read_seqinfo
from mifkit.scores import make_score_scale
from mifkit.tracker import Tracker
from mifkit_plugins.lifecycle import interpolate_gaps, row_scores


def acf_like(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).gamma(2.0, 20.0, size=n)  # 0..~150, like ACF margins


def test_interpolation_skips_gaps_with_an_unsupported_end():
    frames = np.array([1, 2, 5, 6, 9, 10], dtype=float)
    rows = np.stack([frames, np.ones(6), frames, frames, frames + 10, frames + 30, np.full(6, 0.9)], 1)
    ends = np.array([True, True, True, False, True, True])  # the gap 6 -> 9 starts at a low-score row
    out = interpolate_gaps(rows, 5, ends)
    assert out[:, 0].tolist() == [1, 2, 3, 4, 5, 6, 9, 10]
    assert interpolate_gaps(rows, 5)[:, 0].tolist() == list(range(1, 11))  # without ends: every gap


def test_row_scores_are_the_normalised_scores_of_the_detections_behind_the_rows():
    """Rows carry raw ACF-like scores; the lifecycle pairs them with the running-rank scores exactly."""
    seq = read_seqinfo(MINI_SEQ)
    table = read_detections(MINI_SEQ / "det" / "det.txt", seq)
    raw = np.round(acf_like(len(table), seed=3), 1)  # rounded: ties within a frame occur
    overrides = ["lifecycle.params.interpolate_max_gap=10", "lifecycle.params.interpolate_min_score=0.5"]
    tracker = Tracker("mi", frame_size=(seq.width, seq.height), overrides=overrides)
    scale = make_score_scale("auto")
    expected = {}
    for f in range(1, seq.length + 1):
        sel = table.frames == f
        tracker.update(table.boxes[sel], raw[sel], camera_warp=np.eye(2, 3))
        expected[f] = dict(zip(raw[sel].tolist(), scale.normalize(raw[sel]).tolist()))
    rows = np.concatenate(tracker._rows)
    got = row_scores(rows, tracker._lifecycle._row_norm)
    want = np.array([expected[int(f)][s] for f, s in rows[:, [0, 6]]])
    assert len(rows) > 100 and tracker.stats()["detections.rank_calibrated"] == 1
    np.testing.assert_array_equal(got, want)
    assert (want < 0.5).any() and (want >= 0.5).any()  # both sides of the threshold occur


def person(frames, scores):
    """One pedestrian walking right at 4 px/frame, detected on `frames` with `scores`."""
    return {f: (np.array([[100.0 + 4 * f, 200.0, 160.0 + 4 * f, 350.0]]), np.array([s]))
            for f, s in zip(frames, scores)}


def track(dets: dict, n_frames: int, min_score) -> np.ndarray:
    overrides = ["lifecycle.params.interpolate_max_gap=10", "detections.score_scale=probability",
                 "lifecycle.params.min_length=1"]
    if min_score is not None:
        overrides.append(f"lifecycle.params.interpolate_min_score={min_score}")
    tracker = Tracker("mi", frame_size=(640, 480), overrides=overrides)
    for f in range(1, n_frames + 1):
        boxes, scores = dets.get(f, (np.zeros((0, 4)), np.zeros(0)))
        tracker.update(boxes, scores, camera_warp=np.eye(2, 3))
    return tracker.finish()


def test_a_gap_after_a_low_score_box_stays_a_gap():
    # confident frames 1-10, a low-score box matched in the second round at 11, nothing 12-15, then 16-20
    frames = list(range(1, 12)) + list(range(16, 21))
    scores = [0.9] * 10 + [0.3] + [0.9] * 5
    filled = track(person(frames, scores), 20, None)
    guarded = track(person(frames, scores), 20, 0.5)
    assert len(np.unique(filled[:, 1])) == 1 == len(np.unique(guarded[:, 1]))
    assert filled[:, 0].tolist() == list(range(1, 21))  # interpolated through 12-15
    assert guarded[:, 0].tolist() == frames  # 11 is a 0.3 box: the gap 11 -> 16 is left open
    confident = [0.9] * 16  # the same track with a confident box at 11: filled either way
    np.testing.assert_array_equal(track(person(frames, confident), 20, 0.5), track(person(frames, confident), 20, None))


def test_threshold_zero_fills_every_gap_a_detection_bounds():
    """Every row of a pipeline without predicted boxes is owned by a detection, so a threshold of 0 is
    the same as no threshold, also in frames where tentative tracks (removed in finalize) had rows."""
    seq_dir = DATA / "motion" / "seqs" / "MOT17-10-FRCNN"  # many short-lived tentative tracks
    seq = read_seqinfo(seq_dir)
    table = read_detections(seq_dir / "det" / "det.txt", seq)
    outs = []
    for value in ("null", "0.0"):
        tracker = Tracker("mi", frame_size=(seq.width, seq.height),
                          overrides=[f"lifecycle.params.interpolate_min_score={value}"])
        for f in range(1, seq.length + 1):
            sel = table.frames == f
            tracker.update(table.boxes[sel], table.scores[sel], camera_warp=np.eye(2, 3))
        outs.append(tracker.finish())
    filled = len(outs[0]) - len(np.concatenate(tracker._rows))
    assert filled != 0  # the comparison covers interpolated rows
    np.testing.assert_array_equal(outs[0], outs[1])
