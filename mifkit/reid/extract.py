"""Appearance-feature extraction for a tracker: crop boxes out of a frame, embed them in fixed-size batches.

    ex = ReidExtractor("mifnet")                  # or "osnet"; weights default to the ones shipped in the package
    features, visibility = ex.embed(frame_bgr, boxes_tlbr)

* ``frame_bgr``: (H, W, 3) uint8, OpenCV colour order.  ``boxes_tlbr``: (N, 4) float ``x1, y1, x2, y2`` in pixels.
* Boxes are clipped to the image.  A box with nothing left inside the image (or a non-finite coordinate) is
  *degenerate*: its feature row is all zeros (cosine similarity 0 to anything, so it never looks like a match) and
  its visibility 0; :attr:`ReidExtractor.last_valid` tells which rows were real.  Every other row is unit-norm.
* Crops are embedded in batches of ``batch_size`` (default 26, the paper's).  The last, partial batch is **not**
  padded by default: the models run in eval mode (BatchNorm uses its running statistics), so a crop's feature does
  not depend on what else is in its batch, and padding would only burn CPU.  ``pad_last=True`` pads it with zeros to
  the full batch size, the paper's literal fixed-batch behaviour (same features, constant per-batch latency).
* ``features`` is (N, 512) float32; ``visibility`` is (N,) float32 in [0, 1] for the paper model and ``None`` for
  OSNet.  ``num_threads`` calls ``torch.set_num_threads`` (a process-wide torch setting).
* ``backend="onnxruntime"`` (or ``"openvino"``) runs the same model through onnxruntime (or OpenVINO) instead of
  torch: the packaged OSNet at its own input size runs its shipped ONNX graph (``mifkit.reid.packaged``: no torch
  import, no export at start-up); any other model is exported to ONNX in memory (nothing is written to disk). A
  batch's crops are split into ``ort_threads`` shares run at once (default: one per core).
  On this project's 2-core CPU OSNet x0.25 costs about 8 ms per crop there against 10-25 ms in eager torch.  Its
  features agree with torch's to about 1e-6 (cosine >= 1 - 1e-5) but are not bit-identical, so the backend is part
  of what a result depends on.  onnxruntime's features do not depend on the batch a crop is in nor on the thread
  count (checked bit for bit in the tests), so skipping crops never changes the ones computed.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import inspect
import io
import os
import sys
import threading
import warnings
import weakref
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from mifkit.errors import MifkitError
from mifkit.reid.packaged import (
    GRAPH_BACKENDS,
    IMAGENET_MEAN,
    IMAGENET_STD,
    packaged_graph_bytes,
    uses_packaged_graph,
)
from mifkit.reid.quantize import int8_unsupported

if TYPE_CHECKING:  # torch is imported where a torch model is used: a shipped ONNX graph needs none
    import torch

BACKENDS = ("torch", "onnxruntime", "openvino")
OPENVINO_INSTALL = "pip install openvino (or: pip install 'mifkit[openvino]')"
ORT_INSTALL = "pip install onnx onnxruntime (or: pip install 'mifkit[onnx]')"
# (x / 255 - mean) / std = x * scale + shift per RGB channel: the same two float32 operations as to_model_input
_SCALE = (1.0 / (255.0 * IMAGENET_STD.astype(np.float64))).astype(np.float32)
_SHIFT = (-IMAGENET_MEAN.astype(np.float64) / IMAGENET_STD.astype(np.float64)).astype(np.float32)


# Extractors with a share pool: a forked child (`--jobs` workers) inherits the pool objects but not their
# threads, so a submit there would wait forever; the child drops them and starts its own on first use.
_POOLED: "weakref.WeakSet[ReidExtractor]" = weakref.WeakSet()


def _drop_pools_in_child() -> None:
    for extractor in list(_POOLED):
        extractor._pool = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_drop_pools_in_child)


def to_model_array(batch_bgr: np.ndarray) -> np.ndarray:
    """(N, H, W, 3) uint8 BGR -> (N, 3, H, W) float32 RGB, ImageNet-normalised: `to_model_input` without torch
    (the same values bit for bit), for onnxruntime."""
    n, h, w, _ = batch_bgr.shape
    out = np.empty((n, 3, h, w), dtype=np.float32)
    for c in range(3):  # RGB channel c comes from BGR channel 2 - c
        np.multiply(batch_bgr[..., 2 - c], _SCALE[c], out=out[:, c], dtype=np.float32)
        out[:, c] += _SHIFT[c]
    return out


def onnx_graph(model: torch.nn.Module, input_size: tuple[int, ...], has_visibility: bool) -> bytes:
    """`model` (eval mode) as an ONNX graph for onnxruntime, exported in memory: nothing touches the disk.
    The batch axis is dynamic, so one session serves every batch size."""
    try:
        import onnx  # noqa: F401  # torch's TorchScript exporter needs it
        import onnxruntime  # noqa: F401
    except ImportError:
        raise MifkitError(f"reid backend 'onnxruntime' needs onnx and onnxruntime: {ORT_INSTALL}",
                          key="reid.params.backend") from None
    key = (type(model).__qualname__, repr(getattr(model, "config", None)), tuple(int(v) for v in input_size),
           has_visibility, weights_digest(model))
    data = _EXPORTS.get(key)
    if data is None:
        data = _EXPORTS[key] = export_onnx(model, input_size, has_visibility)
    return data


# ONNX exports by (architecture, config, input size, outputs, weights): the export costs about 1.5 s of
# CPU for OSNet x0.25, and every extractor of the same model (other batch sizes, shares, stages of a
# tune or ablate run) would repeat it; hashing the weights costs milliseconds.
_EXPORTS: dict[tuple, bytes] = {}


def weights_digest(model: torch.nn.Module) -> bytes:
    """sha1 of every weight and buffer of `model`, with its name, shape and dtype."""
    import torch

    digest = hashlib.sha1()
    for name, tensor in model.state_dict().items():
        digest.update(name.encode())
        digest.update(str(tuple(tensor.shape)).encode() + str(tensor.dtype).encode())
        digest.update(tensor.detach().cpu().reshape(-1).contiguous().view(torch.uint8).numpy().tobytes())  # any dtype
    return digest.digest()


def export_onnx(model: torch.nn.Module, input_size: tuple[int, ...], has_visibility: bool) -> bytes:
    """The model as ONNX bytes (inputs `crops` (n, 3, h, w), outputs `features` [, `visibility`])."""
    import torch

    h, w = (int(v) for v in input_size)
    outputs = ["features", "visibility"] if has_visibility else ["features"]
    kwargs: dict[str, Any] = {}
    if "dynamo" in inspect.signature(torch.onnx.export).parameters:
        kwargs["dynamo"] = False  # the TorchScript exporter: no onnxscript needed, about 1.5 s of CPU for OSNet
    buffer = io.BytesIO()
    model = model.cpu().eval()
    with warnings.catch_warnings(), torch.inference_mode(False), torch.no_grad():
        warnings.simplefilter("ignore")  # the legacy exporter's deprecation notice
        torch.onnx.export(model, (torch.zeros((1, 3, h, w)),), buffer,  # type: ignore[arg-type]  # BytesIO works
                          input_names=["crops"], output_names=outputs,
                          dynamic_axes={name: {0: "n"} for name in ["crops", *outputs]},
                          opset_version=17, do_constant_folding=True, **kwargs)
    return buffer.getvalue()


def ort_session(model_bytes: bytes) -> Any:
    """One single-threaded CPU session. Each call runs on the caller's thread: `ReidExtractor` parallelises
    by running shares of a batch on several threads at once (run is thread-safe), which kept both cores
    busy where onnxruntime's own intra-op pool, waking per small op, left most of the work on the calling
    thread of a loaded machine."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.log_severity_level = 3
    # EXTENDED, not ALL: ALL adds the NCHWc layout transform, which made OSNet x0.25 slower here
    # (10.4 against 7.6-8.0 ms per crop, one thread, batches of 1-8, this project's 2-core Xeon)
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(model_bytes, sess_options=options, providers=["CPUExecutionProvider"])


