"""The onnxruntime backend of the ReID extractor: the same model exported in memory, the same features as
torch to float precision, and features that depend neither on the batch nor on the thread count."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from mifkit.config import resolve_pipeline
from mifkit.errors import MifkitError
from tests.helpers import embed_in_forked_child, reid_frame_and_boxes, small_mifnet_checkpoint
from mifkit.plugins import build_registry
from mifkit.reid.data import to_model_input
from mifkit.reid.extract import ReidExtractor, to_model_array
from mifkit_plugins.reid import OSNetReID, ReIDParams

pytest.importorskip("onnxruntime")
pytestmark = pytest.mark.usefixtures("torch_one_thread")

DATA = Path(__file__).parent / "data" / "reid"
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def small_ckpt(tmp_path_factory):
    return small_mifnet_checkpoint(tmp_path_factory.mktemp("ck") / "small.pt", seed=1)


frame_and_boxes = reid_frame_and_boxes


def _cosine(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a * b).sum(axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))


def test_model_array_is_the_torch_input_bit_for_bit():
    crops = np.random.default_rng(0).integers(0, 256, size=(3, 16, 8, 3), dtype=np.uint8)
    assert np.array_equal(to_model_array(crops), to_model_input(crops).numpy())


def test_mifnet_features_and_visibility_match_torch(small_ckpt):
    frame, boxes = frame_and_boxes()
    boxes = np.vstack([boxes, [[-30.0, -20.0, 40.0, 100.0], [5000.0, 0.0, 5100.0, 90.0]]])  # clipped, degenerate
    ref = ReidExtractor("mifnet", small_ckpt)
    ort = ReidExtractor("mifnet", small_ckpt, backend="onnxruntime", ort_threads=1)
    assert ort.session is not None and ref.session is None
    f_ref, v_ref = ref.embed(frame, boxes)
    f_ort, v_ort = ort.embed(frame, boxes)
    valid = ort.last_valid
    assert valid.tolist() == ref.last_valid.tolist() and not valid[-1]
    assert f_ort.dtype == np.float32 and v_ort is not None and v_ort.dtype == np.float32
    assert _cosine(f_ref[valid], f_ort[valid]).min() > 1 - 1e-5
    np.testing.assert_allclose(np.linalg.norm(f_ort[valid], axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(v_ort, v_ref, atol=1e-5)
    assert np.all(f_ort[~valid] == 0) and np.all(v_ort[~valid] == 0)


def _backend(name: str) -> str:
    if name == "openvino":
        pytest.importorskip("openvino")
    return name


@pytest.mark.parametrize("backend", ["onnxruntime", "openvino"])
def test_features_do_not_depend_on_batch_size_padding_or_threads(small_ckpt, backend):
    frame, boxes = frame_and_boxes()
    boxes = np.vstack([boxes] * 5)  # 30 boxes: more than one batch of 26
    backend = _backend(backend)
    a = ReidExtractor("mifnet", small_ckpt, batch_size=26, backend=backend, ort_threads=1)
    b = ReidExtractor("mifnet", small_ckpt, batch_size=1, backend=backend, ort_threads=2)
    c = ReidExtractor("mifnet", small_ckpt, batch_size=26, pad_last=True, backend=backend, ort_threads=1)
    d = ReidExtractor("mifnet", small_ckpt, batch_size=26, backend=backend, ort_threads=3)  # shares 9+8+9, then 1+2+1
    fa, va = a.embed(frame, boxes)
    assert a._pool is None
    for other in (b, c, d):
        fo, vo = other.embed(frame, boxes)
        assert np.array_equal(fa, fo) and np.array_equal(va, vo)  # bit for bit
    assert d._pool is not None and d._pool._max_workers == 2  # the split ran on two more threads
    # a crop embedded alone gives the same bits as in a batch: skipping crops changes no computed one
    one, _ = a.embed(frame, boxes[3:4])
    assert np.array_equal(one[0], fa[3])


@pytest.mark.parametrize("backend", ["onnxruntime", "openvino"])
def test_osnet_stage_on_a_graph_backend_matches_torch_stage(backend):
    from mifkit.io.mot import ImageLoader, read_detections, read_seqinfo
    from mifkit.stages import Detections, Frame

    campus = ROOT / "examples" / "data" / "TUD-Campus"
    info = read_seqinfo(campus)
    table = read_detections(campus / "det" / "det.txt", info)
    sel = table.frames == 1
    dets = Detections(table.boxes[sel], table.scores[sel])
    frame = Frame(1, info, ImageLoader(info, prefetch=False))
    backend = _backend(backend)
    torch_stage = OSNetReID(ReIDParams(num_threads=1, backend="torch"), info)
    ort_stage = OSNetReID(ReIDParams(num_threads=1, backend=backend, ort_threads=1), info)
    assert ort_stage.extractor is not torch_stage.extractor and ort_stage.extractor.backend == backend
    a, b = torch_stage.embed(frame, dets).features, ort_stage.embed(frame, dets).features
    assert a.shape == b.shape == (len(dets), 512)
    assert _cosine(a, b).min() > 1 - 1e-5
    # the same settings share one session per process
    assert OSNetReID(ReIDParams(num_threads=1, backend=backend, ort_threads=1), info).extractor \
        is ort_stage.extractor


@pytest.mark.parametrize("backend, install", [("onnxruntime", "pip install onnxruntime (or: pip install 'mifkit[onnx]')"),
                                              ("openvino", "pip install openvino (or: pip install 'mifkit[openvino]')")])
def test_a_graph_backend_is_checked_when_the_pipeline_is_resolved(monkeypatch, backend, install):
    registry = build_registry()
    with pytest.raises(MifkitError, match="CPU only"):
        resolve_pipeline(ROOT / "pipelines" / "mift.yaml", registry,
                         [f"reid.params.backend={backend}", "reid.params.device=cuda"])
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == backend else real(name, *a))
    with pytest.raises(MifkitError) as err:
        resolve_pipeline(ROOT / "pipelines" / "mift.yaml", registry, [f"reid.params.backend={backend}"])
    assert str(err.value).endswith(f"backend {backend} needs {backend}, not installed: {install}")


def test_unknown_backend_and_cuda_are_refused(small_ckpt):
    with pytest.raises(MifkitError, match="backend"):
        ReidExtractor("mifnet", small_ckpt, backend="tensorrt")
    with pytest.raises(MifkitError, match="CPU only"):
        ReidExtractor("mifnet", small_ckpt, backend="onnxruntime", device="cuda")


@pytest.mark.parametrize("backend", ["onnxruntime", "openvino"])
def test_a_forked_child_starts_its_own_share_pool(small_ckpt, backend):
    """`--jobs` workers are forked: the parent's pool threads (and OpenVINO's) do not exist there, so a
    child that used the inherited pool would wait forever."""
    import os

    if not hasattr(os, "fork"):
        pytest.skip("no fork on this platform")
    frame, boxes = frame_and_boxes()
    ex = ReidExtractor("mifnet", small_ckpt, backend=_backend(backend), ort_threads=2)
    parent, _ = ex.embed(frame, boxes)
    assert ex._pool is not None
    # embedding would hang on an inherited pool: the child fails instead
    status, answer = embed_in_forked_child(ex, frame, boxes, parent,
                                           refuse=lambda e: None if e._pool is None else b"pool kept")
    assert status == 0 and answer == b"ok"


def test_the_onnx_export_is_made_once_per_model_weights_and_size(monkeypatch, small_ckpt):
    import torch

    import mifkit.reid.extract as extract

    calls = []
    real = extract.export_onnx
    monkeypatch.setattr(extract, "export_onnx", lambda *a: calls.append(tuple(a[1])) or real(*a))
    frame, boxes = frame_and_boxes()
    a = ReidExtractor("mifnet", small_ckpt, backend="onnxruntime", ort_threads=1)
    made = len(calls)  # 0 if an earlier test of this process exported the same weights already
    b = ReidExtractor("mifnet", small_ckpt, backend="onnxruntime", ort_threads=2, batch_size=5)
    assert len(calls) == made <= 1  # the second extractor of the same weights reuses the export
    assert np.array_equal(a.embed(frame, boxes)[0], b.embed(frame, boxes)[0])
    size = (a.input_size[0] * 2, a.input_size[1] * 2)
    ReidExtractor("mifnet", small_ckpt, backend="onnxruntime", input_size=size)
    assert calls[-1] == size and len(calls) == made + 1  # another input size: another graph
    with torch.no_grad():  # other weights: exported again, and the features follow them
        for p in b.model.parameters():
            p.mul_(0.5)
    c = extract.ort_session(extract.onnx_graph(b.model, b.input_size, True))
    assert len(calls) == made + 2
    x = extract.to_model_array(np.full((1, *b.input_size, 3), 100, dtype=np.uint8))
    assert not np.array_equal(c.run(None, {"crops": x})[0], a.session.run(None, {"crops": x})[0])


def test_the_openvino_backend_computes_what_onnxruntime_does():
    pytest.importorskip("openvino")
    frame, boxes = frame_and_boxes()
    by_ort = ReidExtractor("osnet", backend="onnxruntime", ort_threads=1)
    by_ov = ReidExtractor("osnet", backend="openvino", ort_threads=2)
    assert by_ov.graph_digest == by_ort.graph_digest  # the same shipped graph
    a, _ = by_ort.embed(frame, boxes)
    b, _ = by_ov.embed(frame, boxes)
    assert _cosine(a, b).min() > 1 - 1e-5 and np.abs(a - b).max() < 1e-4


def _signal_stack_is_mapped() -> bool:
    """Whether this thread's alternate signal stack (if it has one) lies in mapped memory."""
    import ctypes

    class StackT(ctypes.Structure):
        _fields_ = [("ss_sp", ctypes.c_void_p), ("ss_flags", ctypes.c_int), ("ss_size", ctypes.c_size_t)]

    current = StackT()
    assert ctypes.CDLL(None).sigaltstack(None, ctypes.byref(current)) == 0
    if current.ss_flags & 2:  # SS_DISABLE: none
        return True
    lo, hi = current.ss_sp, current.ss_sp + current.ss_size
    with open("/proc/self/maps") as maps:
        spans = [tuple(int(v, 16) for v in line.split()[0].split("-")) for line in maps]
    return any(a <= lo and hi <= b for a, b in spans)


def test_freed_openvino_extractors_leave_the_signal_stack_mapped(small_ckpt):
    """Each OpenVINO Core's CPU plugin swaps the calling thread's alternate signal stack for its own
    and unmaps it when freed: two freed in the order they were made left this thread's stack on
    unmapped memory, and the next signal with a Python handler (a DataLoader's SIGCHLD) killed the
    process without a traceback, the pytest workers lost in CI. The extractors share one Core."""
    pytest.importorskip("openvino")
    import gc
    import sys

    if not sys.platform.startswith("linux"):
        pytest.skip("reads /proc/self/maps")
    assert _signal_stack_is_mapped()
    first = ReidExtractor("mifnet", small_ckpt, backend="openvino", ort_threads=1)
    second = ReidExtractor("osnet", backend="openvino", ort_threads=1)
    del first
    gc.collect()
    del second
    gc.collect()
    assert _signal_stack_is_mapped()
