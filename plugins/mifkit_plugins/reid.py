"""Built-in ReID (embedding) stages.

`osnet` embeds detections with the pretrained OSNet x0.25 (MSMT17) shipped in `mifkit/weights`,
`mifnet` with the paper's occlusion-aware model (appearance + visibility branch), checkpoint
`mifkit/weights/mifnet_market.pt` unless `weights` points elsewhere. Both go through
`mifkit.reid.extract.ReidExtractor` (crop, resize, fixed-size batches of `batch_size`), run by torch or, with
`backend: onnxruntime`, by an onnxruntime session: of the graph shipped for the packaged OSNet at its own
input size (no torch at all), else of the model exported in memory.

A stage instance lives for one sequence, but loading a model is expensive, so the extractor is kept
in a module-level cache keyed by (model, weights file, device, batch size): every sequence of a run
(and every test) that asks for the same model in one process reuses it.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np

from mifkit.errors import MifkitError
from mifkit.params import NoParams, param
from mifkit.plugins import hookimpl
from mifkit.stages import Detections, Embeddings, Frame, ReIDStage, SequenceInfo


class NoReID(ReIDStage[NoParams]):
    """No appearance model: tracking by motion alone."""

    name = "none"
    active = False
    needs_images = False

    def embed(self, frame: Frame, detections: Detections) -> Embeddings:
        raise RuntimeError("the 'none' reid stage computes no embeddings")


@dataclass(frozen=True)
class ReIDParams:
    weights: str | None = param(None, "model weights file; null = the checkpoint shipped in the mifkit package")
    batch_size: int = param(26, "crops per forward pass (the paper's fixed batch size is 26)", ge=1)
    num_threads: int | None = param(None, "backend torch: torch CPU threads (process-wide "
                                          "torch.set_num_threads); null = leave torch's setting alone", ge=1)
    device: Literal["cpu", "cuda"] = param("cpu", "where the model runs")
    backend: Literal["torch", "onnxruntime", "openvino"] = param(
        "openvino", "what runs the model: onnxruntime (CPU; the packaged OSNet's shipped ONNX graph, any other "
                       "model exported to ONNX in memory at start; 1.5-2x cheaper per crop than torch here), "
                       "openvino (CPU, the same graph; about 1.6x cheaper than onnxruntime here) or torch (also "
                       "on cuda). Features agree to ~1e-5 across backends but not bit for bit")
    ort_threads: int | None = param(None, "backends onnxruntime and openvino: a batch's crops are split into this "
                                          "many shares run at once (same features); null = one per core", ge=1)
    input_size: tuple[int, int] | None = param(
        None, "crop size [height, width] fed to the model; null = the size it was trained with "
              "(OSNet 256x128, the paper model 128x64). Smaller is faster and less accurate")
    precision: Literal["float32", "int8"] = param(
        "float32", "int8: the packaged OSNet quantised to int8 (osnet stage, backend onnxruntime, default "
                   "weights and input size): about 1.8x cheaper per crop, features at cosine ~0.994 of float32's, "
                   "IDF1 a few tenths lower held out (docs/results.md, \"ReID in int8\")")


_CACHE: dict[tuple, object] = {}
_LOCK = threading.Lock()


def get_extractor(model: str, weights: str | None, device: str, batch_size: int,
                  input_size: tuple[int, int] | None = None, backend: str = "torch",
                  ort_threads: int | None = None, precision: str = "float32"):
    """The process-wide `ReidExtractor` for these settings (loaded on first use)."""
    resolved = str(Path(weights).expanduser().resolve()) if weights is not None else None
    size = None if input_size is None else (int(input_size[0]), int(input_size[1]))
    key = (model, resolved, device, int(batch_size), size, backend, ort_threads if backend != "torch" else None,
           precision)
    with _LOCK:
        ex = _CACHE.get(key)
        if ex is None:
            from mifkit.reid.extract import ReidExtractor

            # the input size is fixed before an onnxruntime export, which bakes it into the graph
            ex = ReidExtractor(model, resolved, device=device, batch_size=batch_size, backend=backend,
                               ort_threads=ort_threads, input_size=size, precision=precision)
            _CACHE[key] = ex
    return ex


def clear_cache() -> None:
    with _LOCK:
        _CACHE.clear()


class _ExtractorReID(ReIDStage[ReIDParams]):
    model: ClassVar[str] = ""
    Params = ReIDParams
    needs_images = True

    @classmethod
    def check(cls, params: ReIDParams) -> None:
        if params.input_size is not None and min(params.input_size) < 16:
            raise MifkitError(f"input_size must be at least 16 x 16 pixels, got {list(params.input_size)}",
                              key="input_size")
        if params.backend != "torch" and params.device != "cpu":
            raise MifkitError(f"backend {params.backend} runs on the CPU only: set device: cpu or backend: torch",
                              key="backend")
        from mifkit.reid.quantize import int8_unsupported

        problem = int8_unsupported(cls.model, params.weights, params.backend, params.input_size, params.precision)
        if problem is not None:
            raise MifkitError(problem[1], key=problem[0])
        if params.backend != "torch":
            import importlib.util

            from mifkit.reid.packaged import uses_packaged_graph

            # onnx too where torch's exporter builds the graph (any model but the shipped one)
            shipped = uses_packaged_graph(cls.model, params.weights, params.backend, params.input_size)
            needed = (params.backend,) if shipped else (params.backend, "onnx")
            missing = [name for name in needed if importlib.util.find_spec(name) is None]
            if missing:
                extra = "openvino" if params.backend == "openvino" else "onnx"
                raise MifkitError(f"backend {params.backend} needs {' and '.join(missing)}, not installed: "
                                  f"pip install {' '.join(missing)} (or: pip install 'mifkit[{extra}]')", key="backend")

    def __init__(self, params: ReIDParams, sequence: SequenceInfo) -> None:
        super().__init__(params, sequence)
        if params.num_threads is not None and params.backend == "torch":  # onnxruntime, openvino: ort_threads
            import torch

            torch.set_num_threads(int(params.num_threads))
        self.extractor = get_extractor(self.model, params.weights, params.device, params.batch_size,
                                       params.input_size, params.backend, params.ort_threads, params.precision)
        self.crops = 0
        self.degenerate = 0

    def embed(self, frame: Frame, detections: Detections) -> Embeddings:
        feats, vis = self.extractor.embed(frame.image(), detections.boxes)
        self.crops += len(feats)
        self.degenerate += int(len(feats) - np.count_nonzero(self.extractor.last_valid))
        return Embeddings(np.ascontiguousarray(feats, dtype=np.float32),
                          None if vis is None else np.asarray(vis, dtype=np.float32))

    def stats(self) -> dict[str, float | int]:
        return {"crops": self.crops, "degenerate_boxes": self.degenerate}


class OSNetReID(_ExtractorReID):
    """Pretrained OSNet x0.25 (MSMT17) from the package: 512-d features, no visibility."""

    name = "osnet"
    model = "osnet"


class MIFNetReID(_ExtractorReID):
    """The paper's occlusion-aware ReID model: 512-d features and a visibility per detection."""

    name = "mifnet"
    model = "mifnet"


@hookimpl
def register_stages():
    return [NoReID, OSNetReID, MIFNetReID]
