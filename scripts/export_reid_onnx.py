"""Build the float32 ONNX graph of the packaged OSNet x0.25 that the onnxruntime backend runs
(mifkit/reid/packaged.py): torch's exporter, the same call as an in-memory export.

    python scripts/export_reid_onnx.py --out DIR

Writes DIR/osnet_x0_25_msmt17_float32.onnx and its .json sidecar; copy both into mifkit/weights/ to
ship them. The same weights and torch version give the same bytes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mifkit.errors import MifkitError


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="output folder")
    args = ap.parse_args(argv)
    from mifkit.reid.packaged import build_float32

    try:
        graph, info = build_float32(args.out)
    except MifkitError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {graph} and {info}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