_OPENVINO_COMPILE = threading.Lock()
_INHERITED: list = []  # compiled models a forked child inherited (never freed there)


class _SignalStack(ctypes.Structure):  # stack_t of <signal.h>
    _fields_ = [("ss_sp", ctypes.c_void_p), ("ss_flags", ctypes.c_int), ("ss_size", ctypes.c_size_t)]


@contextlib.contextmanager
def _same_signal_stack():
    """Runs the block, then gives the calling thread back the alternate signal stack it had before.

    OpenVINO's CPU plugin (one per Core) replaces the alternate signal stack of the thread that
    loads it with one it maps, and when it is destroyed it puts the previous one back only if its
    own is still the current one, then unmaps its own. Two plugins freed in the order they were
    made (or one freed on another thread) leave the thread on unmapped memory: the next signal with
    a Python handler on that thread (a SIGCHLD once torch's DataLoader has set one) cannot be
    delivered, and the kernel kills the process with SIGSEGV and no traceback (faulthandler runs on
    the same stack). With the thread's own stack back, no thread is left on a plugin's stack."""
    if not sys.platform.startswith("linux"):
        yield
        return
    libc = ctypes.CDLL(None, use_errno=True)
    before = _SignalStack()
    if libc.sigaltstack(None, ctypes.byref(before)) != 0:
        yield
        return
    try:
        yield
    finally:
        now = _SignalStack()
        if libc.sigaltstack(None, ctypes.byref(now)) == 0 and now.ss_sp != before.ss_sp:
            before.ss_flags &= 2  # SS_DISABLE or 0: the stack is not in use here
            libc.sigaltstack(ctypes.byref(before), None)


