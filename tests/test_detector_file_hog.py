"""The `file` and `hog` detector stages, and their registration through the entry points."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from helpers import ROOT
from mifkit.errors import MifkitError
from mifkit.io.mot import read_detections
from mifkit.params import build_params
from mifkit.plugins import build_registry
from mifkit.stages import DetectorStage, Frame, SequenceInfo
from mifkit_plugins.hog import HogDetector, HogParams, block_descriptors, window_scores

TUD = ROOT / "examples" / "data" / "TUD-Campus"
SEQ = SequenceInfo("TUD-Campus", 25.0, 71, 640, 480)


def frame(i):
    image = cv2.imread(str(TUD / "img1" / f"{i:06d}.jpg"))
    return Frame(i, SEQ, lambda _: image)


def test_detector_stages_are_registered_through_the_entry_point(monkeypatch):
    monkeypatch.setenv("MIFKIT_PLUGINS", "mifkit")
    registry = build_registry()
    assert registry.names("detector") == ["file", "hog", "onnx"]
    for name in ("file", "hog", "onnx"):
        entry = registry.get("detector", name)
        assert issubclass(entry.cls, DetectorStage) and entry.provider.plugin == "builtin_detector"


def test_file_detector_returns_each_frames_rows():
    cls = build_registry().get("detector", "file").cls
    det = cls(build_params(cls.Params, {"path": str(TUD / "det" / "det.txt")}, prefix="detector.params"), SEQ)
    ref = read_detections(TUD / "det" / "det.txt")
    for i in (1, 35, 71):
        out = det.detect(Frame(i, SEQ, None))  # needs no image
        assert np.array_equal(out.boxes, ref.boxes[ref.frames == i]) and np.array_equal(out.scores,
                                                                                        ref.scores[ref.frames == i])
    empty = det.detect(Frame(500, SEQ, None))
    assert empty.boxes.shape == (0, 4) and empty.scores.shape == (0,)
    with pytest.raises(MifkitError, match=r"det\.txt:\d+: detection for frame 41, but the source has only 40 frames"):
        cls(cls.Params(path=str(TUD / "det" / "det.txt")), SequenceInfo("clip", 25.0, 40, 640, 480))
    with pytest.raises(MifkitError, match="detector.params.path: expected the path of a detection file"):
        cls(cls.Params(), SEQ)


# Raw window scores of OpenCV's cv2.HOGDescriptor (opencv-contrib-python-headless 5.1.0.95, default
# people detector, hog.detect(img, hitThreshold=-100, winStride=(8, 8), padding=(0, 0))) on frame 1,
# recorded once: (x, y) of the window -> SVM score.
OPENCV_SCORES = {(0, 0): -4.978049725526944, (496, 48): -5.95440519717522, (320, 160): -3.694887009682134,
                 (264, 272): 1.1125157102942467, (112, 312): -6.777115850942209, (56, 328): -1.0457470349501818}
# cv2.HOGDescriptor.compute on frame 1 [100:228, 200:264]: descriptor values at indices 0, 1, 2, 1000, 3779
OPENCV_DESCRIPTOR = {0: 0.00136331, 1: 0.00345863, 2: 0.00704516, 1000: 0.36739218, 3779: 0.09927163}


def test_hog_descriptor_and_scores_match_opencv():
    image = frame(1).image()
    blocks = block_descriptors(image[100:228, 200:264].copy())  # (15, 7, 36): OpenCV orders blocks x-major
    flat = blocks.transpose(1, 0, 2).ravel()
    assert flat.shape == (3780,)
    for i, value in OPENCV_DESCRIPTOR.items():
        assert flat[i] == pytest.approx(value, abs=2e-6)
    scores = window_scores(image)
    assert scores.shape == ((480 - 128) // 8 + 1, (640 - 64) // 8 + 1)
    for (x, y), value in OPENCV_SCORES.items():
        assert scores[y // 8, x // 8] == pytest.approx(value, abs=1e-4)


def test_hog_finds_the_people_opencv_finds():
    out = HogDetector(HogParams(box="window"), SEQ).detect(frame(1))
    # cv2.HOGDescriptor.detectMultiScale (same settings, groupThreshold 2) on frame 1, as x1, y1, x2, y2
    opencv = np.array([[263, 267, 332, 404], [178, 187, 271, 373], [21, 127, 191, 467]], dtype=float)
    for box in opencv:
        assert np.abs(out.boxes - box).max(axis=1).min() <= 4.0, out.boxes
    assert len(out) <= 5 and out.scores.dtype == np.float64 and out.scores.max() == pytest.approx(1.112, abs=0.01)
    # the default: each window inset by the training margin, 16 px of 64 x 128 on every side
    person = HogDetector(HogParams(), SEQ).detect(frame(1))
    np.testing.assert_array_equal(person.scores, out.scores)
    w, h = out.boxes[:, 2] - out.boxes[:, 0], out.boxes[:, 3] - out.boxes[:, 1]
    inset = np.column_stack([w / 4, h / 8, -w / 4, -h / 8])
    unclipped = (out.boxes[:, 0] > 0) & (out.boxes[:, 1] > 0) & (out.boxes[:, 2] < 640) & (out.boxes[:, 3] < 480)
    assert unclipped.any()
    np.testing.assert_allclose(person.boxes[unclipped], (out.boxes + inset)[unclipped])
    ratio = (person.boxes[:, 2] - person.boxes[:, 0]) / (person.boxes[:, 3] - person.boxes[:, 1])
    assert np.allclose(ratio[unclipped], 1 / 3, atol=2e-3)  # 32 x 96 (per-axis resize rounding aside), not 1 / 2
    fast = HogDetector(HogParams(downscale=1.5, scale=1.1), SEQ)
    small = fast.detect(frame(2))
    assert len(small) >= 1 and fast.stats()["hog_windows"] > 0
    assert (small.boxes[:, 2] > small.boxes[:, 0]).all() and (small.boxes[:, 2] <= 640).all()
    assert (small.boxes[:, 3] <= 480).all() and (small.boxes >= 0).all()


def test_hog_parameter_errors():
    with pytest.raises(MifkitError, match="detector.params.win_stride: expected a multiple of 8, got 12"):
        HogDetector(HogParams(win_stride=12), SEQ)
    with pytest.raises(MifkitError, match="downscale or upscale, not both"):
        HogDetector(HogParams(downscale=2.0, upscale=2.0), SEQ)
