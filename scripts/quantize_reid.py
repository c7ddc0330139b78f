"""Build the int8 OSNet x0.25 that `reid.params.precision: int8` loads (mifkit/reid/quantize.py).

    python scripts/quantize_reid.py --market ../shared/data/market1501 --out DIR

Writes DIR/osnet_x0_25_msmt17_int8.onnx and its .json sidecar; copy both into mifkit/weights/ to ship
them. Same inputs and onnxruntime version give the same bytes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mifkit.errors import MifkitError


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--market", type=Path, required=True, help="Market-1501 root (train/<pid>/*.jpg)")
    ap.add_argument("--out", type=Path, required=True, help="output folder")
    args = ap.parse_args(argv)
    from mifkit.reid.quantize import build_int8

    try:
        model, info = build_int8(args.market, args.out)
    except MifkitError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {model} and {info}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