class OpenVinoGraph:
    """An ONNX graph compiled by OpenVINO for the CPU, with `streams` requests that run at once (one
    thread each): share i of a batch runs on request i, as the onnxruntime backend runs shares on one
    session. float32 throughout (no bf16 on CPUs that have it), so a crop's features do not depend
    on the CPU's precision hints, nor on its batch or share (checked bit for bit in the tests).

    OpenVINO's own threads do not survive a fork: a forked child (`--jobs` workers) compiles the
    graph again on first use, and keeps the parent's compiled model unfreed (freeing it aborts).
    The compiling thread keeps its own alternate signal stack (`_same_signal_stack`)."""

    def __init__(self, graph: bytes, streams: int, crop_shape: tuple[int, ...]) -> None:
        try:
            import openvino  # noqa: F401
        except ImportError:
            raise MifkitError(f"reid backend 'openvino' needs openvino: {OPENVINO_INSTALL}",
                              key="reid.params.backend") from None
        self.graph = graph
        self.streams = max(1, int(streams))
        self.crop_shape = tuple(int(v) for v in crop_shape)  # (3, h, w)
        self._pid = -1
        self._compiled: Any = None
        self._requests: list[Any] = []
        self._outputs = 0
        self._compile()

    def _compile(self) -> None:
        import openvino as ov

        if self._requests:  # a parent's: freeing them in a forked child aborts it, so they are kept
            _INHERITED.append((self._compiled, self._requests))
        with _same_signal_stack():  # the CPU plugin is loaded here
            core = ov.Core()
            compiled = core.compile_model(core.read_model(self.graph, b""), "CPU", {
                "NUM_STREAMS": self.streams, "INFERENCE_NUM_THREADS": self.streams,
                "INFERENCE_PRECISION_HINT": "f32", "ENABLE_CPU_PINNING": False})
        self._outputs = len(compiled.outputs)
        self._compiled = compiled
        self._requests = [compiled.create_infer_request() for _ in range(self.streams)]
        # One call on this thread before any two run at once: the Python binding initialises its numpy
        # interface on the first call, and two first calls on two threads deadlocked there.
        self._requests[0].infer({0: np.zeros((1, *self.crop_shape), dtype=np.float32)})
        self._pid = os.getpid()

    def run(self, crops: np.ndarray, share: int = 0) -> list[np.ndarray]:
        if self._pid != os.getpid():
            with _OPENVINO_COMPILE:  # the shares of a child's first batch arrive at once
                if self._pid != os.getpid():
                    self._compile()
        request = self._requests[share]
        request.infer({0: crops})
        # the request reuses its output buffers on its next call
        return [np.array(request.get_output_tensor(k).data, copy=True) for k in range(self._outputs)]


