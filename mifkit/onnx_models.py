"""onnxruntime sessions for the stages that run a user's ONNX model (detector `onnx`, refine `onnx`):
one loader, cached per process by (model path, mtime, size, threads), with the same one-line errors."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

from mifkit.errors import MifkitError

ORT_INSTALL = "pip install onnxruntime (or: pip install 'mifkit[onnx]')"

_SESSIONS: dict[tuple[str, int, int, int], Any] = {}
_LOCK = threading.Lock()


def onnx_session(model: Path, threads: int, *, kind: str) -> Any:
    """The CPU inference session of `model`; `kind` ("detector", "refine") words the errors' keys."""
    try:
        import onnxruntime as ort
    except ImportError:
        raise MifkitError(f"the onnx {kind} stage needs onnxruntime, which is not installed: {ORT_INSTALL}",
                          key=f"{kind}.use") from None
    if not model.is_file():
        raise MifkitError("ONNX model not found", file=model, key=f"{kind}.params.model")
    st = model.stat()
    key = (str(model.resolve()), st.st_mtime_ns, st.st_size, threads)
    with _LOCK:
        if key not in _SESSIONS:
            options = ort.SessionOptions()
            options.log_severity_level = 3
            if threads:
                options.intra_op_num_threads = threads
            try:
                _SESSIONS[key] = ort.InferenceSession(str(model), sess_options=options,
                                                      providers=["CPUExecutionProvider"])
            except Exception as err:  # onnxruntime raises its own exception types for unreadable models
                first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
                raise MifkitError(f"not a loadable ONNX model: {first}", file=model) from None
        return _SESSIONS[key]
