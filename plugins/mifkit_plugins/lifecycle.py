"""Built-in lifecycle stage: birth, confirmation, death and post-processing of trajectories."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from mifkit.params import param
from mifkit.plugins import hookimpl
from mifkit.stages import Detections, Frame, LifecycleStage, TrackView

# Lost tracks are kept and compared every frame for max_age frames, so the per-frame cost grows
# with it; 1000 frames (33 s at 30 frames/s) is far beyond any reconnection gap that helps.
MAX_AGE = 1000


@dataclass(frozen=True)
class LifecycleParams:
    min_hits: int = param(3, "consecutive matches from birth that confirm a track; a track missed "
                             "before that is dropped with its rows", ge=1)
    max_age: int = param(30, "frames a lost track is kept for reconnection (the paper's time gap)", ge=0,
                          le=MAX_AGE)
    min_birth_score: float | None = param(None, "unmatched detections whose normalised score is below this "
                                                "start no track (null: every unmatched detection does)")
    min_length: int = param(5, "post-processing: trajectories with fewer rows are removed (paper: 5)", ge=1)
    interpolate_max_gap: int = param(0, "post-processing: fill gaps of at most this many missing frames inside a "
                                        "trajectory by linear interpolation of the boxes (0: off; not in the "
                                        "paper, which only removes short trajectories)", ge=0, le=MAX_AGE)
    interpolate_min_score: float | None = param(
        None, "post-processing: a gap is filled only when the rows on both sides come from detections whose "
              "normalised score is at least this (null: every gap up to interpolate_max_gap); rows without a "
              "detection score count as below it", ge=0.0, le=1.0)
    output_box: Literal["state", "detection"] = param(
        "state", "box written for a matched track: the motion estimate after update, or the detection")


class DefaultLifecycle(LifecycleStage[LifecycleParams]):
    """Tentative -> confirmed after min_hits; lost up to max_age; short trajectories removed."""

    name = "default"
    Params = LifecycleParams

    def __init__(self, params: LifecycleParams, sequence) -> None:
        super().__init__(params, sequence)
        self._confirmed: list[np.ndarray] = []
        self.birth_score = params.min_birth_score
        # Normalised scores of the detections that own a reported row, per frame (see `row_scores`).
        self._row_norm: dict[int, np.ndarray] = {}

    def spawn(self, detections: Detections, unmatched: np.ndarray, frame: Frame) -> np.ndarray:
        born = unmatched if self.birth_score is None else unmatched[detections.scores[unmatched] >= self.birth_score]
        if self.params.interpolate_max_gap > 0 and self.params.interpolate_min_score is not None \
                and self.sequence.post_processed:
            # Every detection that is not left unmatched here is matched to a track or starts one, and every
            # such track reports a row this frame (`report`): their normalised scores are this frame's rows'.
            owned = np.ones(len(detections), dtype=bool)
            owned[unmatched] = False
            owned[born] = True
            self._row_norm[frame.index] = np.sort(detections.scores[owned])
        return born

    def report(self, tracks: TrackView, frame: Frame) -> np.ndarray:
        newly = tracks.hits == self.params.min_hits  # confirmed by this frame's match
        if newly.any() and self.sequence.post_processed:
            self._confirmed.append(tracks.ids[newly])
        return tracks.time_since_update == 0

    def keep(self, tracks: TrackView, frame: Frame) -> np.ndarray:
        tentative_missed = (tracks.hits < self.params.min_hits) & (tracks.time_since_update > 0)
        return (tracks.time_since_update <= self.params.max_age) & ~tentative_missed

    def confirmed(self, tracks: TrackView, frame: Frame) -> np.ndarray:
        return tracks.hits >= self.params.min_hits

    def output_boxes(self) -> str:
        return self.params.output_box

    def finalize(self, rows: np.ndarray) -> np.ndarray:
        if len(rows) == 0:
            return rows
        fill = self.params.interpolate_max_gap > 0
        ends = None
        if fill and self.params.interpolate_min_score is not None:
            # on every row the tracker reported (before tracks are removed), so each frame's rows still
            # pair one to one with the detections that owned them
            ends = row_scores(rows, self._row_norm) >= self.params.interpolate_min_score
        confirmed = np.unique(np.concatenate(self._confirmed)) if self._confirmed else np.zeros(0)
        kept = np.isin(rows[:, 1], confirmed)
        ids, counts = np.unique(rows[kept, 1], return_counts=True)
        kept &= np.isin(rows[:, 1], ids[counts >= self.params.min_length])
        rows = rows[kept]
        if fill:
            rows = interpolate_gaps(rows, self.params.interpolate_max_gap, None if ends is None else ends[kept])
        return rows


def row_scores(rows: np.ndarray, norm_by_frame: dict[int, np.ndarray]) -> np.ndarray:
    """(R,) normalised detection score of each result row, NaN where it cannot be known.

    Rows carry raw scores; the tracker normalises them per frame with a map that is monotone within the
    frame (an anchor curve, or the running rank), so sorting a frame's rows by raw score and its owned
    detections by normalised score pairs them exactly (equal raw scores have equal normalised ones). A frame
    whose row count differs from its owned detections (rows from predicted boxes, e.g. a refine stage) gets
    NaN, which `interpolate_gaps` treats as a low score.
    """
    out = np.full(len(rows), np.nan)
    if not len(rows):
        return out
    order = np.lexsort((rows[:, 6], rows[:, 0]))
    frames = rows[order, 0]
    starts = np.flatnonzero(np.r_[True, frames[1:] != frames[:-1]])
    stops = np.r_[starts[1:], len(frames)]
    for lo, hi in zip(starts.tolist(), stops.tolist()):
        norm = norm_by_frame.get(int(frames[lo]))
        if norm is not None and len(norm) == hi - lo:
            out[order[lo:hi]] = norm
    return out


def interpolate_gaps(rows: np.ndarray, max_gap: int, ends: np.ndarray | None = None) -> np.ndarray:
    """Add linearly interpolated rows for gaps of 1..max_gap missing frames within each identity.

    `rows` (R, 7): frame, id, x1, y1, x2, y2, score. `ends` (R,) bool, optional: rows a gap may start or
    end at (e.g. rows of confident detections); a gap with either side False stays a gap, so a track that
    only lived on low-score boxes is not stretched over frames where nothing supported it. Interpolated
    rows take the smaller score of the two ends. The result is sorted by (frame, id), like the runner's rows.
    """
    if len(rows) < 2:
        return rows
    order = np.lexsort((rows[:, 0], rows[:, 1]))
    r = rows[order]
    same = r[1:, 1] == r[:-1, 1]
    missing = (r[1:, 0] - r[:-1, 0] - 1).astype(np.int64)
    ok = same & (missing >= 1) & (missing <= max_gap)
    if ends is not None:
        e = np.asarray(ends, dtype=bool)[order]
        ok &= e[1:] & e[:-1]
    fill = np.flatnonzero(ok)
    if len(fill) == 0:
        return rows
    counts = missing[fill]
    start = np.repeat(fill, counts)
    offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts) + 1  # 1..gap
    t = offsets / np.repeat(counts + 1, counts)
    a, b = r[start], r[start + 1]
    new = np.empty((len(start), 7))
    new[:, 0] = a[:, 0] + offsets
    new[:, 1] = a[:, 1]
    new[:, 2:6] = a[:, 2:6] + t[:, None] * (b[:, 2:6] - a[:, 2:6])
    new[:, 6] = np.minimum(a[:, 6], b[:, 6])
    out = np.concatenate([rows, new])
    return out[np.lexsort((out[:, 1], out[:, 0]))]


@hookimpl
def register_stages():
    return [DefaultLifecycle]
