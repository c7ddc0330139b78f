"""Speed of blocking + motion cost + assignment for the `none`, `iou` and `integral` blocking stages.

    python benchmarks/blocking.py --data ../shared/data [--layout both] [--repeats 9]

For N tracks and N detections, N in {10, 30, 100, 300, 1000, 3000}, on synthetic 1920x1080 frames
built from MOT17 train gt (pedestrians with consider flag 1, the six 1920x1080 sequences), it
times, per frame, exactly what the runner does with each blocking stage:

  blocking  stage.candidates(track_boxes, detections, frame)
  cost      1 - IoU of the candidate pairs (mifkit.geometry.pair_iou), SORT's motion cost
  assign    mifkit.assignment.solve_sparse(..., max_cost=0.7), i.e. IoU >= 0.3

Layouts (the frame is always 1920x1080, the grid 16 x 8):

  mosaic  MOT-like density: k x k real gt frames, each shrunk by 1/k, tiled into the frame, with k
          the smallest that yields N people (then N of them drawn). Every box keeps its real
          neighbours and overlaps, so the candidate counts per track stay MOT-like as N grows; the
          boxes shrink by 1/k (k = 1, 2, 3, 4, 7, 12 for the six N: the gt frames hold 23.5 people
          on average; k grows by one when the drawn tiles hold fewer than N).
  crowd   real MOT17 box sizes at real gt positions (plus jitter), N of them in one frame: far denser
          than any MOT17 frame (<= 52 people) once N >= 100, a stress test where every track has
          hundreds of candidates.

Tracks are jittered copies of the detections (centre +-5 % of the box size, size +-3 %), in
shuffled order. Every stage gets the same frames; stage order rotates between repeats; per frame
each stage is called back to back for >= 5 ms and the median call kept; the tables show the
median over `--repeats` frames. Each run also checks that integral's candidates contain iou's and that
all three stages give matchings of the same total cost (blocking must not change the result).

Prints markdown tables (times in ms; ratios = other stage's time / integral's time) and writes
the plot `docs/figures/blocking_speed.png` (the paper's iou_blocking vs integral_blocking figure).
"""

from __future__ import annotations

import argparse
import configparser
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "plugins"))

from mifkit.assignment import solve_sparse  # noqa: E402
from mifkit.geometry import pair_iou  # noqa: E402
from mifkit.stages import Detections, Frame, SequenceInfo  # noqa: E402
from mifkit_plugins.blocking import (  # noqa: E402
    IntegralBlocking,
    IntegralParams,
    IoUBlocking,
    NoBlocking,
    RegionParams,
)

W, H = 1920, 1080
SIZES = (10, 30, 100, 300, 1000, 3000)
MAX_COST = 0.7
STAGES = ("none", "iou", "integral", "integral_noshare")


# ------------------------------------------------------------------------------------ data

def load_gt_frames(data: Path) -> list[np.ndarray]:
    """Boxes (x1, y1, x2, y2) of the considered pedestrians of every gt frame of the 1920x1080 sequences."""
    train = data / "MOT17" / "train"
    seqs = sorted(p for p in train.glob("MOT17-*-FRCNN") if (p / "gt" / "gt.txt").is_file())
    if not seqs:
        raise SystemExit(f"no MOT17 train gt under {train}; pass --data")
    frames = []
    for seq in seqs:
        ini = configparser.ConfigParser()
        ini.read(seq / "seqinfo.ini")
        if (int(ini["Sequence"]["imWidth"]), int(ini["Sequence"]["imHeight"])) != (W, H):
            continue  # MOT17-05 is 640x480
        gt = np.loadtxt(seq / "gt" / "gt.txt", delimiter=",", ndmin=2)
        gt = gt[(gt[:, 6] == 1) & (gt[:, 7] == 1)]
        gt = gt[np.argsort(gt[:, 0], kind="stable")]
        cut = np.flatnonzero(np.diff(gt[:, 0])) + 1
        for rows in np.split(gt, cut):
            frames.append(np.c_[rows[:, 2:4], rows[:, 2:4] + rows[:, 4:6]])
    return frames


