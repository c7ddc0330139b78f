"""What the package ships for ReID, readable without torch: the OSNet x0.25 (MSMT17) weights, the
ONNX graphs made from them, and the input normalisation every model here was trained with.

The onnxruntime and OpenVINO backends run a shipped graph when the stage asks for the packaged OSNet at its own
input size: no torch import and no export at start-up (the time before a run's first frame fell
from about 3.5 s to under 1 s). Each graph has a JSON sidecar with its sha256 and the sha256 of the weights it was
made from; a graph that does not match the weights shipped beside it is refused.

    python scripts/build_reid_graphs.py --out DIR [--market ../shared/data/market1501]   # [and int8]
"""

from __future__ import annotations

import hashlib
import json
from importlib import resources
from pathlib import Path

import numpy as np

from mifkit.errors import MifkitError

PACKAGED_WEIGHTS = "osnet_x0_25_msmt17.pth"
PACKAGED_SHA256 = "6f57607fed9f502b9efed546108132ee715df5a5b6e6932c6269bacb47f59f99"
#: Input size (height, width) the OSNet checkpoints were trained with.
INPUT_SIZE = (256, 128)
#: ImageNet normalisation of every ReID model here: (x / 255 - mean) / std per RGB channel.
IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)

#: the ReID backends that run an ONNX graph (shipped, or exported from a torch model)
GRAPH_BACKENDS = ("onnxruntime", "openvino")
#: precision -> (graph, sidecar) in mifkit/weights, both made from PACKAGED_WEIGHTS
GRAPHS = {"float32": ("osnet_x0_25_msmt17_float32.onnx", "osnet_x0_25_msmt17_float32.json"),
          "int8": ("osnet_x0_25_msmt17_int8.onnx", "osnet_x0_25_msmt17_int8.json")}
BUILD_COMMANDS = {"float32": "python scripts/build_reid_graphs.py --out DIR",
                  "int8": "python scripts/build_reid_graphs.py --market ../shared/data/market1501 --out DIR"}


def _packaged(name: str):
    return resources.files("mifkit") / "weights" / name


def packaged_weights_path():
    """A traversable for the OSNet x0.25 MSMT17 checkpoint shipped in ``mifkit/weights``."""
    return _packaged(PACKAGED_WEIGHTS)


def packaged_weights_sha256() -> str:
    with resources.as_file(packaged_weights_path()) as real:
        return hashlib.sha256(Path(real).read_bytes()).hexdigest()


def packaged_graph_bytes(precision: str) -> bytes:
    """The shipped ONNX graph of the packaged OSNet at `precision`, checked against its sidecar and
    the packaged weights."""
    graph, sidecar = GRAPHS[precision]
    graph_ref, info_ref = _packaged(graph), _packaged(sidecar)
    if not graph_ref.is_file() or not info_ref.is_file():
        raise MifkitError(f"the packaged {precision} OSNet graph is missing ({graph}, {sidecar})",
                          key="reid.params.precision")
    data = graph_ref.read_bytes()
    info = json.loads(info_ref.read_text(encoding="utf-8"))
    if hashlib.sha256(data).hexdigest() != info.get("sha256"):
        raise MifkitError(f"{graph} does not match the sha256 in {sidecar}", key="reid.params.precision")
    if info.get("source_weights_sha256") != packaged_weights_sha256():
        raise MifkitError(f"{graph} was built from other OSNet weights than the packaged ones: rebuild it "
                          f"with {BUILD_COMMANDS[precision]}", key="reid.params.precision")
    return data


def uses_packaged_graph(model: str, weights, backend: str, input_size) -> bool:
    """Whether an extractor with these settings runs a shipped graph (the packaged OSNet at its own
    input size, on onnxruntime or OpenVINO) instead of exporting a torch model."""
    return (model == "osnet" and weights is None and backend in GRAPH_BACKENDS
            and (input_size is None or tuple(int(v) for v in input_size) == INPUT_SIZE))


def exporter_description() -> str:
    """The exporter a float32 graph built here records: the bytes of an export depend on both the
    torch and the onnx versions."""
    import onnx
    import torch

    return f"torch {torch.__version__} TorchScript exporter, opset 17, onnx {onnx.__version__}"


def build_float32(out_dir: Path) -> tuple[Path, Path]:
    """Export the packaged OSNet to the float32 graph and its sidecar in `out_dir` (atomically each),
    exactly as the onnxruntime backend exports a model in memory; returns their paths."""
    from mifkit.io.atomic import atomic_write_bytes, atomic_write_text
    from mifkit.reid.extract import export_onnx
    from mifkit.reid.osnet import load_osnet

    data = export_onnx(load_osnet(None), INPUT_SIZE, has_visibility=False)
    graph, sidecar = GRAPHS["float32"]
    info = {
        "sha256": hashlib.sha256(data).hexdigest(),
        "source_weights": PACKAGED_WEIGHTS,
        "source_weights_sha256": packaged_weights_sha256(),
        "input_size": list(INPUT_SIZE),
        "exporter": exporter_description(),
        "command": BUILD_COMMANDS["float32"],
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    graph_path = atomic_write_bytes(out_dir / graph, data)
    info_path = atomic_write_text(out_dir / sidecar, json.dumps(info, indent=2, sort_keys=True) + "\n")
    return graph_path, info_path
