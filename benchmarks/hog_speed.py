"""Time the `hog` detector's `window_scores` pipeline against its frozen baseline (`hog_v0.py`).

Both run alternately in this process on the same frames, over the detector's whole image pyramid
(HogParams() defaults), on CPU thread time. Each repeat checks the two gave the same detections.

    .venv/bin/python benchmarks/hog_speed.py --data ../shared/data/frames
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import hog_v0  # noqa: E402  (beside this file)

from mifkit.stages import Frame, SequenceInfo  # noqa: E402
from mifkit_plugins import hog  # noqa: E402
from mifkit_plugins.hog import HogDetector, HogParams  # noqa: E402


def run(image: np.ndarray, scores) -> tuple[float, np.ndarray, np.ndarray]:
    """(thread seconds, boxes, scores) of one detection with `scores` as the window scorer."""
    original = hog.window_scores
    hog.window_scores = scores
    try:
        h, w = image.shape[:2]
        detector = HogDetector(HogParams(), SequenceInfo("bench", 25.0, 1, w, h))
        start = time.thread_time()
        out = detector.detect(Frame(1, detector.sequence, lambda _: image))
        return time.thread_time() - start, out.boxes, out.scores
    finally:
        hog.window_scores = original


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("../shared/data/frames"))
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    sets = {"640x480 (TUD-Campus, 5 frames)": ("TUD-Campus", 5),
            "1920x1080 (ADL-Rundle-6, 2 frames)": ("ADL-Rundle-6", 2)}
    new = hog.window_scores
    for label, (seq, n) in sets.items():
        images = [cv2.imread(str(args.data / seq / "img1" / f"{i:06d}.jpg")) for i in range(1, n + 1)]
        old_ms, new_ms, ratios, diff = [], [], [], 0.0
        for _ in range(args.repeats):
            t_old = t_new = 0.0
            for image in images:
                a = run(image, hog_v0.window_scores)
                b = run(image, new)
                if a[1].shape != b[1].shape:
                    raise SystemExit(f"{label}: {len(a[1])} boxes old, {len(b[1])} new")
                diff = max(diff, float(np.abs(a[1] - b[1]).max(initial=0.0)),
                           float(np.abs(a[2] - b[2]).max(initial=0.0)))
                t_old += a[0]
                t_new += b[0]
            old_ms.append(1e3 * t_old / n)
            new_ms.append(1e3 * t_new / n)
            ratios.append(t_new / t_old)
        if diff > 1e-9:
            raise SystemExit(f"{label}: detections differ by {diff:.3g}")
        print(f"{label}: old {statistics.median(old_ms):.0f} ms/frame, new {statistics.median(new_ms):.0f} "
              f"ms/frame, new/old {statistics.median(ratios):.3f} (median of {args.repeats}; "
              f"max box/score difference {diff:.3g})")


if __name__ == "__main__":
    main()
