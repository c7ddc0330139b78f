"""Compare mifkit's camera motion from images (ECC, or sparse flow with `--camera flow`) with the shared GMC
reference files on real MOT frames.

    python benchmarks/ecc_vs_gmc.py --data ../shared/data [--downscale 2] [--warp-mode euclidean]
    python benchmarks/ecc_vs_gmc.py --data ../shared/data --camera flow [--ransac-threshold 2] [--min-distance 0.01]

For every frame pair it prints how far ECC's warp is from the reference (GMC-MOT17-XX.txt, keypoint-based, see
the data README), then the median/max per sequence and the time per `estimate` call (grayscale conversion +
downscale + ECC; JPEG decoding is timed apart). Columns:

- dt:   |t_ecc - t_ref|, the translation column A[:, 2] (full-resolution px, origin at the top-left pixel).
        A zoom the model cannot express (euclidean has none) shows up here as (s - 1) * distance to the origin.
- dt_c: difference of the displacement of the image centre (px): the translation with the origin moved to
        the centre, so it is not confounded by zoom.
- drot: |rotation_ecc - rotation_ref| in degrees.
- epe:  mean end-point difference (px) of the two warps over a 9x9 grid spanning the image (all effects).

Moving-camera sequences are MOT17-05/10/11/13 and the MOT16 clips MOT16-05/10/11/13-30 (the first 30 frames
of the same videos: reference GMC-MOT17-XX.txt lines 0-29); MOT17-02/04/09 are static (reference near
identity) and the TUD sequences have no GMC file, so their reference is the identity.

Each frame's warp is shown before and after the camera stage's `WarpGuard` (`--guard`, on by default, with
the stage's default bounds): the summary gives the distribution of epe (median / 90th percentile / max) for
the raw ECC estimate (identity where ECC failed, the old behaviour) and the guarded one, how many frames the
guard replaced, and on how many of those the replacement was closer to the reference than ECC's estimate.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mifkit.camera.files import camera_motion_filename, read_camera_motion  # noqa: E402
from mifkit_plugins.camera import (  # noqa: E402
    EccCameraMotion,
    FlowCameraMotion,
    WarpGuard,
    auto_downscale,
    identity_warp,
)

MOVING = ["MOT17-05-FRCNN", "MOT17-10-FRCNN", "MOT17-11-FRCNN", "MOT17-13-FRCNN",
          "MOT16-05-30", "MOT16-10-30", "MOT16-11-30", "MOT16-13-30"]


class RecordingGuard(WarpGuard):
    """The stage's guard, remembering the warp it was given (None: ECC failed) for the comparison."""

    last_input: np.ndarray | None = None

    def __call__(self, A, width, height, prev_boxes, boxes, gain=None):
        self.last_input = A
        return super().__call__(A, width, height, prev_boxes, boxes, gain=gain)


def reference_path(data: Path, seq: str) -> Path:
    """GMC file of a sequence; a MOT16 clip `MOT16-XX-30` uses the MOT17 video's file (same footage)."""
    parts = seq.split("-")
    if parts[0] == "MOT16" and len(parts) == 3:
        return data / "gmc" / "MOTChallenge" / f"GMC-MOT17-{parts[1]}.txt"
    return data / "gmc" / "MOTChallenge" / camera_motion_filename(seq)
STATIC = ["MOT17-02-FRCNN", "MOT17-04-FRCNN", "MOT17-09-FRCNN", "TUD-Campus", "TUD-Stadtmitte"]


def rotation_deg(A: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(A[1, 0] - A[0, 1], A[0, 0] + A[1, 1])))


def compare(A: np.ndarray, R: np.ndarray, width: int, height: int) -> dict[str, float]:
    centre = np.array([(width - 1) / 2, (height - 1) / 2, 1.0])
    xs, ys = np.meshgrid(np.linspace(0, width - 1, 9), np.linspace(0, height - 1, 9))
    grid = np.stack([xs.ravel(), ys.ravel(), np.ones(xs.size)])
    return {
        "dt": float(np.linalg.norm(A[:, 2] - R[:, 2])),
        "dt_c": float(np.linalg.norm(A @ centre - R @ centre)),
        "drot": abs(rotation_deg(A) - rotation_deg(R)),
        "epe": float(np.linalg.norm(A @ grid - R @ grid, axis=0).mean()),
    }


def load_boxes(seq_dir: Path) -> dict[int, np.ndarray]:
    """Public detections per frame as x1, y1, x2, y2 (only used with --mask-boxes)."""
    det = seq_dir / "det" / "det.txt"
    if not det.is_file():
        return {}
    rows = np.loadtxt(det, delimiter=",", ndmin=2)
    out: dict[int, np.ndarray] = {}
    for f in np.unique(rows[:, 0]).astype(int):
        r = rows[rows[:, 0] == f]
        out[f] = np.column_stack([r[:, 2], r[:, 3], r[:, 2] + r[:, 4], r[:, 3] + r[:, 5]])
    return out


