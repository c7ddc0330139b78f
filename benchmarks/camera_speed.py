"""Time per frame of the `flow` camera stage against the `ecc` stage (the baseline), in one process.

    python benchmarks/camera_speed.py --data ../shared/data/frames [--sequences ADL-Rundle-6 TUD-Campus] [--frames 60]
                                     [--threads 1]

Both estimators are built as their stages build them (stage defaults, with their guards) and run on the
same decoded frames, alternating frame by frame so that both see the same machine load; the time is the
CPU time of the process during `estimate` (decoding excluded; all OpenCV threads counted), one OpenCV thread
unless `--threads`, and the wall time. Prints CPU ms/frame of each and the ratio flow / ecc per
sequence, and over all sequences the CPU and the wall ratio.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

from mifkit.params import build_params
from mifkit.stages import SequenceInfo
from mifkit_plugins.camera import EccCamera, EccParams, FlowCamera, FlowParams


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="folder of sequences with img1/")
    ap.add_argument("--sequences", nargs="+", default=["ADL-Rundle-6", "TUD-Campus", "MOT16-10-30"])
    ap.add_argument("--frames", type=int, default=60, help="frames per sequence")
    ap.add_argument("--threads", type=int, default=1, help="cv2.setNumThreads (default 1)")
    args = ap.parse_args()
    cv2.setNumThreads(args.threads)
    total = {"ecc": 0.0, "flow": 0.0}
    wall = {"ecc": 0.0, "flow": 0.0}
    n_all = 0
    for name in args.sequences:
        paths = sorted((args.data / name / "img1").glob("*.jpg"))[: args.frames]
        if len(paths) < 2:
            raise SystemExit(f"{args.data / name / 'img1'}: fewer than two frames")
        frames = [cv2.imread(str(p)) for p in paths]
        h, w = frames[0].shape[:2]
        seq = SequenceInfo(name=name, frame_rate=30.0, length=len(frames), width=w, height=h)
        estimators = {"ecc": EccCamera(build_params(EccParams, {}, prefix="camera.params"), seq).ecc,
                      "flow": FlowCamera(build_params(FlowParams, {}, prefix="camera.params"), seq).flow}
        spent = {k: 0.0 for k in estimators}
        empty = np.empty((0, 4))
        for frame in frames:
            for key, est in estimators.items():
                t0, w0 = time.process_time(), time.perf_counter()
                est.estimate(frame, empty)
                spent[key] += time.process_time() - t0
                wall[key] += time.perf_counter() - w0
        for k in spent:
            total[k] += spent[k]
        n_all += len(frames)
        ecc_ms, flow_ms = (1e3 * spent[k] / len(frames) for k in ("ecc", "flow"))
        print(f"{name:16s} {w}x{h} {len(frames):4d} frames  ecc {ecc_ms:6.2f} ms  flow {flow_ms:6.2f} ms  "
              f"flow/ecc {flow_ms / ecc_ms:.2f}")
    print(f"{'all':16s} {n_all:14d} frames  ecc {1e3 * total['ecc'] / n_all:6.2f} ms  "
          f"flow {1e3 * total['flow'] / n_all:6.2f} ms  flow/ecc {total['flow'] / total['ecc']:.2f}  "
          f"(wall: ecc {1e3 * wall['ecc'] / n_all:.2f} ms, flow {1e3 * wall['flow'] / n_all:.2f} ms, "
          f"flow/ecc {wall['flow'] / wall['ecc']:.2f})")


if __name__ == "__main__":
    main()
