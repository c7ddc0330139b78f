"""Frames/s of `mifkit render` at 640x480 beside plain decoding + encoding, in the same process.

    python benchmarks/render_speed.py [--frames 3000] [--tracks 25] [--repeats 2]

A synthetic 640x480 video (textured, moving, mp4v) and a synthetic result (`--tracks` people on
screen at any time, each living 150 frames, so thousands of ids pass through a long sequence) are
made in a temporary folder. `plain` decodes that video through the same frame source and encodes
every frame to mp4 with cv2's VideoWriter, drawing nothing; `render` is `render_results` (boxes,
ids, 30-centre trails) writing the same kind of mp4. The ratio render / plain is the figure: the
cost of drawing. The resident memory (VmRSS) is sampled while rendering; flat memory means the
samples at 25%, 50%, 75% and 100% of the sequence stay within a few MB of each other.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mifkit.render import render_results  # noqa: E402
from mifkit.sources import open_source  # noqa: E402

W, H = 640, 480


def make_video(path: Path, frames: int) -> None:
    rng = np.random.default_rng(0)
    texture = cv2.GaussianBlur(rng.integers(0, 255, (H, 2 * W, 3), dtype=np.uint8), (0, 0), 3)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (W, H))
    for f in range(frames):
        shift = (3 * f) % W
        writer.write(np.ascontiguousarray(texture[:, shift:shift + W]))
    writer.release()


def make_rows(frames: int, tracks: int, life: int = 150) -> np.ndarray:
    """`tracks` people at a time; person k lives [k * life / tracks, + life) and walks across."""
    rows = []
    n_ids = int(frames * tracks / life) + tracks
    for k in range(n_ids):
        start = int(k * life / tracks) - life + 1
        f = np.arange(max(start, 1), min(start + life, frames + 1))
        if len(f) == 0:
            continue
        t = (f - start) / life
        x = 20 + (W - 80) * (t if k % 2 else 1 - t)
        y = 60 + (k * 37) % (H - 200) + 10 * np.sin(f / 7.0)
        rows.append(np.column_stack([f, np.full(len(f), k + 1), x, y, x + 40, y + 110, np.ones(len(f))]))
    return np.concatenate(rows)


def rss_mb() -> float:
    with open("/proc/self/status", encoding="ascii") as handle:
        for line in handle:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def plain(video: Path, out: Path) -> tuple[int, float]:
    start = time.perf_counter()
    writer = None
    n = 0
    with open_source(video) as source:
        for _, image in source:
            if writer is None:
                writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), 30.0,
                                         (image.shape[1], image.shape[0]))
            writer.write(image)
            n += 1
    writer.release()
    return n, time.perf_counter() - start


def render(video: Path, rows: np.ndarray, out: Path, samples: list) -> float:
    stop = threading.Event()

    def sample() -> None:
        while not stop.is_set():
            samples.append((time.perf_counter(), rss_mb()))
            time.sleep(0.05)

    thread = threading.Thread(target=sample, daemon=True)
    start = time.perf_counter()
    thread.start()
    try:
        render_results(rows, video, out, trail=30, progress=False)
    finally:
        stop.set()
        thread.join()
    return time.perf_counter() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=3000)
    parser.add_argument("--tracks", type=int, default=25)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory(prefix="render-speed-") as tmp:
        tmp = Path(tmp)
        video = tmp / "synthetic.mp4"
        make_video(video, args.frames)
        rows = make_rows(args.frames, args.tracks)
        print(f"{args.frames} frames {W}x{H}, {len(rows)} boxes, {int(rows[:, 1].max())} ids, "
              f"{args.tracks} on screen at a time")
        best_plain = best_render = float("inf")
        rss: list = []
        for _ in range(args.repeats):
            n, seconds = plain(video, tmp / "plain.mp4")
            best_plain = min(best_plain, seconds)
            samples: list = []
            best_render = min(best_render, render(video, rows, tmp / "render.mp4", samples))
            rss = samples
        assert int(cv2.VideoCapture(str(tmp / "render.mp4")).get(cv2.CAP_PROP_FRAME_COUNT)) == args.frames
    fps_plain, fps_render = args.frames / best_plain, args.frames / best_render
    print(f"plain decode+encode  {fps_plain:8.1f} frames/s")
    print(f"render (draw+encode) {fps_render:8.1f} frames/s")
    print(f"ratio render/plain   {fps_render / fps_plain:8.2f}")
    if rss:
        t0, t1 = rss[0][0], rss[-1][0]
        marks = []
        for q in (0.25, 0.5, 0.75, 1.0):
            at = t0 + q * (t1 - t0)
            marks.append(min(rss, key=lambda s: abs(s[0] - at))[1])
        print("RSS during render at 25/50/75/100%: " + " / ".join(f"{m:.1f}" for m in marks)
              + f" MB (spread {max(marks) - min(marks):.1f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
