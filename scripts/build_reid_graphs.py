"""Build the ONNX graphs of the packaged OSNet x0.25 that the ReID stages run (mifkit/reid/packaged.py):
the float32 graph (torch's exporter, the same call as an in-memory export) and, with --market, the int8
one that `reid.params.precision: int8` loads (mifkit/reid/quantize.py).

    python scripts/build_reid_graphs.py --out DIR [--market ../shared/data/market1501]

Writes DIR/osnet_x0_25_msmt17_float32.onnx (and _int8.onnx) with a .json sidecar each; copy them into
mifkit/weights/ to ship them. The same weights, torch and onnxruntime versions give the same bytes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mifkit.errors import MifkitError


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="output folder")
    ap.add_argument("--market", type=Path, help="Market-1501 root (train/<pid>/*.jpg): also build the int8 graph, "
                                                "calibrated on its crops")
    args = ap.parse_args(argv)
    from mifkit.reid.packaged import build_float32
    from mifkit.reid.quantize import build_int8

    try:
        written = [build_float32(args.out)]
        if args.market is not None:
            written.append(build_int8(args.market, args.out))
    except MifkitError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    for graph, info in written:
        print(f"wrote {graph} and {info}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
