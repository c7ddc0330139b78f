"""Lifecycle options used by the motion pipelines: birth score, short-track removal, gap filling."""

from __future__ import annotations

import numpy as np

from mifkit.stages import Detections, Frame, SequenceInfo, TrackView
from mifkit_plugins.lifecycle import DefaultLifecycle, LifecycleParams, interpolate_gaps

SEQ = SequenceInfo("MOT17-02-DPM", 30.0, 100, 1920, 1080, detector="DPM")


def test_birth_score_threshold_is_inclusive():
    dets = Detections(np.zeros((4, 4)), np.array([0.2, 0.49, 0.5, 0.6]))
    life = DefaultLifecycle(LifecycleParams(min_birth_score=0.5), SEQ)
    assert life.spawn(dets, np.arange(4), Frame(1, SEQ, None)).tolist() == [2, 3]
    assert life.spawn(dets, np.array([0, 3]), Frame(1, SEQ, None)).tolist() == [3]
    every = DefaultLifecycle(LifecycleParams(), SEQ)
    assert every.spawn(dets, np.arange(4), Frame(1, SEQ, None)).tolist() == [0, 1, 2, 3]


def rows_of(track_id, frames, x0=0.0, dx=10.0):
    frames = np.asarray(frames, dtype=float)
    x = x0 + dx * (frames - frames[0])
    return np.stack([frames, np.full_like(frames, track_id), x, x + 5, x + 20, x + 45, np.full_like(frames, 0.9)], 1)


def test_interpolation_fills_short_gaps_linearly_and_leaves_long_ones():
    a = rows_of(1, [1, 2, 5, 6])  # gap of 2 missing frames (3, 4)
    b = rows_of(2, [1, 10])  # gap of 8: beyond max_gap 3
    rows = np.concatenate([a, b])
    rows = rows[np.lexsort((rows[:, 1], rows[:, 0]))]
    out = interpolate_gaps(rows, 3)
    one = out[out[:, 1] == 1]
    assert one[:, 0].tolist() == [1, 2, 3, 4, 5, 6]
    np.testing.assert_allclose(one[2, 2:6], [20.0, 25.0, 40.0, 65.0])  # frame 3 between frame 2 and 5
    np.testing.assert_allclose(one[3, 2:6], [30.0, 35.0, 50.0, 75.0])
    assert (out[out[:, 1] == 2][:, 0] == [1, 10]).all()
    assert (np.diff(out[:, 0]) >= 0).all()  # sorted by frame, like the runner's rows


def test_finalize_removes_short_tracks_then_interpolates():
    life = DefaultLifecycle(LifecycleParams(min_hits=1, min_length=3, interpolate_max_gap=5), SEQ)
    ids = np.array([1, 2])
    view = TrackView(ids, np.array([1, 1]), np.array([1, 1]), np.array([0, 0]), np.array([1, 1]))
    life.report(view, Frame(1, SEQ, None))  # both confirmed at their first hit
    rows = np.concatenate([rows_of(1, [1, 2, 6]), rows_of(2, [1, 4])])
    out = life.finalize(rows[np.lexsort((rows[:, 1], rows[:, 0]))])
    assert set(out[:, 1].tolist()) == {1.0}  # id 2 had 2 rows < min_length: removed before filling
    assert out[:, 0].tolist() == [1, 2, 3, 4, 5, 6]
