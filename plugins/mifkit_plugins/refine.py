"""Built-in refine stages: Algorithm 1's Regress_and_Classify{D_t, T_k}.

`none` (the default): no regression, today's tracker. `head`: the small CNN of `mifkit.refine`
trained here (`mifkit refine train`), checkpoint `mifkit/weights/refine_head.pt` unless `weights`
says otherwise. `onnx`: a user's own two-stage detector exported to ONNX with a proposal input
(image + boxes in, refined boxes + person scores out; docs/stages.md gives the contract).

The policy parameters (`min_person_score`, `birth_iou`, `update_unmatched`, `max_lost`, the trust
rule `trust_score` and `min_refine_iou`, the end rule `kill_frames`, `box_weight`, and the birth
rule `vouch_score`, `vouch_max_iou`, `vouch_max_cover` and `veto_score`, `max_carry` and
`carry_max_iou`, and `regress_detections`) are read by the tracker, not the stage: what to do
with a low score or a refined box is the frame loop's business (mifkit/tracker.py, docs/paper.md).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from mifkit.errors import MifkitError
from mifkit.onnx_models import onnx_session
from mifkit.params import NoParams, param
from mifkit.plugins import hookimpl
from mifkit.stages import Frame, RefineStage, SequenceInfo


class NoRefine(RefineStage[NoParams]):
    """No regression: tracks keep their motion prediction (the detection-only tracker)."""

    name = "none"
    active = False
    needs_images = False

    def refine(self, frame: Frame, track_boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise RuntimeError("the 'none' refine stage refines nothing")


@dataclass(frozen=True)
class RefinePolicyParams:
    min_person_score: float = param(0.5, "a regressed track whose person score falls below this ends, unless a "
                                         "detection matches it in the same frame (Tracktor's classification; "
                                         "0.5 is its sigma_active)",
                                    ge=0.0, le=1.0)
    birth_iou: float = param(0.5, "NMS([B_t, D_t]): an unmatched detection overlapping a kept refined track box "
                                  "above this IoU starts no new track", ge=0.0, le=1.0)
    update_unmatched: bool = param(True, "a track no detection matched takes its refined box as a measurement "
                                         "of the motion model and is reported there (Tracktor: the regressed box "
                                         "is the new position); false: refined boxes only steer association")
    max_lost: int = param(0, "regress only confirmed tracks missed for at most this many frames before this one "
                             "(0: tracked in the previous frame, by a detection or by regression)", ge=0)
    trust_score: float | None = param(None, "a refined box replaces the motion prediction only if its person score "
                                            "is at least this (else the track keeps its prediction, as without "
                                            "refine, and suppresses no birth); null = min_person_score",
                                      ge=0.0, le=1.0)
    min_refine_iou: float = param(0.0, "... and only if it overlaps the predicted box by at least this IoU (a "
                                       "large regression delta is more often a jump onto another person)",
                                  ge=0.0, le=1.0)
    kill_frames: int = param(1, "a track ends after this many consecutive regressions scored below "
                                "min_person_score, the last one matched by no detection (1: Tracktor's rule)", ge=1)
    box_weight: float = param(1.0, "a trusted track's box moves this fraction of the way from its prediction to "
                                   "the refined box (1: all the way, Tracktor; less for a head whose boxes are loose)",
                              ge=0.0, le=1.0)
    max_carry: int | None = param(None, "with update_unmatched: a track is carried on its refined box for at most "
                                        "this many consecutive frames without a detection, then keeps its motion "
                                        "prediction and ages (null: for as long as its box is trusted, Tracktor)",
                                  ge=1)
    carry_max_iou: float = param(1.0, "... and not while its refined box overlaps a detection matched to another "
                                      "track by more than this IoU (its person is probably hidden behind that one, "
                                      "or the box slid onto it); 1: no such test", ge=0.0, le=1.0)
    regress_detections: bool = param(False, "Regress_and_Classify{D_t}: every detection is replaced by the "
                                            "stage's refined box before association, as Tracktor treats public "
                                            "detections (false: the detector's boxes as given)")
    vouch_score: float | None = param(None, "Regress_and_Classify{D_t}: an unmatched detection the stage scores at "
                                            "least this starts a track whatever its detector score (it counts as a "
                                            "score-1 detection for the lifecycle's birth rule); null: the detector's "
                                            "score alone decides", ge=0.0, le=1.0)
    vouch_max_iou: float = param(0.3, "... unless it overlaps a track's box (predicted or refined) or a "
                                      "higher-scored detection of the frame by more than this IoU: the "
                                      "detector's weak second box on a person is not a new person; 1: no such "
                                      "test", ge=0.0, le=1.0)
    vouch_max_cover: float = param(1.0, "... or has more than this share of its area inside one of those boxes: "
                                        "a part of a person (legs, a bag, a cup in a hand) is not a new person; "
                                        "1: no such test", ge=0.0, le=1.0)
    veto_score: float = param(0.0, "an unmatched detection the stage scores below this starts no track (Tracktor's "
                                   "births from the classifier's score, sigma_detection 0.5); 0: no veto",
                              ge=0.0, le=1.0)


@dataclass(frozen=True)
class HeadParams(RefinePolicyParams):
    weights: str | None = param(None, "refine head checkpoint; null = mifkit/weights/refine_head.pt")
    batch_size: int = param(26, "crops per forward pass", ge=1)
    num_threads: int | None = param(None, "torch CPU threads (process-wide); null = leave torch's setting", ge=1)
    device: Literal["cpu", "cuda"] = param("cpu", "where the head runs")


_CACHE: dict[tuple, Any] = {}
_LOCK = threading.Lock()


def get_head_runner(weights: str | None, device: str, batch_size: int):
    """The process-wide HeadRunner for these settings (the checkpoint is read once per process)."""
    resolved = str(Path(weights).expanduser().resolve()) if weights is not None else None
    key = (resolved, device, int(batch_size))
    with _LOCK:
        runner = _CACHE.get(key)
        if runner is None:
            from mifkit.refine.checkpoint import load_head
            from mifkit.refine.head import HeadRunner

            if device == "cuda":
                import torch

                if not torch.cuda.is_available():
                    raise MifkitError("CUDA requested but not available", key="refine.params.device")
            model, _ = load_head(resolved)
            runner = _CACHE[key] = HeadRunner(model, device=device, batch_size=batch_size)
    return runner


class HeadRefine(RefineStage[HeadParams]):
    """The box-regression + person head trained by `mifkit refine train` (context crop -> deltas + score)."""

    name = "head"
    Params = HeadParams

    def __init__(self, params: HeadParams, sequence: SequenceInfo) -> None:
        super().__init__(params, sequence)
        if params.num_threads is not None:
            import torch

            torch.set_num_threads(int(params.num_threads))
        self.runner = get_head_runner(params.weights, params.device, params.batch_size)
        self.regressed = 0

    def refine(self, frame: Frame, track_boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.regressed += len(track_boxes)
        return self.runner.refine(frame.image(), track_boxes)

    def stats(self) -> dict[str, float | int]:
        return {"regressed": self.regressed}  # boxes run through the head: tracks' and, for births, detections'


@dataclass(frozen=True)
class OnnxRefineParams(RefinePolicyParams):
    model: str = param("", "ONNX file with inputs image (1, 3, H, W) float32 and boxes (N, 4) float32 x1, y1, x2, "
                           "y2 in the image's pixels, outputs refined boxes (N, 4) and person scores (N,) or (N, 1)")
    input_size: list[int] | None = param(None, "resize the frame to [height, width] before the model (boxes are "
                                               "scaled alike and back); null = the frame as it is")
    channels: Literal["rgb", "bgr"] = param("rgb", "channel order the model expects")
    scale: float = param(1.0 / 255.0, "pixel values are multiplied by this (1/255: 0..1)", gt=0.0)
    threads: int = param(1, "onnxruntime intra-op threads; 0 = onnxruntime's default", ge=0)




class OnnxRefine(RefineStage[OnnxRefineParams]):
    """A user's two-stage detector in ONNX, run on the tracks' boxes as proposals (Tracktor's way), and on
    the unmatched detections when a birth rule is on."""

    name = "onnx"
    Params = OnnxRefineParams

    @classmethod
    def check(cls, params: OnnxRefineParams) -> None:
        if not params.model:
            raise MifkitError("expected the path of an ONNX model", key="model")
        if params.input_size is not None and (len(params.input_size) != 2 or min(params.input_size) < 1):
            raise MifkitError(f"expected [height, width], got {params.input_size}", key="input_size")

    def __init__(self, params: OnnxRefineParams, sequence: SequenceInfo) -> None:
        super().__init__(params, sequence)
        self.path = Path(params.model)
        self.session = onnx_session(self.path, params.threads, kind="refine")
        inputs = self.session.get_inputs()
        if len(inputs) != 2 or len(self.session.get_outputs()) != 2:
            raise MifkitError(f"ONNX refine model {self.path.name}: expected 2 inputs (image, boxes) and 2 outputs "
                              f"(boxes, scores), got {len(inputs)} and {len(self.session.get_outputs())}",
                              file=self.path)
        self.image_name, self.boxes_name = inputs[0].name, inputs[1].name

    def refine(self, frame: Frame, track_boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = self.params
        image = frame.image()
        h, w = image.shape[:2]
        sx = sy = 1.0
        if p.input_size is not None:
            nh, nw = int(p.input_size[0]), int(p.input_size[1])
            image = cv2.resize(image, (nw, nh), interpolation=cv2.INTER_LINEAR)
            sx, sy = nw / w, nh / h
        if p.channels == "rgb":
            image = image[:, :, ::-1]
        blob = (np.ascontiguousarray(image.transpose(2, 0, 1))[None].astype(np.float32) * np.float32(p.scale))
        scale = np.array([sx, sy, sx, sy])
        boxes_in = (np.asarray(track_boxes, dtype=np.float64) * scale).astype(np.float32)
        try:
            out_boxes, out_scores = self.session.run(None, {self.image_name: blob, self.boxes_name: boxes_in})
        except Exception as err:  # a model whose graph fails on these shapes
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise MifkitError(f"ONNX refine model {self.path.name} failed on {len(boxes_in)} boxes: {first[:200]}",
                              file=self.path) from None
        n = len(boxes_in)
        out_boxes, out_scores = np.asarray(out_boxes), np.asarray(out_scores)
        if out_scores.shape == (n, 1):
            out_scores = out_scores[:, 0]
        if out_boxes.shape != (n, 4) or out_scores.shape != (n,):
            raise MifkitError(f"ONNX refine model {self.path.name}: for {n} input boxes expected outputs of shape "
                              f"({n}, 4) and ({n},), got {tuple(out_boxes.shape)} and {tuple(out_scores.shape)}",
                              file=self.path)
        refined = out_boxes.astype(np.float64) / scale
        scores = out_scores.astype(np.float64)
        if not (np.isfinite(refined).all() and np.isfinite(scores).all()):
            raise MifkitError(f"ONNX refine model {self.path.name}: NaN or infinite output", file=self.path)
        return refined, np.clip(scores, 0.0, 1.0)


@hookimpl
def register_stages():
    return [NoRefine, HeadRefine, OnnxRefine]