def mosaic(frames: list[np.ndarray], n: int, rng: np.random.Generator) -> np.ndarray:
    mean = float(np.mean([len(f) for f in frames]))
    k = max(1, int(np.ceil(np.sqrt(n / mean))))
    while True:
        tiles = []
        for i in range(k):
            for j in range(k):
                b = frames[rng.integers(len(frames))] / k
                tiles.append(b + np.array([j * W / k, i * H / k] * 2))
        boxes = np.concatenate(tiles)
        if len(boxes) >= n:
            return boxes[np.sort(rng.choice(len(boxes), n, replace=False))]
        k += 1


def crowd(frames: list[np.ndarray], n: int, rng: np.random.Generator) -> np.ndarray:
    pool = np.concatenate(frames)
    sized = pool[rng.integers(len(pool), size=n)]
    wh = sized[:, 2:] - sized[:, :2]
    at = pool[rng.integers(len(pool), size=n)]
    centre = (at[:, :2] + at[:, 2:]) / 2 + rng.normal(0.0, 1.0, (n, 2)) * wh
    return np.c_[centre - wh / 2, centre + wh / 2]


def jittered_tracks(dets: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    wh = dets[:, 2:] - dets[:, :2]
    centre = (dets[:, :2] + dets[:, 2:]) / 2 + rng.uniform(-0.05, 0.05, wh.shape) * wh
    wh = wh * rng.uniform(0.97, 1.03, wh.shape)
    tracks = np.c_[centre - wh / 2, centre + wh / 2]
    return tracks[rng.permutation(len(tracks))]


# ------------------------------------------------------------------------------------ timing

def make_stages(seq: SequenceInfo) -> dict[str, object]:
    return {
        "none": NoBlocking(None, seq),
        "iou": IoUBlocking(RegionParams(), seq),
        "integral": IntegralBlocking(IntegralParams(), seq),
        "integral_noshare": IntegralBlocking(IntegralParams(share_regions=False), seq),
    }


def associate(stage, tracks: np.ndarray, dets: Detections, frame: Frame):
    c = stage.candidates(tracks, dets, frame)
    t1 = time.perf_counter()
    cost = 1.0 - pair_iou(tracks[c.track_idx], dets.boxes[c.det_idx])
    t2 = time.perf_counter()
    rows, cols = solve_sparse(c.n_tracks, c.n_dets, c.track_idx, c.det_idx, cost, MAX_COST)
    return c, cost, rows, cols, t1, t2


def time_stage(stage, tracks, dets, frame, min_time=5e-3):
    """Median per call of (blocking, cost, assign) over back-to-back calls lasting >= min_time."""
    samples = []
    start = time.perf_counter()
    while True:
        t0 = time.perf_counter()
        _, _, _, _, t1, t2 = associate(stage, tracks, dets, frame)
        t3 = time.perf_counter()
        samples.append((t1 - t0, t2 - t1, t3 - t2))
        if t3 - start >= min_time and len(samples) >= 3:
            s = np.array(samples)
            return np.r_[np.median(s, axis=0), np.median(s.sum(axis=1))]


def check(stages, tracks, dets, frame) -> dict[str, float]:
    """Candidate counts, and the guarantees: integral contains iou; all matchings cost the same."""
    out = {}
    keys, objective = {}, {}
    for name in ("none", "iou", "integral", "integral_noshare"):
        c, cost, rows, cols, _, _ = associate(stages[name], tracks, dets, frame)
        keys[name] = c.track_idx * c.n_dets + c.det_idx
        lookup = dict(zip(keys[name].tolist(), cost.tolist())) if len(c) < 3_000_000 else None
        if lookup is not None:
            objective[name] = sum(lookup[k] for k in (rows * c.n_dets + cols).tolist()) - MAX_COST * len(rows)
        out[f"pairs_{name}"] = len(c)
        out[f"matched_{name}"] = len(rows)
    assert np.isin(keys["iou"], keys["integral"]).all(), "integral lost an iou candidate"
    assert np.array_equal(keys["integral"], keys["integral_noshare"]), "region sharing changed the result"
    ref = objective.get("none", objective["iou"])
    for name, value in objective.items():
        assert abs(value - ref) < 1e-6, f"{name} changed the matching cost: {value} vs {ref}"
    return out


def run(frames, layout: str, sizes, repeats: int, seed: int) -> list[dict]:
    rng = np.random.default_rng(seed)
    seq = SequenceInfo(name="synthetic", frame_rate=30, length=1, width=W, height=H)
    frame = Frame(1, seq, None)
    stages = make_stages(seq)
    build = mosaic if layout == "mosaic" else crowd
    results = []
    for n in sizes:
        samples = {name: [] for name in STAGES}
        counts = []
        for rep in range(repeats):
            dets_boxes = build(frames, n, rng)
            tracks = jittered_tracks(dets_boxes, rng)
            dets = Detections(dets_boxes, np.ones(n))
            counts.append(check(stages, tracks, dets, frame))
            order = list(STAGES[rep % len(STAGES):] + STAGES[:rep % len(STAGES)])
            for name in order:
                samples[name].append(time_stage(stages[name], tracks, dets, frame))
        row = {"layout": layout, "n": n}
        for name in STAGES:
            s = np.array(samples[name]) * 1e3
            row[f"{name}_blocking"] = float(np.median(s[:, 0]))
            row[f"{name}_cost"] = float(np.median(s[:, 1]))
            row[f"{name}_assign"] = float(np.median(s[:, 2]))
            row[f"{name}_total"] = float(np.median(s[:, 3]))
            row[f"{name}_blocking_min"] = float(np.min(s[:, 0]))  # least disturbed frame, for the noise
        for key in counts[0]:
            row[key] = float(np.median([c[key] for c in counts]))
        results.append(row)
        print(f"  {layout} N={n}: iou {row['iou_blocking']:.3f} ms, integral {row['integral_blocking']:.3f} ms "
              f"(load {os.getloadavg()[0]:.1f})", file=sys.stderr, flush=True)
    return results


# ------------------------------------------------------------------------------------ margins

def margin_stats(data: Path, gaps=(1, 5, 10, 30)) -> str:
    """How much margin (in box heights) a region needs to still meet the same person k frames later.

    The region is the person's gt box at frame f, left where it is (no motion model at all, so an
    upper bound for a tracker that predicts); needed = max over the four sides of the gap between
    region and the gt box at frame f + k, divided by the height at f.
    """
    lines = ["| sequence | k | share needing > 0 | 99 % | 99.9 % | max |", "|---|---|---|---|---|---|"]
    for seq in sorted((data / "MOT17" / "train").glob("MOT17-*-FRCNN")):
        gt = np.loadtxt(seq / "gt" / "gt.txt", delimiter=",", ndmin=2)
        gt = gt[(gt[:, 6] == 1) & (gt[:, 7] == 1)]
        key = gt[:, 1] * 1_000_000 + gt[:, 0]
        order = np.argsort(key)
        gt, key = gt[order], key[order]
        for k in gaps:
            j = np.searchsorted(key, key + k)
            ok = j < len(key)
            ok[ok] = key[j[ok]] == key[ok] + k
            a, b = gt[ok], gt[j[ok]]
            ax1, ay1, ax2, ay2 = a[:, 2], a[:, 3], a[:, 2] + a[:, 4], a[:, 3] + a[:, 5]
            bx1, by1, bx2, by2 = b[:, 2], b[:, 3], b[:, 2] + b[:, 4], b[:, 3] + b[:, 5]
            gap = np.maximum.reduce([bx1 - ax2, ax1 - bx2, by1 - ay2, ay1 - by2, np.zeros(len(a))])
            need = gap / a[:, 5]
            q = np.quantile(need, [0.99, 0.999]) if len(need) else [np.nan, np.nan]
            lines.append(f"| {seq.name} | {k} | {np.mean(need > 0):.4f} | {q[0]:.2f} | {q[1]:.2f} | "
                         f"{need.max() if len(need) else np.nan:.2f} |")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------ report

def fmt(v: float) -> str:
    return f"{v:.3g}" if v < 100 else f"{v:.0f}"


def table(rows: list[dict]) -> str:
    head = ("| N | cand./track iou | cand./track integral | blocking none | blocking iou | blocking integral "
            "| **iou / integral** | total none | total iou | total integral | **total iou / integral** "
            "| **total none / integral** |")
    lines = [head, "|" + "|".join(["---"] * (head.count("|") - 1)) + "|"]
    for r in rows:
        n = r["n"]
        lines.append("| " + " | ".join([
            str(n), f"{r['pairs_iou'] / n:.1f}", f"{r['pairs_integral'] / n:.1f}",
            fmt(r["none_blocking"]), fmt(r["iou_blocking"]), fmt(r["integral_blocking"]),
            f"**{r['iou_blocking'] / r['integral_blocking']:.2f}x**",
            fmt(r["none_total"]), fmt(r["iou_total"]), fmt(r["integral_total"]),
            f"**{r['iou_total'] / r['integral_total']:.2f}x**",
            f"**{r['none_total'] / r['integral_total']:.2f}x**"]) + " |")
    return "\n".join(lines)


def breakdown(rows: list[dict]) -> str:
    head = ("| N | iou: blocking / cost / assign | integral: blocking / cost / assign | none: blocking / cost / assign "
            "| integral without region sharing: blocking | blocking iou / integral, fastest frames | matched |")
    lines = [head, "|" + "|".join(["---"] * (head.count("|") - 1)) + "|"]
    for r in rows:
        parts = [str(r["n"])]
        for name in ("iou", "integral", "none"):
            parts.append(" / ".join(fmt(r[f"{name}_{k}"]) for k in ("blocking", "cost", "assign")))
        parts.append(fmt(r["integral_noshare_blocking"]))
        if "iou_blocking_min" in r:
            parts.append(f"{fmt(r['iou_blocking_min'])} / {fmt(r['integral_blocking_min'])} = "
                         f"{r['iou_blocking_min'] / r['integral_blocking_min']:.2f}x")
        else:
            parts.append("-")
        parts.append(f"{r['matched_integral']:.0f}")
        lines.append("| " + " | ".join(parts) + " |")
    return "\n".join(lines)


def plot(results: dict[str, list[dict]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    style = {"mosaic": "-", "crowd": ":"}
    colour = {"none": "tab:gray", "iou": "tab:blue", "integral": "tab:red"}
    for layout, rows in results.items():
        n = [r["n"] for r in rows]
        for name in ("iou", "integral"):
            axes[0].plot(n, [r[f"{name}_blocking"] for r in rows], style[layout], marker="o", ms=3,
                         color=colour[name], label=f"{name} ({layout})")
        if layout == "mosaic":
            axes[0].plot(n, [r["integral_noshare_blocking"] for r in rows], "--", lw=0.8, color=colour["integral"],
                         label="integral, no region sharing (mosaic)")
        for name in ("none", "iou", "integral"):
            axes[1].plot(n, [r[f"{name}_total"] for r in rows], style[layout], marker="o", ms=3,
                         color=colour[name], label=f"{name} ({layout})")
    axes[0].set_title("candidate generation")
    axes[1].set_title("blocking + IoU cost + assignment")
    for ax in axes:
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("tracks = detections per frame (N)")
        ax.set_ylabel("ms per frame (median)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("Spatial blocking on synthetic 1920x1080 frames from MOT17 gt (16 x 8 cells)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data",
                    help="folder holding MOT17/train (default: ../shared/data beside the repo)")
    ap.add_argument("--layout", choices=("mosaic", "crowd", "both"), default="both")
    ap.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    ap.add_argument("--repeats", type=int, default=9, help="synthetic frames per N (median over them)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--plot", type=Path, default=REPO / "docs" / "figures" / "blocking_speed.png")
    ap.add_argument("--json", type=Path, default=None, help="also write the raw medians here")
    ap.add_argument("--from-json", type=Path, default=None,
                    help="print the tables and draw the plot from a file written by --json, without timing")
    ap.add_argument("--margins", action="store_true",
                    help="only print the margin statistics from MOT17 gt that chose the default margin")
    args = ap.parse_args(argv)
    if args.margins:
        print(margin_stats(args.data))
        return 0

    if args.from_json:
        results = json.loads(args.from_json.read_text())
    else:
        frames = load_gt_frames(args.data)
        layouts = ("mosaic", "crowd") if args.layout == "both" else (args.layout,)
        results = {}
        for layout in layouts:
            results[layout] = run(frames, layout, args.sizes, args.repeats, args.seed)
        print(f"numpy {np.__version__}, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}; "
              f"{args.repeats} frames per N; times in ms per frame (median); ratios = other / integral\n")
    for layout, rows in results.items():
        print(f"### {layout}\n\n{table(rows)}\n\n{breakdown(rows)}\n")
    plot(results, args.plot)
    print(f"plot: {args.plot}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
