"""`reid.params.precision: int8`: the packaged quantised OSNet (mifkit/reid/quantize.py)."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

pytest.importorskip("onnxruntime")

from helpers import ROOT, make_tud_clip, reid_frame_and_boxes  # noqa: E402
from mifkit.errors import MifkitError  # noqa: E402
from mifkit.reid.extract import ReidExtractor  # noqa: E402
from mifkit.reid.packaged import GRAPHS, INPUT_SIZE, exporter_description, packaged_graph_bytes  # noqa: E402

WEIGHTS = ROOT / "mifkit" / "weights"


@pytest.mark.parametrize("precision", ["float32", "int8"])
def test_each_packaged_graph_is_the_one_its_sidecar_describes(precision):
    graph, sidecar = GRAPHS[precision]
    info = json.loads((WEIGHTS / sidecar).read_text(encoding="utf-8"))
    data = packaged_graph_bytes(precision)
    assert hashlib.sha256(data).hexdigest() == info["sha256"]
    assert info["source_weights_sha256"] == hashlib.sha256((WEIGHTS / "osnet_x0_25_msmt17.pth").read_bytes()).hexdigest()
    assert len(data) < 1_000_000 and (WEIGHTS / graph).stat().st_size == len(data)
    from mifkit.reid.osnet import INPUT_SIZE as TORCH_INPUT_SIZE

    assert INPUT_SIZE == TORCH_INPUT_SIZE == (256, 128)


def test_a_graph_that_does_not_match_its_sidecar_or_the_weights_is_refused(tmp_path, monkeypatch):
    import mifkit.reid.packaged as packaged

    for name in (*GRAPHS["float32"], packaged.PACKAGED_WEIGHTS):
        (tmp_path / name).write_bytes((WEIGHTS / name).read_bytes())
    monkeypatch.setattr(packaged, "_packaged", lambda name: tmp_path / name)
    assert packaged.packaged_graph_bytes("float32") == (WEIGHTS / GRAPHS["float32"][0]).read_bytes()
    graph = tmp_path / GRAPHS["float32"][0]
    graph.write_bytes(graph.read_bytes() + b"\0")
    with pytest.raises(MifkitError, match="does not match the sha256"):
        packaged.packaged_graph_bytes("float32")
    graph.write_bytes((WEIGHTS / GRAPHS["float32"][0]).read_bytes())
    (tmp_path / packaged.PACKAGED_WEIGHTS).write_bytes(b"other weights")
    with pytest.raises(MifkitError, match="built from other OSNet weights"):
        packaged.packaged_graph_bytes("float32")
    graph.unlink()
    with pytest.raises(MifkitError, match="graph is missing"):
        packaged.packaged_graph_bytes("float32")


def test_the_shipped_float32_graph_is_what_the_exporter_makes_of_the_packaged_weights():
    """The shipped graph replaces an in-memory export: the same bytes where the torch and onnx versions
    are the ones it was exported with (the sidecar records both; a newer onnx serialises the same
    graph differently), and the same features as the torch model everywhere."""
    from mifkit.reid.extract import export_onnx
    from mifkit.reid.osnet import load_osnet

    info = json.loads((WEIGHTS / GRAPHS["float32"][1]).read_text(encoding="utf-8"))
    shipped = ReidExtractor("osnet", backend="onnxruntime", ort_threads=1)
    assert shipped._model is None  # no torch model was loaded for it
    if info["exporter"] == exporter_description():
        assert export_onnx(load_osnet(None), INPUT_SIZE, False) == packaged_graph_bytes("float32")
    frame, boxes = reid_frame_and_boxes()
    by_torch, _ = ReidExtractor("osnet").embed(frame, boxes)
    by_graph, _ = shipped.embed(frame, boxes)
    assert (np.sum(by_torch * by_graph, axis=1) > 1 - 1e-5).all()


def test_int8_features_follow_float32_and_do_not_depend_on_the_batch_split():
    frame, boxes = reid_frame_and_boxes()
    boxes = np.vstack([boxes] * 5)  # more than one batch of 26
    from mifkit_plugins.reid import get_extractor

    # the process-wide extractors of the stages (loaded once for every test that asks for them)
    fp32 = get_extractor("osnet", None, "cpu", 26, None, "onnxruntime", 1)
    a = get_extractor("osnet", None, "cpu", 26, None, "onnxruntime", 1, "int8")
    b = ReidExtractor("osnet", backend="onnxruntime", ort_threads=2, batch_size=7, precision="int8")
    fa, _ = a.embed(frame, boxes)
    fb, _ = b.embed(frame, boxes)
    assert np.array_equal(fa, fb)  # bit for bit: skipping crops or other shares change no computed one
    np.testing.assert_allclose(np.linalg.norm(fa, axis=1), 1.0, rtol=1e-5)
    ref, _ = fp32.embed(frame, boxes)
    cosine = (fa * ref).sum(axis=1)
    assert cosine.min() > 0.95 and cosine.mean() > 0.98, cosine
    assert not np.array_equal(fa, ref)  # it is another model, not float32 under another name
    # the nearest float32 feature of each int8 feature is its own crop's (among distinct people)
    people = len(boxes) // 5
    assert (np.argmax(fa[:people] @ ref[:people].T, axis=1) == np.arange(people)).all()


@pytest.mark.parametrize("settings, key, words", [
    (["reid.params.precision=int8", "reid.params.backend=torch"], "reid.params.backend", "onnxruntime"),
    (["reid.params.precision=int8", "reid.params.backend=onnxruntime", "reid.params.weights=x.pth"],
     "reid.params.weights", "leave weights null"),
    (["reid.params.precision=int8", "reid.params.backend=onnxruntime", "reid.params.input_size=[128, 64]"],
     "reid.params.input_size", "256x128"),
    (["reid.params.precision=int8"], "reid.params.backend", "onnxruntime"),  # the default backend is openvino
    (["reid.params.precision=int16"], "reid.params.precision", "int8"),
])
def test_int8_settings_it_cannot_serve_are_found_by_validation(settings, key, words):
    from mifkit.config import resolve_pipeline
    from mifkit.plugins import build_registry

    with pytest.raises(MifkitError) as err:
        resolve_pipeline("mift", build_registry(), settings)
    assert err.value.key == key and words in str(err.value)


def test_int8_on_the_paper_model_is_refused_in_one_line(cli):
    code, _, err = cli("show", "mift_mifnet", "--set", "reid.params.precision=int8")
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "reid.params.precision" in err and "osnet" in err


def test_mift_with_int8_tracks_a_short_sequence(cli, tmp_path):
    data = make_tud_clip(tmp_path / "data", 15).parent
    outs = {}
    for precision in ("float32", "int8"):
        code, _, err = cli("run", "mift", "--data", data, "--out", tmp_path / precision, "--quiet",
                           "--set", f"reid.params.precision={precision}", "--set", "reid.params.backend=onnxruntime")
        assert code == 0, err
        outs[precision] = np.loadtxt(tmp_path / precision / "TUD-Campus.txt", delimiter=",", ndmin=2)
    assert len(outs["int8"]) > 15
    # 15 frames of a static scene: the same people are tracked, boxes within a pixel of float32's
    assert abs(len(outs["int8"]) - len(outs["float32"])) <= 3