def _clip_boxes(boxes: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Integer crop windows (x1, y1, x2, y2) clipped to the image, and a validity mask."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    finite = np.asarray(np.isfinite(b).all(axis=1))
    b = np.where(finite[:, None], b, 0.0)
    x1 = np.floor(np.clip(b[:, 0], 0, width)).astype(np.int64)
    y1 = np.floor(np.clip(b[:, 1], 0, height)).astype(np.int64)
    x2 = np.ceil(np.clip(b[:, 2], 0, width)).astype(np.int64)
    y2 = np.ceil(np.clip(b[:, 3], 0, height)).astype(np.int64)
    valid = finite & (x2 - x1 >= 1) & (y2 - y1 >= 1)
    return np.stack([x1, y1, x2, y2], axis=1), valid


class ReidExtractor:
    """Embeds person boxes with OSNet x0.25 (``"osnet"``) or the paper's model (``"mifnet"``)."""

    def __init__(self, model: str = "mifnet", weights: str | Path | None = None, *, device: str = "cpu",
                 batch_size: int = 26, num_threads: int | None = None, pad_last: bool = False,
                 backend: str = "torch", ort_threads: int | None = None,
                 input_size: tuple[int, int] | None = None, precision: str = "float32") -> None:
        if batch_size < 1:
            raise MifkitError("batch size must be >= 1", key="batch_size")
        if backend not in BACKENDS:
            raise MifkitError(f"unknown reid backend {backend!r} ({', '.join(BACKENDS)})", key="backend")
        if backend in GRAPH_BACKENDS and device != "cpu":
            raise MifkitError(f"the {backend} backend runs on the CPU only (device: cpu)", key="device")
        int8_problem = int8_unsupported(model, weights, backend, input_size, precision)
        if int8_problem is not None:
            raise MifkitError(int8_problem[1], key=int8_problem[0])
        if num_threads is not None:
            if num_threads < 1:
                raise MifkitError("num_threads must be >= 1", key="num_threads")
            import torch

            torch.set_num_threads(int(num_threads))
        if device.startswith("cuda"):
            import torch

            if not torch.cuda.is_available():
                raise MifkitError("CUDA requested but not available", key="device")
        if model not in ("osnet", "mifnet"):
            raise MifkitError(f"unknown re-id model {model!r} (osnet or mifnet)", key="model")
        self.kind = model
        self.weights = weights
        self.device = device
        self.batch_size = int(batch_size)
        self.pad_last = bool(pad_last)
        self._model: torch.nn.Module | None = None
        self.input_size: tuple[int, ...]
        self.has_visibility = model == "mifnet"
        if model == "osnet":
            from mifkit.reid.packaged import INPUT_SIZE

            self.input_size = INPUT_SIZE
        else:  # the paper model's crop size is in its checkpoint
            self.input_size = tuple(self.model.config.input_size)  # type: ignore[union-attr,arg-type]
        if input_size is not None:  # another crop size than the model was trained with
            self.input_size = (int(input_size[0]), int(input_size[1]))
        self.feature_dim = 512
        self.last_valid = np.zeros(0, dtype=bool)
        self.backend = backend
        self.precision = precision
        # sha1 of the ONNX graph the session runs (None: torch runs the model)
        self.graph_digest: bytes | None = None
        self.session: Any = None
        self.ort_threads = int(ort_threads) if ort_threads else (os.cpu_count() or 1)
        self._pool: ThreadPoolExecutor | None = None
        if backend in GRAPH_BACKENDS:
            if uses_packaged_graph(model, weights, backend, input_size):
                graph = packaged_graph_bytes(precision)  # shipped: no torch, no export
            else:
                graph = onnx_graph(self.model, self.input_size, self.has_visibility)
            self.graph_digest = hashlib.sha1(graph).digest()
            if backend == "openvino":
                self.session = OpenVinoGraph(graph, self.ort_threads, (3, *self.input_size))
            else:
                self.session = ort_session(graph)
        else:
            self.model.to(self.device).eval()

    @property
    def model(self) -> torch.nn.Module:
        """The torch model (loaded on first use: a shipped ONNX graph needs none)."""
        if self._model is None:
            if self.kind == "osnet":
                from mifkit.reid.osnet import load_osnet

                self._model = load_osnet(self.weights)
            else:
                from mifkit.reid.checkpoint import load_mifnet

                self._model, self.checkpoint = load_mifnet(self.weights)
            self._model.to(self.device).eval()
        return self._model

    @classmethod
    def from_model(cls, model: torch.nn.Module, input_size: tuple[int, int], has_visibility: bool, *,
                   device: str = "cpu", batch_size: int = 26, pad_last: bool = False) -> "ReidExtractor":
        """Wrap an in-memory model (e.g. during training or evaluation)."""
        self = cls.__new__(cls)
        self.kind = "custom"
        self.weights = None
        self.device = device
        self.batch_size = int(batch_size)
        self.pad_last = bool(pad_last)
        self._model = model.to(device).eval()
        self.input_size = tuple(input_size)
        self.has_visibility = has_visibility
        self.feature_dim = 512
        self.last_valid = np.zeros(0, dtype=bool)
        self.backend = "torch"
        self.precision = "float32"
        self.graph_digest = None
        self.session = None
        return self

    # ------------------------------------------------------------------ core
    def _forward(self, batch: np.ndarray) -> tuple[torch.Tensor, torch.Tensor | None]:
        import torch
        from torch.nn import functional as F

        from mifkit.reid.data import to_model_input

        with torch.inference_mode():
            out = self.model(to_model_input(batch).to(self.device))
            if self.has_visibility:
                emb, vis = out
            else:
                emb, vis = out, None
            return F.normalize(emb.float(), dim=1), vis

    def _run_onnx(self, batch: np.ndarray, share: int = 0) -> list[np.ndarray]:
        if self.backend == "openvino":  # one request per share
            return self.session.run(to_model_array(batch), share)
        return self.session.run(None, {"crops": to_model_array(batch)})

    def _forward_onnx(self, batch: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """One batch, split into up to `ort_threads` contiguous shares run at once (the caller runs the first).
        A crop's features do not depend on the batch it is in, so the split changes no bit of the result."""
        shares = min(self.ort_threads, len(batch))
        if shares > 1:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(self.ort_threads - 1, thread_name_prefix="mifkit-reid")
                _POOLED.add(self)
            cuts = np.linspace(0, len(batch), shares + 1).round().astype(int)
            pending = [self._pool.submit(self._run_onnx, batch[a:b], share)
                       for share, (a, b) in enumerate(zip(cuts[1:-1], cuts[2:]), start=1)]
            parts = [self._run_onnx(batch[cuts[0]:cuts[1]])] + [job.result() for job in pending]
            out = [np.concatenate([part[k] for part in parts]) for k in range(len(parts[0]))]
        else:
            out = self._run_onnx(batch)
        emb = out[0].astype(np.float32, copy=False)
        # F.normalize's rule: divide by max(norm, 1e-12)
        emb = emb / np.maximum(np.linalg.norm(emb, axis=1, keepdims=True), np.float32(1e-12))
        return emb, (out[1] if self.has_visibility else None)

    def embed_resized(self, crops: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Embed crops already resized to the model input: (N, H, W, 3) uint8 BGR."""
        forward = self._forward_onnx if self.session is not None else self._forward_numpy
        n, bs = crops.shape[0], self.batch_size
        if 0 < n <= bs and not (self.pad_last and n < bs):  # one batch as it is: no copy into the output
            feats, vis = forward(crops)
            return feats, (None if vis is None else vis.astype(np.float32, copy=False))
        feats = np.zeros((n, self.feature_dim), dtype=np.float32)
        vis = np.zeros(n, dtype=np.float32) if self.has_visibility else None
        for start in range(0, n, bs):
            chunk = crops[start:start + bs]
            m = chunk.shape[0]
            if self.pad_last and m < bs:
                chunk = np.concatenate([chunk, np.zeros((bs - m,) + chunk.shape[1:], dtype=chunk.dtype)])
            f, v = forward(chunk)
            feats[start:start + m] = f[:m]
            if vis is not None and v is not None:
                vis[start:start + m] = v[:m]
        return feats, vis

    def _forward_numpy(self, batch: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        f, v = self._forward(batch)
        return f.cpu().numpy(), (None if v is None else v.float().cpu().numpy())

    def resize(self, crops: list[np.ndarray]) -> np.ndarray:
        h, w = self.input_size
        out = np.empty((len(crops), h, w, 3), dtype=np.uint8)
        for i, c in enumerate(crops):
            interp = cv2.INTER_AREA if c.shape[0] > h else cv2.INTER_LINEAR
            out[i] = cv2.resize(c, (w, h), interpolation=interp)
        return out

    def embed_crops(self, crops: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray | None]:
        """Embed a list of BGR crops of any size."""
        return self.embed_resized(self.resize(crops))

    def embed(self, frame_bgr: np.ndarray, boxes_tlbr) -> tuple[np.ndarray, np.ndarray | None]:
        """Features (N, 512) float32 and visibility (N,) float32 (None for OSNet) of the boxes in a frame."""
        frame = np.asarray(frame_bgr)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise MifkitError(f"frame must be (H, W, 3) uint8 BGR, got {frame.shape} {frame.dtype}", key="frame")
        boxes = np.asarray(boxes_tlbr, dtype=np.float64)
        if boxes.size == 0:
            self.last_valid = np.zeros(0, dtype=bool)
            return (np.zeros((0, self.feature_dim), np.float32),
                    np.zeros(0, np.float32) if self.has_visibility else None)
        if boxes.ndim != 2 or boxes.shape[1] != 4:
            raise MifkitError(f"boxes must be (N, 4) x1,y1,x2,y2, got {boxes.shape}", key="boxes")
        H, W = frame.shape[:2]
        win, valid = _clip_boxes(boxes, W, H)
        n = len(boxes)
        feats = np.zeros((n, self.feature_dim), dtype=np.float32)
        vis = np.zeros(n, dtype=np.float32) if self.has_visibility else None
        idx = np.flatnonzero(valid)
        if idx.size:
            crops = [frame[win[i, 1]:win[i, 3], win[i, 0]:win[i, 2]] for i in idx]
            f, v = self.embed_crops(crops)
            feats[idx] = f
            if vis is not None:
                vis[idx] = v
        self.last_valid = valid
        return feats, vis


def batched_embed(model: torch.nn.Module, crops: list[np.ndarray], input_size: tuple[int, int],
                  has_visibility: bool, batch_size: int = 64, device: str = "cpu", flip_average: bool = False,
                  progress: bool = False, desc: str = "embed") -> tuple[np.ndarray, np.ndarray | None]:
    """Embed many crops (evaluation, teacher features): optional horizontal-flip averaging, tqdm bar."""
    ex = ReidExtractor.from_model(model, input_size, has_visibility, device=device, batch_size=batch_size)
    n = len(crops)
    feats = np.zeros((n, 512), dtype=np.float32)
    vis = np.zeros(n, dtype=np.float32) if has_visibility else None
    chunk = max(batch_size * 8, 256)
    rng = range(0, n, chunk)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n, desc=desc, unit="crop", leave=False, mininterval=2.0)
    for s in rng:
        resized = ex.resize(crops[s:s + chunk])
        f, v = ex.embed_resized(resized)
        if flip_average:
            f2, v2 = ex.embed_resized(np.ascontiguousarray(resized[:, :, ::-1]))
            f = f + f2
            f /= np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-12)
            if v is not None:
                v = 0.5 * (v + v2)
        feats[s:s + len(f)] = f
        if vis is not None:
            vis[s:s + len(f)] = v
        if bar is not None:
            bar.update(len(f))
    if bar is not None:
        bar.close()
    return feats, vis

