"""Built-in detector stages: `file` (a detection file), `hog` (HOG people detector, no weights to
download) and `onnx` (a YOLOv8 / YOLOX style ONNX export run by onnxruntime on the CPU).

A detector is not one of the tracker's per-frame kinds: `mifkit track --detector NAME` builds one
and feeds its boxes (x1, y1, x2, y2, full-resolution pixels) and raw scores to the tracker.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from mifkit.errors import MifkitError
from mifkit.geometry import nms
from mifkit.io.detections import check_frames, read_detection_file
from mifkit.onnx_models import onnx_session
from mifkit.params import param
from mifkit.plugins import hookimpl
from mifkit.stages import Detections, DetectorStage, Frame, SequenceInfo

# --------------------------------------------------------------------------- file


@dataclass(frozen=True)
class FileDetectorParams:
    path: str = param("", "detection file: MOT det.txt, CSV with a header or JSON lines "
                          "(docs/track-your-own-video.md)")
    format: Literal["auto", "mot", "csv", "jsonl"] = param("auto", "file format; auto picks by extension, "
                                                                   "then by the first line")


class FileDetector(DetectorStage[FileDetectorParams]):
    """Detections read from a file (MOT det.txt, CSV, JSON lines), looked up by frame number."""

    name = "file"
    Params = FileDetectorParams

    def __init__(self, params: FileDetectorParams, sequence: SequenceInfo) -> None:
        super().__init__(params, sequence)
        if not params.path:
            raise MifkitError("expected the path of a detection file", key="detector.params.path")
        self.table = read_detection_file(params.path, format=params.format)
        check_frames(self.table, sequence.length, params.path)
        frames, bounds = self.table.frame_slices()
        self._rows = {int(f): (int(a), int(b)) for f, a, b in zip(frames.tolist(), bounds[:-1], bounds[1:])}

    def detect(self, frame: Frame) -> Detections:
        start, stop = self._rows.get(frame.index, (0, 0))
        return Detections(self.table.boxes[start:stop].copy(), self.table.scores[start:stop].copy())

    def stats(self) -> dict[str, float | int]:
        return {"file_detections": len(self.table)}


# --------------------------------------------------------------------------- onnx


@dataclass(frozen=True)
class OnnxParams:
    model: str = param("", "ONNX file of a YOLOv8- or YOLOX-style detector (docs/track-your-own-video.md)")
    layout: Literal["yolov8", "yolox"] = param(
        "yolov8", "output layout: yolov8 = (1, 4+C, N) cx, cy, w, h, class scores; yolox = (1, N, 5+C) cx, cy, "
                  "w, h, objectness, class scores")
    input_size: list[int] | None = param(None, "network input [height, width]; null = the model's own static "
                                               "size (required for a model with a dynamic input)")
    person_class: int = param(0, "index of the person class among the model's classes (0 for COCO)", ge=0)
    score_threshold: float = param(0.1, "drop boxes whose person score (yolox: objectness x class) is below "
                                         "this, before NMS", ge=0.0)
    nms_iou: float = param(0.65, "non-maximum suppression of person boxes overlapping a better one above this IoU",
                           gt=0.0, le=1.0)
    channels: Literal["auto", "rgb", "bgr"] = param("auto", "channel order the model expects; auto = rgb for "
                                                            "yolov8 (ultralytics), bgr for yolox")
    pixel_range: Literal["auto", "0-1", "0-255"] = param("auto", "input pixel range; auto = 0-1 for yolov8, "
                                                                 "0-255 for yolox")
    pad: Literal["auto", "center", "top-left"] = param("auto", "where the letterboxed image sits; auto = center "
                                                               "for yolov8, top-left for yolox")
    threads: int = param(0, "onnxruntime intra-op threads; 0 = onnxruntime's default", ge=0)




def letterbox(image: np.ndarray, size_hw: tuple[int, int], *, center: bool,
              pad_value: int = 114) -> tuple[np.ndarray, tuple[float, float], tuple[int, int]]:
    """Resize keeping the aspect ratio into a (height, width) canvas filled with `pad_value`.

    Returns the canvas, the per-axis scale (new / original size) and the (x, y) offset of the
    image in the canvas, which `unletterbox` inverts exactly."""
    h, w = image.shape[:2]
    out_h, out_w = size_hw
    ratio = min(out_h / h, out_w / w)
    new_w, new_h = max(1, int(round(w * ratio))), max(1, int(round(h * ratio)))
    resized = image if (new_w, new_h) == (w, h) else cv2.resize(image, (new_w, new_h), interpolation=cv2.INTER_LINEAR)
    off_x, off_y = ((out_w - new_w) // 2, (out_h - new_h) // 2) if center else (0, 0)
    canvas = np.full((out_h, out_w, 3), pad_value, dtype=np.uint8)
    canvas[off_y:off_y + new_h, off_x:off_x + new_w] = resized
    return canvas, (new_w / w, new_h / h), (off_x, off_y)


def unletterbox(boxes: np.ndarray, scale: tuple[float, float], offset: tuple[int, int],
                width: int, height: int) -> np.ndarray:
    """Boxes x1, y1, x2, y2 in canvas pixels back to the original image, clipped to it."""
    out = np.empty_like(boxes, dtype=np.float64)
    out[:, 0::2] = (boxes[:, 0::2] - offset[0]) / scale[0]
    out[:, 1::2] = (boxes[:, 1::2] - offset[1]) / scale[1]
    np.clip(out[:, 0::2], 0.0, float(width), out=out[:, 0::2])
    np.clip(out[:, 1::2], 0.0, float(height), out=out[:, 1::2])
    return out


def decode_output(output: np.ndarray, layout: str, person_class: int) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4) x1, y1, x2, y2 in network-input pixels and (N,) person scores of one image's output."""
    if layout == "yolov8":
        pred = output[0].T  # (N, 4 + C)
        scores = pred[:, 4 + person_class]
    else:
        pred = output[0]  # (N, 5 + C)
        scores = pred[:, 4] * pred[:, 5 + person_class]
    cx, cy, w, h = pred[:, 0], pred[:, 1], pred[:, 2], pred[:, 3]
    boxes = np.stack([cx - 0.5 * w, cy - 0.5 * h, cx + 0.5 * w, cy + 0.5 * h], axis=1)
    return boxes.astype(np.float64), scores.astype(np.float64)


