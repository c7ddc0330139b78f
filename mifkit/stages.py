"""The stage interfaces: the architecture of mifkit.

A tracker is one stage per kind, run frame by frame by `mifkit.Tracker`. The tracker owns the
frame loop and the track store; a stage sees only the small typed values defined here and the per-track
columns it created itself. Boxes are always float64 `x1, y1, x2, y2` (top-left, bottom-right) in
full-resolution pixels. Every method is vectorised over tracks / detections / candidate pairs.

Kinds, in the order the runner calls them each frame:
  camera      -> 2x3 warp previous frame -> current frame (only when the motion stage uses it)
  motion      -> predict every track, distances for candidate pairs, update matched tracks
  blocking    -> candidate (track, detection) pairs; everything else is an impossible match
  reid        -> one embedding (and visibility) per detection
  appearance  -> per-track feature history, appearance distance for candidate pairs
  association -> combine the distances, solve the assignment over the candidate graph
  lifecycle   -> birth, death, which tracks are reported, post-processing of the result
  refine      -> (optional, after motion, before blocking) Algorithm 1's Regress_and_Classify: each
                 track's predicted box regressed on the image and scored as person or not. Listed
                 last in KINDS so that existing pipelines print (`mifkit show`) in their old order.
See docs/architecture.md for the full contract.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Callable, ClassVar, Generic, TypeVar

import numpy as np

from mifkit.params import NoParams

P = TypeVar("P")
"""A stage's parameter dataclass: `class EccCamera(CameraStage[EccParams])` types `self.params`."""

TrackColumns = dict[str, np.ndarray]
"""A stage's per-track state: named arrays whose first axis is the track row.

The runner appends rows for new tracks and drops rows of dead tracks, in every stage's columns at
once; a stage may replace or mutate its own arrays but must keep the first axis equal to T."""

KINDS = ("camera", "motion", "blocking", "reid", "appearance", "association", "lifecycle", "refine")


@dataclass(frozen=True)
class SequenceInfo:
    """What a stage may know about the sequence being tracked."""

    name: str
    frame_rate: float
    length: int
    width: int
    height: int
    image_dir: Path | None = None
    image_ext: str = ".jpg"
    detector: str | None = None
    # False: `finalize` will never be called (a live stream tracked online only), so a stage keeps
    # nothing for it and its memory does not grow with the stream's length
    post_processed: bool = True

    @property
    def has_images(self) -> bool:
        return self.image_dir is not None


@dataclass
class Detections:
    """The detections of one frame after preprocessing (score threshold, NMS)."""

    boxes: np.ndarray  # (D, 4) float64 x1, y1, x2, y2
    scores: np.ndarray  # (D,) float64

    def __len__(self) -> int:
        return self.boxes.shape[0]


@dataclass
class Embeddings:
    """Appearance of each detection of a frame, from a `reid` stage."""

    features: np.ndarray  # (D, C) float32, L2-normalised
    visibility: np.ndarray | None = None  # (D,) float32 in [0, 1], or None if the model has no such branch
    # (D,) bool: detections actually embedded (None: all). The tracker embeds only those the
    # association stage asks for (`AssociationStage.needs_appearance`); the others have zero features.
    computed: np.ndarray | None = None


@dataclass
class TrackView:
    """Read-only view of the runner's core track columns (one row per live track)."""

    ids: np.ndarray  # (T,) int64 track identities as written to results
    hits: np.ndarray  # (T,) int64 number of frames with a matched detection
    age: np.ndarray  # (T,) int64 frames since birth
    time_since_update: np.ndarray  # (T,) int64 frames since the last match (0 = matched this frame)
    start_frame: np.ndarray  # (T,) int64
    # the appearance stage's columns (read only; None without appearance), for an association stage
    # that judges how far a track's feature history can be trusted
    appearance: TrackColumns | None = None

    def __len__(self) -> int:
        return self.ids.shape[0]


