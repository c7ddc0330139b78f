"""The `onnx` detector stage end to end on models exported at test time.

The exported net finds the bright rectangle of its input (a mask reduced along rows and columns)
and emits a fixed set of candidates around it: the true person box, a near duplicate that NMS must
suppress, a confident box of another class and a person box below the score threshold. So the
test checks the real loading code: letterbox, decoding of both layouts, person filtering, NMS and
the back-projection to the original image.
"""

from __future__ import annotations

import sys
import warnings

import numpy as np
import pytest

from mifkit.errors import MifkitError
from mifkit.stages import Frame, SequenceInfo

torch = pytest.importorskip("torch")
pytest.importorskip("onnxruntime")
pytest.importorskip("onnx")

from mifkit_plugins.detector import OnnxDetector, OnnxParams, letterbox, unletterbox  # noqa: E402

TRUE_BOX = (100.0, 60.0, 180.0, 240.0)  # x1, y1, x2, y2 in the 400 x 300 test image


class BrightBox(torch.nn.Module):
    """Candidates around the box of pixels brighter than `threshold` (mean over channels)."""

    def __init__(self, layout: str, threshold: float, n_values: int | None = None) -> None:
        super().__init__()
        self.layout, self.threshold, self.n_values = layout, threshold, n_values

    def forward(self, x):
        mask = (x.mean(1)[0] > self.threshold).to(x.dtype)  # (H, W)
        cols, rows = mask.amax(0), mask.amax(1)
        xs = torch.arange(mask.shape[1], dtype=x.dtype)
        ys = torch.arange(mask.shape[0], dtype=x.dtype)
        big = torch.full_like(xs, 1e6)
        x1 = torch.where(cols > 0, xs, big).min()
        x2 = torch.where(cols > 0, xs + 1, -big).max()
        y1 = torch.where(rows > 0, ys, torch.full_like(ys, 1e6)).min()
        y2 = torch.where(rows > 0, ys + 1, torch.full_like(ys, -1e6)).max()
        cx, cy, w, h = (x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1
        one, zero = torch.ones_like(cx), torch.zeros_like(cx)
        geo = [torch.stack([cx, cy, w, h]),  # the person
               torch.stack([cx + 2, cy + 1, w, h]),  # near duplicate: IoU > 0.9, lower score
               torch.stack([cx + 3 * w, cy, w, h]),  # another class, confident
               torch.stack([cx - 0.3 * w, cy, w * 0.5, h * 0.5])]  # a person below the score threshold
        if self.layout == "yolov8":  # class scores: person, other, other
            cls = [torch.stack([0.9 * one, zero, zero]), torch.stack([0.8 * one, zero, zero]),
                   torch.stack([0.02 * one, 0.95 * one, zero]), torch.stack([0.05 * one, zero, zero])]
            rows_ = [torch.cat([g, c]) for g, c in zip(geo, cls)]
            out = torch.stack(rows_).T[None]  # (1, 4 + C, N)
        else:  # objectness, then class scores; the person score is their product
            cls = [torch.stack([0.9 * one, one, zero, zero]), torch.stack([one, 0.8 * one, zero, zero]),
                   torch.stack([one, 0.01 * one, 0.95 * one, zero]), torch.stack([0.5 * one, 0.1 * one, zero, zero])]
            rows_ = [torch.cat([g, c]) for g, c in zip(geo, cls)]
            out = torch.stack(rows_)[None]  # (1, N, 5 + C)
        if self.n_values is not None:  # a deliberately wrong head for the shape checks
            out = out[:, : self.n_values] if self.layout == "yolov8" else out[:, :, : self.n_values]
        return out


def export(model, path, size_hw=(640, 640), dynamic=False):
    kwargs = {}
    if dynamic:
        kwargs["dynamic_axes"] = {"images": {2: "height", 3: "width"}}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(model, torch.zeros(1, 3, *size_hw), str(path), dynamo=False, input_names=["images"],
                          output_names=["output"], opset_version=17, **kwargs)
    return path


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    root = tmp_path_factory.mktemp("onnx")
    return {
        "yolov8": export(BrightBox("yolov8", 0.5), root / "yolov8.onnx"),
        "yolox": export(BrightBox("yolox", 127.5), root / "yolox.onnx"),
        "dynamic": export(BrightBox("yolov8", 0.5), root / "dynamic.onnx", (320, 416), dynamic=True),
        "short": export(BrightBox("yolov8", 0.5, n_values=3), root / "short.onnx"),
    }


def bright_image():
    image = np.zeros((300, 400, 3), dtype=np.uint8)
    x1, y1, x2, y2 = (int(v) for v in TRUE_BOX)
    image[y1:y2, x1:x2] = 255
    return image


def frame_of(image, index=1):
    seq = SequenceInfo("clip", 25.0, 10, image.shape[1], image.shape[0])
    return Frame(index, seq, lambda i: image)


def detector(model, **params):
    image = bright_image()
    return OnnxDetector(OnnxParams(model=str(model), **params), frame_of(image).sequence), image


@pytest.mark.parametrize("layout", ["yolov8", "yolox"])
def test_decodes_filters_persons_suppresses_duplicates_and_projects_back(models, layout):
    det, image = detector(models[layout], layout=layout)
    out = det.detect(frame_of(image))
    assert out.boxes.shape == (1, 4) and out.boxes.dtype == np.float64
    np.testing.assert_allclose(out.boxes[0], TRUE_BOX, atol=1.0)
    np.testing.assert_allclose(out.scores, [0.9], rtol=1e-6)
    # without NMS the near duplicate survives; a low threshold lets the weak person box through
    loose = OnnxDetector(OnnxParams(model=str(models[layout]), layout=layout, nms_iou=1.0, score_threshold=0.03),
                         det.sequence).detect(frame_of(image))
    np.testing.assert_allclose(np.sort(loose.scores)[::-1], [0.9, 0.8, 0.05], rtol=1e-6)
    assert det.stats() == {"onnx_calls": 1}


def test_dynamic_model_needs_input_size_and_letterboxes_into_a_non_square_input(models):
    with pytest.raises(MifkitError, match=r"dynamic size: set detector\.params\.input_size"):
        detector(models["dynamic"])
    for size in ([320, 416], [480, 352], [640, 640]):
        det, image = detector(models["dynamic"], input_size=size)
        out = det.detect(frame_of(image))
        np.testing.assert_allclose(out.boxes, [TRUE_BOX], atol=1.0)


def test_letterbox_round_trip_is_exact():
    image = np.zeros((300, 400, 3), dtype=np.uint8)
    for center in (True, False):
        canvas, scale, offset = letterbox(image, (640, 640), center=center)
        assert canvas.shape == (640, 640, 3)
        assert scale == (1.6, 1.6) and offset == ((0, 80) if center else (0, 0))
        pad_rows = canvas[:80] if center else canvas[480:]
        assert (pad_rows == 114).all() and (canvas[offset[1]:offset[1] + 480] == 0).all()
        boxes = np.array([[10.0, 20.0, 50.0, 290.0], [0.0, 0.0, 400.0, 300.0]])
        forward = np.column_stack([boxes[:, 0] * scale[0] + offset[0], boxes[:, 1] * scale[1] + offset[1],
                                   boxes[:, 2] * scale[0] + offset[0], boxes[:, 3] * scale[1] + offset[1]])
        np.testing.assert_allclose(unletterbox(forward, scale, offset, 400, 300), boxes, atol=1e-9)
    # out-of-image boxes are clipped to it
    clipped = unletterbox(np.array([[-50.0, -5.0, 900.0, 700.0]]), (1.6, 1.6), (0, 80), 400, 300)
    np.testing.assert_allclose(clipped, [[0.0, 0.0, 400.0, 300.0]])


def test_shapes_that_do_not_fit_the_layout_name_the_model_and_the_shapes(models):
    with pytest.raises(MifkitError) as err:
        detector(models["short"])
    text = str(err.value)
    assert text.startswith(str(models["short"])) and "(1, 3, 4)" in text and "yolov8" in text
    with pytest.raises(MifkitError, match=r"yolov8\.onnx: output 'output' has shape \(1, 7, 4\), which is not "
                                          r"layout yolox"):
        detector(models["yolov8"], layout="yolox")
    with pytest.raises(MifkitError, match=r"needs at least 105"):
        detector(models["yolov8"], person_class=100)
    with pytest.raises(MifkitError, match=r"input_size \[320, 320\] does not fit the model's input \(1, 3, 640, 640\)"):
        detector(models["yolov8"], input_size=[320, 320])


def test_missing_model_unloadable_model_and_missing_onnxruntime(models, tmp_path, monkeypatch):
    seq = SequenceInfo("clip", 25.0, 10, 400, 300)
    with pytest.raises(MifkitError, match="ONNX model not found"):
        OnnxDetector(OnnxParams(model=str(tmp_path / "none.onnx")), seq)
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a model")
    with pytest.raises(MifkitError, match=r"junk\.onnx: not a loadable ONNX model"):
        OnnxDetector(OnnxParams(model=str(junk)), seq)
    with pytest.raises(MifkitError, match="expected the path of an ONNX model"):
        OnnxDetector(OnnxParams(), seq)
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # import fails as if it were not installed
    with pytest.raises(MifkitError) as err:
        OnnxDetector(OnnxParams(model=str(models["yolov8"])), seq)
    assert "pip install onnxruntime" in str(err.value) and "\n" not in str(err.value)