def _layout_problem(shape: list, layout: str, person_class: int) -> str | None:
    """Why an output shape (ints, or None/str for dynamic axes) cannot be `layout`; None if it fits."""
    if len(shape) != 3:
        return f"expected 3 axes, got {len(shape)}"
    fixed = [d if isinstance(d, int) else None for d in shape]
    if fixed[0] not in (None, 1):
        return f"expected batch size 1, got {fixed[0]}"
    channels = fixed[1] if layout == "yolov8" else fixed[2]
    need = (4 if layout == "yolov8" else 5) + person_class + 1
    if channels is not None and channels < need:
        axis = "1" if layout == "yolov8" else "2"
        return (f"axis {axis} has {channels} values per box, but {layout} with person_class {person_class} needs "
                f"at least {need}")
    return None


def _shape_text(shape: list) -> str:
    return "(" + ", ".join(str(d) if isinstance(d, int) else "?" for d in shape) + ")"


class OnnxDetector(DetectorStage[OnnxParams]):
    """YOLOv8 / YOLOX style ONNX model on onnxruntime (CPU): letterbox, person class, NMS."""

    name = "onnx"
    Params = OnnxParams
    needs_images = True

    def __init__(self, params: OnnxParams, sequence: SequenceInfo) -> None:
        super().__init__(params, sequence)
        if not params.model:
            raise MifkitError("expected the path of an ONNX model", key="detector.params.model")
        self.model = Path(params.model)
        self.session = onnx_session(self.model, params.threads, kind="detector")
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        if len(inputs) != 1 or not outputs:
            raise MifkitError(f"expected one image input and at least one output, got {len(inputs)} input(s) and "
                              f"{len(outputs)} output(s)", file=self.model)
        self.input = inputs[0]
        in_shape = list(self.input.shape)
        in_fixed = [d if isinstance(d, int) else None for d in in_shape]
        if len(in_shape) != 4 or in_fixed[0] not in (None, 1) or in_fixed[1] not in (None, 3):
            raise MifkitError(f"input '{self.input.name}' has shape {_shape_text(in_shape)}; expected (1, 3, height, "
                              f"width) for layout {params.layout}", file=self.model)
        static = (in_fixed[2], in_fixed[3]) if None not in in_fixed[2:] else None
        if params.input_size is not None:
            if len(params.input_size) != 2 or min(params.input_size) < 1:
                raise MifkitError(f"expected [height, width] of positive integers, got {params.input_size}",
                                  key="detector.params.input_size")
            size = (int(params.input_size[0]), int(params.input_size[1]))
            if static is not None and size != static:
                raise MifkitError(f"input_size [{size[0]}, {size[1]}] does not fit the model's input "
                                  f"{_shape_text(in_shape)}", file=self.model, key="detector.params.input_size")
        elif static is not None:
            size = (int(static[0]), int(static[1]))  # type: ignore[arg-type]  # no None: checked above
        else:
            raise MifkitError(f"the model's input {_shape_text(in_shape)} has a dynamic size: set "
                              "detector.params.input_size to [height, width] (e.g. [640, 640])", file=self.model)
        self.size = size
        problem = _layout_problem(list(outputs[0].shape), params.layout, params.person_class)
        if problem:
            raise MifkitError(f"output '{outputs[0].name}' has shape {_shape_text(list(outputs[0].shape))}, which is "
                              f"not layout {params.layout} ({problem})", file=self.model)
        self.output_name = outputs[0].name
        self.float16 = "float16" in str(self.input.type)
        yolox = params.layout == "yolox"
        self.rgb = params.channels == "rgb" or (params.channels == "auto" and not yolox)
        self.unit_range = params.pixel_range == "0-1" or (params.pixel_range == "auto" and not yolox)
        self.center = params.pad == "center" or (params.pad == "auto" and not yolox)
        self.calls = 0

    def detect(self, frame: Frame) -> Detections:
        image = frame.image()
        canvas, scale, offset = letterbox(image, self.size, center=self.center)
        if self.rgb:
            canvas = canvas[:, :, ::-1]
        blob = np.ascontiguousarray(canvas.transpose(2, 0, 1)[None], dtype=np.float32)
        if self.unit_range:
            blob *= np.float32(1.0 / 255.0)
        if self.float16:
            blob = blob.astype(np.float16)
        output = np.asarray(self.session.run([self.output_name], {self.input.name: blob})[0])
        problem = _layout_problem(list(output.shape), self.params.layout, self.params.person_class)
        if problem:
            raise MifkitError(f"output has shape {_shape_text(list(output.shape))} at run time, which is not layout "
                              f"{self.params.layout} ({problem})", file=self.model)
        self.calls += 1
        boxes, scores = decode_output(output, self.params.layout, self.params.person_class)
        keep = np.isfinite(scores) & (scores >= self.params.score_threshold) & np.isfinite(boxes).all(axis=1)
        keep &= (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
        boxes, scores = boxes[keep], scores[keep]
        kept = nms(boxes, scores, self.params.nms_iou)
        height, width = image.shape[:2]
        return Detections(unletterbox(boxes[kept], scale, offset, width, height), scores[kept].copy())

    def stats(self) -> dict[str, float | int]:
        return {"onnx_calls": self.calls}


@hookimpl
def register_stages():
    from mifkit_plugins.hog import HogDetector

    return [FileDetector, HogDetector, OnnxDetector]
