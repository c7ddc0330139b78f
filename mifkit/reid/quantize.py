"""OSNet x0.25 in int8 for onnxruntime: built once from the packaged weights and Market-1501 crops,
shipped in `mifkit/weights`, loaded by `ReidExtractor(..., precision="int8")`.

Static QDQ quantisation (onnxruntime.quantization): weights int8 per output channel, activations uint8
with ranges from the 99.99th percentile of `CALIBRATION_CROPS` Market-1501 training crops (drawn with
`CALIBRATION_SEED`). The calibration method was chosen by feature agreement with the float32 model on
Market-1501's `val/` crops, not on any tracking sequence (docs/results.md, "ReID in int8"). The sidecar
JSON records what the file was built from; `mifkit.reid.packaged.packaged_graph_bytes` refuses a file
built from other weights.

    python scripts/build_reid_graphs.py --market ../shared/data/market1501 --out DIR
"""

from __future__ import annotations

import hashlib
import json
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from mifkit.errors import MifkitError
from mifkit.reid.packaged import BUILD_COMMANDS, GRAPHS, INPUT_SIZE, PACKAGED_WEIGHTS

INT8_MODEL, INT8_INFO = GRAPHS["int8"]
CALIBRATION_CROPS = 256
CALIBRATION_SEED = 0
CALIBRATION_PERCENTILE = 99.99
PRECISIONS = ("float32", "int8")


def int8_unsupported(model: str, weights, backend: str, input_size, precision: str) -> tuple[str, str] | None:
    """(key, why) when `precision` cannot be had with these settings, else None: int8 is the packaged
    quantised OSNet, so it needs that model at its own input size on onnxruntime. No torch import: the
    pipeline validation (`mifkit show`) calls it."""
    if precision not in PRECISIONS:
        return "precision", f"expected one of {', '.join(PRECISIONS)}, got {precision!r}"
    if precision == "float32":
        return None
    if model != "osnet":
        return "precision", "int8 exists for the osnet stage only (the packaged OSNet x0.25, quantised)"
    if weights is not None:
        return "weights", "precision int8 runs the packaged quantised OSNet: leave weights null"
    if backend != "onnxruntime":
        return "backend", "precision int8 runs on onnxruntime: set backend: onnxruntime"
    if input_size is not None and tuple(int(v) for v in input_size) != INPUT_SIZE:
        h, w = INPUT_SIZE
        return "input_size", f"precision int8 was quantised at {h}x{w}: leave input_size null"
    return None


def calibration_files(market: Path) -> list[Path]:
    files = sorted((market / "train").glob("*/*.jpg"))
    if len(files) < CALIBRATION_CROPS:
        raise MifkitError(f"expected at least {CALIBRATION_CROPS} crops under train/*/ (Market-1501 layout), "
                          f"found {len(files)}", file=market)
    pick = np.random.default_rng(CALIBRATION_SEED).choice(len(files), CALIBRATION_CROPS, replace=False)
    return [files[i] for i in sorted(pick.tolist())]


def build_int8(market: Path, out_dir: Path) -> tuple[Path, Path]:
    """Write `INT8_MODEL` and `INT8_INFO` to `out_dir` (atomically each); returns their paths."""
    import cv2
    import onnxruntime
    from onnxruntime.quantization import (
        CalibrationDataReader,
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    from mifkit.io.atomic import atomic_write_bytes, atomic_write_text
    from mifkit.reid.extract import export_onnx, to_model_array
    from mifkit.reid.osnet import load_osnet
    from mifkit.reid.packaged import packaged_weights_sha256

    files = calibration_files(market)
    h, w = INPUT_SIZE

    def crops(paths: list[Path]) -> np.ndarray:
        images = []
        for p in paths:
            image = cv2.imread(str(p))
            if image is None:
                raise MifkitError("not a readable image", file=p)
            images.append(cv2.resize(image, (w, h), interpolation=cv2.INTER_LINEAR))
        return to_model_array(np.stack(images))

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self.starts = iter(range(0, len(files), 16))

        def get_next(self) -> dict[str, Any] | None:
            start = next(self.starts, None)
            return None if start is None else {"crops": crops(files[start:start + 16])}

    with tempfile.TemporaryDirectory(prefix="mifkit-quantize-") as tmp:
        fp32, pre, int8 = (Path(tmp) / name for name in ("fp32.onnx", "pre.onnx", "int8.onnx"))
        fp32.write_bytes(export_onnx(load_osnet(None), INPUT_SIZE, has_visibility=False))
        quant_pre_process(str(fp32), str(pre))
        quantize_static(str(pre), str(int8), Reader(), quant_format=QuantFormat.QDQ, per_channel=True,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                        calibrate_method=CalibrationMethod.Percentile,
                        extra_options={"CalibPercentile": CALIBRATION_PERCENTILE})
        data = int8.read_bytes()
    out_dir.mkdir(parents=True, exist_ok=True)
    info = {
        "sha256": hashlib.sha256(data).hexdigest(),
        "source_weights": PACKAGED_WEIGHTS,
        "source_weights_sha256": packaged_weights_sha256(),
        "calibration": {"data": "Market-1501 train/ crops", "crops": CALIBRATION_CROPS, "seed": CALIBRATION_SEED,
                        "method": f"percentile {CALIBRATION_PERCENTILE}", "files_sha256":
                            hashlib.sha256("\n".join(p.name for p in files).encode()).hexdigest()},
        "quantisation": "static QDQ; weights int8 per channel, activations uint8",
        "onnxruntime": onnxruntime.__version__,
        "command": BUILD_COMMANDS["int8"],
    }
    model_path = atomic_write_bytes(out_dir / INT8_MODEL, data)
    info_path = atomic_write_text(out_dir / INT8_INFO, json.dumps(info, indent=2, sort_keys=True) + "\n")
    return model_path, info_path