@dataclass
class Candidates:
    """Sparse candidate graph between tracks and detections, sorted by (track, detection)."""

    track_idx: np.ndarray  # (P,) intp
    det_idx: np.ndarray  # (P,) intp
    n_tracks: int
    n_dets: int

    def __len__(self) -> int:
        return self.track_idx.shape[0]

    @classmethod
    def dense(cls, n_tracks: int, n_dets: int) -> "Candidates":
        t, d = np.divmod(np.arange(n_tracks * n_dets, dtype=np.intp), max(n_dets, 1))
        return cls(t, d, n_tracks, n_dets)


@dataclass
class Matches:
    track_idx: np.ndarray  # (M,) intp rows of the track store
    det_idx: np.ndarray  # (M,) intp rows of the frame's detections


@dataclass
class AssociationInput:
    """Everything an association stage may use; distances are per candidate pair."""

    frame: int
    tracks: TrackView
    track_boxes: np.ndarray  # (T, 4) predicted boxes
    detections: Detections
    candidates: Candidates
    motion_distance: np.ndarray | None  # (P,) e.g. squared Mahalanobis; None if the motion stage has none
    motion_dof: int  # degrees of freedom of motion_distance, for chi-square gating
    appearance_distance: np.ndarray | None  # (P,) in [0, 2] (cosine), NaN: not embedded; None without appearance


class Frame:
    """One frame as a stage sees it. Images are decoded lazily, only when a stage asks."""

    __slots__ = ("index", "sequence", "camera_warp", "_loader", "_image")

    def __init__(self, index: int, sequence: SequenceInfo, loader: Callable[[int], np.ndarray] | None) -> None:
        self.index = index
        self.sequence = sequence
        self.camera_warp: np.ndarray | None = None  # (2, 3) previous -> current, set by the runner
        self._loader = loader
        self._image: np.ndarray | None = None

    def image(self) -> np.ndarray:
        """BGR uint8 image of this frame (decoded on first use, then cached)."""
        if self._image is None:
            if self._loader is None:
                from mifkit.errors import MifkitError

                raise MifkitError(f"sequence '{self.sequence.name}' has no images, but a stage needs them")
            self._image = self._loader(self.index)
        return self._image


class Stage(Generic[P]):
    """Base of all stages. Subclasses set `kind` (via the kind base class), `name` and `Params`, and
    name the same dataclass as the type argument (`MotionStage[KalmanParams]`) so that
    `self.params.alpha` type-checks.

    A stage instance lives for one sequence: the runner builds a fresh one per sequence, so state
    never leaks between sequences. Heavy shared resources (model weights) belong in a module-level
    cache, not in the instance.
    """

    kind: ClassVar[str] = ""
    name: ClassVar[str] = ""
    Params: ClassVar[type[Any]] = NoParams
    needs_images: ClassVar[bool] = False
    active: ClassVar[bool] = True  # False for the `none` stages: the runner skips their calls

    def __init__(self, params: P, sequence: SequenceInfo) -> None:
        self.params: P = params
        self.sequence = sequence

    @classmethod
    def check(cls, params: P) -> None:
        """Checks of `params` beyond each field's declared type and bounds (an odd size, two fields
        that exclude each other). `mifkit show` and every run call it while validating the pipeline,
        before any sequence exists, so a constructor never has to. Raise `MifkitError(message,
        key=<parameter name>)`; the caller turns the key into the YAML's file:line."""

    def stats(self) -> dict[str, float | int]:
        """Counters worth reporting after a run (e.g. ECC non-convergences)."""
        return {}

    @classmethod
    def summary(cls) -> str:
        doc = (cls.__doc__ or "").strip().splitlines()
        return doc[0] if doc else ""


class CameraStage(Stage[P]):
    kind = "camera"

    def estimate(self, frame: Frame, detections: Detections) -> np.ndarray:
        """2x3 warp mapping a pixel of the previous frame to `frame` (identity for the first)."""
        raise NotImplementedError


