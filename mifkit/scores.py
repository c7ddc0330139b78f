"""Detector-agnostic score thresholds: every threshold in a pipeline is on one normalised scale.

Detectors disagree on what a score is: FRCNN and YOLO give probabilities in [0, 1], DPM gives SVM
margins (about -0.5 .. 4.8), ACF gives boosting sums (about 0 .. 120). A pipeline states its
thresholds once (`detections.min_score`, `association.params.high_score`,
`lifecycle.params.min_birth_score`) on a probability-like scale, and a `ScoreScale` maps each
detector's raw scores onto that scale before any stage sees them. Stages never know which detector
made a box; result files keep the raw scores.

Scales (`detections.score_scale`):
  probability  raw scores are already probabilities: used as given.
  dpm          DPM margins, through anchors that reproduce the thresholds the MOT17 pipelines were
               measured with (raw -0.5 / 0.0 / 0.3 are 0.1 / 0.5 / 0.6).
  anchors      the user's own piecewise-linear map (`detections.score_anchors: [[raw, norm], ...]`).
  rank         the running empirical CDF of the raw scores seen so far: a score's normalised value
               is the fraction of seen scores at or below it. Invariant to any monotone rescaling,
               so it suits a detector whose scale nobody declared.
  auto         `probability` while every score seen lies in [0, 1]; from the first score outside
               it on, `rank` (over all scores seen, including the earlier ones).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from mifkit.errors import MifkitError

SCALES = ("auto", "probability", "dpm", "rank", "anchors")

# MOT17's public detectors, known by the sequence-name suffix of the MOTChallenge folders.
DETECTOR_SCALES = {"DPM": "dpm", "FRCNN": "probability", "SDP": "probability"}

DPM_ANCHORS = ((-3.0, 0.0), (-0.5, 0.1), (0.0, 0.5), (0.3, 0.6), (5.0, 1.0))

MAX_RANK_SAMPLES = 20_000
"""The rank scale keeps at most this many scores (the first ones seen): then it stays fixed."""


class ScoreScale:
    """Maps a frame's raw scores to the normalised scale; `rank` and `auto` learn as they go."""

    name = "probability"

    def normalize(self, raw: np.ndarray) -> np.ndarray:
        return raw

    def stats(self) -> dict[str, float | int]:
        return {}


class AnchorScale(ScoreScale):
    def __init__(self, name: str, anchors: Sequence[Sequence[float]]) -> None:
        pts = np.asarray(anchors, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2 or not np.isfinite(pts).all():
            raise MifkitError("expected at least two [raw, normalised] pairs of finite numbers",
                              key="detections.score_anchors")
        if (np.diff(pts[:, 0]) <= 0).any() or (np.diff(pts[:, 1]) < 0).any():
            raise MifkitError("anchors must increase in raw score and never decrease in normalised score",
                              key="detections.score_anchors")
        self.name = name
        self.raw, self.norm = pts[:, 0].copy(), pts[:, 1].copy()

    def normalize(self, raw: np.ndarray) -> np.ndarray:
        return np.interp(raw, self.raw, self.norm)


class RankScale(ScoreScale):
    name = "rank"

    def __init__(self, max_samples: int = MAX_RANK_SAMPLES) -> None:
        self.max_samples = max_samples
        self.seen = np.zeros(0)

    def observe(self, raw: np.ndarray) -> None:
        room = self.max_samples - len(self.seen)
        if room > 0 and len(raw):
            new = np.sort(raw[:room])
            self.seen = np.insert(self.seen, np.searchsorted(self.seen, new), new)

    def normalize(self, raw: np.ndarray) -> np.ndarray:
        self.observe(raw)
        if len(self.seen) == 0:
            return raw.astype(np.float64, copy=True)
        return np.searchsorted(self.seen, raw, side="right") / len(self.seen)

    def stats(self) -> dict[str, float | int]:
        return {"rank_samples": len(self.seen)}


class AutoScale(ScoreScale):
    name = "auto"

    def __init__(self) -> None:
        self.rank = RankScale()
        self.switched = False

    def normalize(self, raw: np.ndarray) -> np.ndarray:
        if not self.switched and len(raw) and (raw.min() < 0.0 or raw.max() > 1.0):
            self.switched = True
        if self.switched:
            return self.rank.normalize(raw)
        self.rank.observe(raw)
        return raw

    def stats(self) -> dict[str, float | int]:
        return {"rank_calibrated": int(self.switched)}


def make_score_scale(name: str, anchors: Sequence[Sequence[float]] | None = None) -> ScoreScale:
    if name == "probability":
        return ScoreScale()
    if name == "dpm":
        return AnchorScale("dpm", DPM_ANCHORS)
    if name == "anchors":
        if anchors is None:
            raise MifkitError("score_scale 'anchors' needs detections.score_anchors: [[raw, normalised], ...]",
                              key="detections.score_anchors")
        return AnchorScale("anchors", anchors)
    if name == "rank":
        return RankScale()
    if name == "auto":
        return AutoScale()
    raise MifkitError(f"unknown score scale {name!r}; expected one of {', '.join(SCALES)}",
                      key="detections.score_scale")


def scale_for_detector(declared: str, detector: str | None) -> str:
    """A pipeline's `auto` becomes the known scale of a named detector (MOT17's DPM, FRCNN, SDP)."""
    if declared == "auto" and detector is not None:
        return DETECTOR_SCALES.get(detector, "auto")
    return declared
