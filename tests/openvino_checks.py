"""The OpenVINO ReID backend's checks, run in a process of their own by
tests/test_reid_onnx.py::test_the_openvino_backend_in_a_process_of_its_own (not collected by pytest).

Features bit-identical across batch sizes, padding, share splits and thread counts; the stage's
features within 1e-5 of torch's and of onnxruntime's; a forked child compiles again and computes
the same bits."""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "tests"), str(ROOT / "plugins"), str(ROOT)]

from helpers import embed_in_forked_child, reid_frame_and_boxes, small_mifnet_checkpoint  # noqa: E402

from mifkit.reid.extract import ReidExtractor  # noqa: E402


def cosine(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a * b).sum(axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))


def main() -> None:
    frame, boxes = reid_frame_and_boxes()
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = small_mifnet_checkpoint(Path(tmp) / "small.pt", seed=1)
        many = np.vstack([boxes] * 5)  # 30 boxes: more than one batch of 26
        a = ReidExtractor("mifnet", ckpt, batch_size=26, backend="openvino", ort_threads=1)
        fa, va = a.embed(frame, many)
        for other in (ReidExtractor("mifnet", ckpt, batch_size=1, backend="openvino", ort_threads=2),
                      ReidExtractor("mifnet", ckpt, batch_size=26, pad_last=True, backend="openvino", ort_threads=1),
                      ReidExtractor("mifnet", ckpt, batch_size=26, backend="openvino", ort_threads=3)):
            fo, vo = other.embed(frame, many)
            assert np.array_equal(fa, fo) and np.array_equal(va, vo), "features depend on the batch or share"
        one, _ = a.embed(frame, many[3:4])
        assert np.array_equal(one[0], fa[3]), "a crop alone differs from the same crop in a batch"
        by_torch, _ = ReidExtractor("mifnet", ckpt).embed(frame, boxes)
        assert cosine(by_torch, a.embed(frame, boxes)[0]).min() > 1 - 1e-5, "far from torch"

    by_ort = ReidExtractor("osnet", backend="onnxruntime", ort_threads=1)
    by_ov = ReidExtractor("osnet", backend="openvino", ort_threads=2)
    assert by_ov.graph_digest == by_ort.graph_digest, "not the same shipped graph"
    f_ort, _ = by_ort.embed(frame, boxes)
    parent, _ = by_ov.embed(frame, boxes)
    assert cosine(f_ort, parent).min() > 1 - 1e-5 and np.abs(f_ort - parent).max() < 1e-4, "far from onnxruntime"

    # the child: the parent's threads are gone, so the graph is compiled again
    status, answer = embed_in_forked_child(by_ov, frame, boxes, parent)
    assert status == 0 and answer == b"ok", f"forked child: status {status}, {answer!r}"
    print("openvino checks passed")


if __name__ == "__main__":
    main()