def run_sequence(data: Path, seq: str, args: argparse.Namespace) -> dict | None:
    seq_dir = data / "frames" / seq
    images = sorted((seq_dir / "img1").glob("*.jpg"))
    if args.max_frames:
        images = images[: args.max_frames]
    if len(images) < 2:
        print(f"{seq}: fewer than two frames under {seq_dir / 'img1'}, skipped")
        return None
    gmc_path = reference_path(data, seq)
    ref = read_camera_motion(gmc_path) if gmc_path.is_file() else None
    boxes = load_boxes(seq_dir)  # always given: the guard compares them; masked only with --mask-boxes
    if args.guard:
        guard = RecordingGuard(fallback=args.fallback)
    else:  # every check off: failures give the identity, as without a guard
        guard = RecordingGuard(max_scale_change=np.inf, max_anisotropy=np.inf, max_rotation=np.inf,
                               max_translation=np.inf, max_iou_drop=1.0)

    ecc: EccCameraMotion | FlowCameraMotion
    if args.camera == "flow":
        ecc = FlowCameraMotion(downscale=args.downscale, model=args.flow_model, max_corners=args.max_corners,
                               min_distance=args.min_distance, grid=args.grid, ransac_threshold=args.ransac_threshold,
                               mask_boxes=args.mask_boxes, guard=guard)
    else:
        ecc = EccCameraMotion(downscale=args.downscale, warp_mode=args.warp_mode, max_iter=args.max_iter,
                              eps=args.eps, gauss_filt_size=args.gauss_filt_size, mask_boxes=args.mask_boxes,
                              min_correlation=args.min_correlation, guard=guard)
    rows, raw_rows, replaced, ms, cpu_ms, decode_ms = [], [], [], [], [], []
    size = None
    for path in images:
        frame_no = int(path.stem)
        t0 = time.perf_counter()
        frame = cv2.imread(str(path), cv2.IMREAD_COLOR)
        t1, c1 = time.perf_counter(), time.process_time()
        A = ecc.estimate(frame, boxes.get(frame_no))
        t2, c2 = time.perf_counter(), time.process_time()
        size = frame.shape[1], frame.shape[0]
        if frame_no == 1 or ecc.calls == 1:
            continue  # the first call has no previous frame
        decode_ms.append(1e3 * (t1 - t0))
        ms.append(1e3 * (t2 - t1))
        cpu_ms.append(1e3 * (c2 - c1))
        R = ref[frame_no - 1] if ref is not None else identity_warp()
        m = compare(A, R, *size)
        rows.append(m)
        raw = guard.last_input if guard.last_input is not None else identity_warp()
        raw_rows.append(compare(raw, R, *size))
        replaced.append(guard.last_input is None or not np.array_equal(raw, A))
        if not args.quiet:
            last = ecc.last_correlation if isinstance(ecc, EccCameraMotion) else ecc.last_inliers
            cc = "  fail " if last is None else f"{last:6.3f}"
            print(f"{seq:16s} {frame_no:4d}  dt {m['dt']:6.2f}  dt_c {m['dt_c']:6.2f}  drot {m['drot']:6.3f}  "
                  f"epe {m['epe']:6.2f}  cc {cc}  {ms[-1]:6.1f} ms   "
                  f"ecc t=({A[0, 2]:7.2f},{A[1, 2]:7.2f}) rot {rotation_deg(A):6.3f}  "
                  f"ref t=({R[0, 2]:7.2f},{R[1, 2]:7.2f}) rot {rotation_deg(R):6.3f}")
    d = auto_downscale(size[0]) if args.downscale is None else args.downscale
    return {"seq": seq, "size": size, "downscale": d, "ref": "GMC" if ref is not None else "identity",
            "rows": rows, "raw_rows": raw_rows, "replaced": np.array(replaced, dtype=bool), "ms": ms,
            "cpu_ms": cpu_ms, "decode_ms": decode_ms, "failures": ecc.failures, "pairs": ecc.calls - 1}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data",
                   help="the shared data folder (default: ../shared/data relative to the repository)")
    p.add_argument("--sequences", nargs="*", default=MOVING + STATIC)
    p.add_argument("--downscale", type=float, default=None, help="default: automatic (640 -> 2, 1920 -> 4)")
    p.add_argument("--camera", choices=["ecc", "flow"], default="ecc",
                   help="the estimator: ECC (the `ecc` stage) or sparse flow + RANSAC (the `flow` stage)")
    p.add_argument("--flow-model", choices=["similarity", "affine"], default="similarity", help="flow only")
    p.add_argument("--max-corners", type=int, default=1000, help="flow only")
    p.add_argument("--min-distance", type=float, default=0.01, help="flow only: fraction of the working width")
    p.add_argument("--grid", type=int, default=4, help="flow only: corners picked per cell of a grid x grid")
    p.add_argument("--ransac-threshold", type=float, default=2.0, help="flow only: full-resolution px")
    p.add_argument("--warp-mode", default="euclidean", choices=["translation", "euclidean", "affine"])
    p.add_argument("--max-iter", type=int, default=100)
    p.add_argument("--eps", type=float, default=1e-5)
    p.add_argument("--gauss-filt-size", type=int, default=3)
    p.add_argument("--min-correlation", type=float, default=0.7)
    p.add_argument("--mask-boxes", action=argparse.BooleanOptionalAction, default=True,
                   help="mask the public detections (det/det.txt) as the tracker would (default: on)")
    p.add_argument("--guard", action=argparse.BooleanOptionalAction, default=True,
                   help="the camera stage's WarpGuard with its default bounds (default: on)")
    p.add_argument("--fallback", default="identity", choices=["identity", "previous"],
                   help="the guard's warp for a frame it does not trust (default: identity)")
    p.add_argument("--threads", type=int, default=None, help="cv2.setNumThreads (default: OpenCV's choice)")
    p.add_argument("--max-frames", type=int, default=0, help="use at most this many frames per sequence")
    p.add_argument("--quiet", action="store_true", help="only the per-sequence summary")
    args = p.parse_args(argv)
    if args.threads is not None:
        cv2.setNumThreads(args.threads)
    if not (args.data / "frames").is_dir():
        print(f"error: no frames/ folder under {args.data}", file=sys.stderr)
        return 2

    if args.camera == "flow":
        print(f"flow: model={args.flow_model} max_corners={args.max_corners} min_distance={args.min_distance} "
              f"grid={args.grid} ransac_threshold={args.ransac_threshold} px mask_boxes={args.mask_boxes}")
    print(f"ECC: warp_mode={args.warp_mode} downscale={args.downscale or 'auto'} max_iter={args.max_iter} "
          f"eps={args.eps:g} gauss_filt_size={args.gauss_filt_size} mask_boxes={args.mask_boxes} "
          f"min_correlation={args.min_correlation} cv2 {cv2.__version__} threads={cv2.getNumThreads()}")
    results = [r for seq in args.sequences if (r := run_sequence(args.data, seq, args)) is not None]

    print()
    print(f"{'sequence':16s} {'size':>9s} ds {'ref':>8s} pairs fail | {'dt med/max':>12s} | {'dt_c med/max':>12s} | "
          f"{'drot med/max (deg)':>18s} | {'epe med/max':>12s} | wall ms/frame med/mean | cpu ms | decode ms")
    for r in results:
        a = {k: np.array([m[k] for m in r["rows"]]) for k in ("dt", "dt_c", "drot", "epe")}
        w, h = r["size"]
        print(f"{r['seq']:16s} {w:4d}x{h:<4d} {r['downscale']:<2g} {r['ref']:>8s} {r['pairs']:5d} {r['failures']:4d} | "
              f"{np.median(a['dt']):5.2f} /{a['dt'].max():5.2f} | "
              f"{np.median(a['dt_c']):5.2f} /{a['dt_c'].max():5.2f} | "
              f"{np.median(a['drot']):7.3f} /{a['drot'].max():7.3f}   | "
              f"{np.median(a['epe']):5.2f} /{a['epe'].max():5.2f} | "
              f"{np.median(r['ms']):7.1f} /{np.mean(r['ms']):6.1f}       | {np.median(r['cpu_ms']):6.1f} | "
              f"{np.median(r['decode_ms']):6.1f}")
    print()
    print("epe (px) per frame pair, raw ECC (identity where it failed) vs after the guard; 'replaced': frames "
          "the guard did not trust, 'closer': of those, replaced by a warp nearer the reference")
    print(f"{'sequence':16s} {'ref':>8s} pairs | {'raw med / p90 / max':>22s} | {'guarded med / p90 / max':>24s} "
          f"| replaced closer")
    for r in results:
        raw = np.array([m["epe"] for m in r["raw_rows"]])
        out = np.array([m["epe"] for m in r["rows"]])
        rep = r["replaced"]
        print(f"{r['seq']:16s} {r['ref']:>8s} {len(raw):5d} | {np.median(raw):6.2f} / {np.percentile(raw, 90):6.2f} / "
              f"{raw.max():6.2f} | {np.median(out):7.2f} / {np.percentile(out, 90):6.2f} / {out.max():6.2f}  "
              f"| {int(rep.sum()):8d} {int((out[rep] < raw[rep]).sum()):6d}")
    print("wall ms: time per estimate() call (grayscale, downscale, mask, ECC); cpu ms: process CPU time of the "
          "same call, summed over OpenCV's threads (less sensitive to other load); decode: cv2.imread")
    return 0


if __name__ == "__main__":
    sys.exit(main())