class MotionStage(Stage[P]):
    kind = "motion"
    uses_camera_motion: ClassVar[bool] = False
    distance_dof: ClassVar[int] = 4

    def init_state(self, boxes: np.ndarray, frame: Frame) -> TrackColumns:
        """Columns for new tracks started from `boxes` (K, 4)."""
        raise NotImplementedError

    def predict(self, state: TrackColumns, frame: Frame) -> None:
        """Advance every track to `frame`; `frame.camera_warp` is set when `uses_camera_motion`."""
        raise NotImplementedError

    def boxes(self, state: TrackColumns) -> np.ndarray:
        """(T, 4) current box estimate of every track."""
        raise NotImplementedError

    def distance(self, state: TrackColumns, candidates: Candidates, detections: Detections) -> np.ndarray | None:
        """(P,) motion distance of each candidate pair, or None if the model has none (IoU only)."""
        return None

    def update(self, state: TrackColumns, rows: np.ndarray, boxes: np.ndarray, frame: Frame) -> None:
        """Correct the matched tracks `rows` (M,) with their detections `boxes` (M, 4)."""
        raise NotImplementedError


@dataclass(frozen=True)
class RefinePolicy:
    """How the tracker acts on a refine stage's output (docs/paper.md, Algorithm 1)."""

    min_person_score: float  # a regressed track scored below this, matched by no detection, ends
    birth_iou: float  # an unmatched detection overlapping a kept refined box above this starts no track
    update_unmatched: bool  # a track no detection matched takes its refined box as its new position
    max_lost: int  # only confirmed tracks missed for at most this many frames are regressed
    # the trust rule (a refined box failing it is dropped: the track keeps its motion prediction, as
    # without refine) and the end rule; the defaults are the plain Tracktor reading
    trust_score: float = 0.5  # a refined box is used only if its person score is at least this
    # (the stage's param `trust_score` null: min_person_score)
    min_refine_iou: float = 0.0  # ... and it overlaps the predicted box by at least this IoU
    kill_frames: int = 1  # a track ends after this many consecutive regressions scored below min_person_score
    box_weight: float = 1.0  # a trusted track's box = predicted + box_weight * (refined - predicted)
    # Regress_and_Classify{D_t}: the unmatched detections are scored too, for the birth rule
    vouch_score: float | None = None  # scored at least this: starts a track whatever its detector score,
    vouch_max_iou: float = 0.3  # ... unless it overlaps a track's or a stronger detection's box by more
    vouch_max_cover: float = 1.0  # ... or has more than this share of its area inside one of them
    veto_score: float = 0.0  # scored below this: starts no track
    max_carry: int | None = None  # with update_unmatched: consecutive frames a track is carried without a detection
    carry_max_iou: float = 1.0  # ... and not when its refined box overlaps another track's matched detection more
    regress_detections: bool = False  # every detection is replaced by its refined box before association

    @property
    def classifies_births(self) -> bool:
        return self.vouch_score is not None or self.veto_score > 0.0


class RefineStage(Stage[P]):
    """Regress each track's predicted box onto the person in the new image and score it.

    Params carry the RefinePolicy fields (`min_person_score`, `birth_iou`, `update_unmatched`,
    `max_lost`, and optionally `trust_score`, `min_refine_iou`, `kill_frames`, `box_weight`,
    `vouch_score`, `vouch_max_iou`, `vouch_max_cover`, `veto_score`, `max_carry`, `carry_max_iou`,
    `regress_detections`); the tracker reads them through `policy()`. `refine` is called on the
    tracks' predicted boxes and, with `regress_detections` or a birth rule on, on the frame's
    detections."""

    kind = "refine"
    needs_images = True

    def refine(self, frame: Frame, track_boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(refined boxes (T, 4), person scores (T,) in [0, 1]) for the boxes `track_boxes` (T, 4): the
        tracks' predictions, or detections when the policy scores births."""
        raise NotImplementedError

    def policy(self) -> RefinePolicy:
        """The RefinePolicy fields the params carry, as plain numbers; a field they lack or leave null
        keeps RefinePolicy's default, except `trust_score`, whose null is `min_person_score`."""
        p = self.params
        values: dict[str, Any] = {}
        for f in fields(RefinePolicy):
            value = getattr(p, f.name, None)
            if value is not None:  # annotations are strings here: "float", "int | None", ...
                values[f.name] = _POLICY_CASTS[str(f.type).split(" | ")[0]](value)
        if values.get("trust_score") is None:
            values["trust_score"] = float(p.min_person_score)  # type: ignore[attr-defined]
        return RefinePolicy(**values)


_POLICY_CASTS: dict[str, Callable[[Any], Any]] = {"float": float, "int": int, "bool": bool}


class BlockingStage(Stage[P]):
    kind = "blocking"

    def candidates(self, track_boxes: np.ndarray, detections: Detections, frame: Frame) -> Candidates:
        raise NotImplementedError


class ReIDStage(Stage[P]):
    kind = "reid"
    needs_images = True

    def embed(self, frame: Frame, detections: Detections) -> Embeddings:
        raise NotImplementedError


class AppearanceStage(Stage[P]):
    kind = "appearance"

    def init_state(self, embeddings: Embeddings, det_idx: np.ndarray, detections: Detections,
                   frame: Frame) -> TrackColumns:
        """Columns for new tracks born from detections `det_idx` (K,)."""
        raise NotImplementedError

    def update(self, state: TrackColumns, rows: np.ndarray, embeddings: Embeddings, det_idx: np.ndarray,
               detections: Detections, frame: Frame) -> None:
        raise NotImplementedError

    def distance(self, state: TrackColumns, candidates: Candidates, embeddings: Embeddings,
                 detections: Detections, frame: Frame) -> np.ndarray:
        """(P,) appearance distance of each candidate pair."""
        raise NotImplementedError


class AssociationStage(Stage[P]):
    kind = "association"

    def associate(self, problem: AssociationInput) -> Matches:
        raise NotImplementedError

    def needs_appearance(self, problem: AssociationInput) -> np.ndarray | None:
        """(D,) bool: the detections whose appearance this frame's association needs (its motion
        gating leaves them ambiguous); None: all. `problem.appearance_distance` is None here. The
        tracker embeds only these (and new tracks' detections); `associate` then gets NaN appearance
        distances for the pairs of the others and must judge them by motion alone."""
        return None


class DetectorStage(Stage[P]):
    """Produces a frame's person detections. Not one of the tracker's per-frame kinds: a detector
    feeds a `Tracker` from outside (`mifkit track`), so a user's own model plugs in the same way.

    `detect` returns boxes x1, y1, x2, y2 in full-resolution pixels and the detector's raw scores
    (any scale: the pipeline's `detections.score_scale` maps them onto the thresholds)."""

    kind = "detector"

    def detect(self, frame: Frame) -> Detections:
        raise NotImplementedError


class LifecycleStage(Stage[P]):
    kind = "lifecycle"

    def spawn(self, detections: Detections, unmatched: np.ndarray, frame: Frame) -> np.ndarray:
        """Which unmatched detections (indices into the frame) start new tracks."""
        raise NotImplementedError

    def report(self, tracks: TrackView, frame: Frame) -> np.ndarray:
        """(T,) bool: tracks that write a result row for this frame."""
        raise NotImplementedError

    def keep(self, tracks: TrackView, frame: Frame) -> np.ndarray:
        """(T,) bool: tracks that survive into the next frame."""
        raise NotImplementedError

    def confirmed(self, tracks: TrackView, frame: Frame) -> np.ndarray:
        """(T,) bool: tracks whose rows the online output may show now (every one, by default)."""
        return np.ones(len(tracks), dtype=bool)

    def output_boxes(self) -> str:
        """'state' (the motion estimate after update) or 'detection' (the matched box)."""
        return "state"

    def finalize(self, rows: np.ndarray) -> np.ndarray:
        """Post-process the whole sequence's result rows (R, 7): frame, id, x1, y1, x2, y2, score."""
        return rows


KIND_BASES: dict[str, type[Stage[Any]]] = {
    "camera": CameraStage,
    "motion": MotionStage,
    "blocking": BlockingStage,
    "reid": ReIDStage,
    "appearance": AppearanceStage,
    "association": AssociationStage,
    "lifecycle": LifecycleStage,
    "refine": RefineStage,
    "detector": DetectorStage,
}
