"""Apply 21 hand-made plausible bugs, one at a time, to a copy of the repo and check the tests catch each.

    .venv/bin/python scripts/mutations.py            # all 21, prints a table
    .venv/bin/python scripts/mutations.py 3 7        # some of them (by number)

The first eight are the bugs of issue 15 that once passed the whole suite; the next six are further
one-token bugs in the same modules; the last seven are in the tracker's use of a refine stage (issue
14). Each mutation is an exact text replacement that must match once (else the row says `not
applied`: the code moved, update the mutation). The working tree is
never touched: the repo (tracked and untracked files, as `git ls-files` sees them) is copied to a
temporary folder, and the relevant tests run there with that copy first on the import path.
Exit status 1 when a mutation survives or does not apply.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

LIFECYCLE = "plugins/mifkit_plugins/lifecycle.py"
KALMAN = "plugins/mifkit_plugins/motion/kalman.py"
APPEARANCE = "plugins/mifkit_plugins/appearance.py"
MIFT = "plugins/mifkit_plugins/association_appearance.py"
MIF = "plugins/mifkit_plugins/association.py"
ATOMIC = "mifkit/io/atomic.py"
GEOMETRY = "mifkit/geometry.py"
TRACKER = "mifkit/tracker.py"
BOUNDARIES = "tests/test_boundaries.py"
REFINE_TESTS = "tests/test_refine.py"
ATOMIC_TESTS = "tests/test_atomic.py"


@dataclass(frozen=True)
class Mutation:
    name: str
    file: str
    old: str
    new: str
    tests: tuple[str, ...]


MUTATIONS = [
    # --- the eight that passed the suite (issue 15)
    Mutation("Ic 'image': width and height swapped", KALMAN,
             "float(self.sequence.width), float(self.sequence.height)",
             "float(self.sequence.height), float(self.sequence.width)", (BOUNDARIES, "tests/test_motion_kalman.py")),
    Mutation("ic_gain ignored", KALMAN, "return min(p.ic_gain * ic, p.ic_max)", "return min(ic, p.ic_max)",
             (BOUNDARIES, "tests/test_motion_kalman.py")),
    Mutation("fusion: abs dropped on the aspect difference", APPEARANCE,
             "np.abs(np.log(aspect)[:, None] - np.log(state[\"aspect\"][t]))",
             "(np.log(aspect)[:, None] - np.log(state[\"aspect\"][t]))", (BOUNDARIES, "tests/test_appearance.py")),
    Mutation("appearance gate <= -> <", MIFT, "allowed &= d_a <= p.appearance_gate",
             "allowed &= d_a < p.appearance_gate",
             (BOUNDARIES, "tests/test_appearance_association.py")),
    Mutation("atomic writer: .part cleanup deleted", ATOMIC, "            os.unlink(tmp)\n", "            pass\n",
             (ATOMIC_TESTS, "tests/test_io.py")),
    Mutation("atomic writer: plain write_bytes", ATOMIC,
             "def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:\n",
             "def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:\n"
             "    Path(path).parent.mkdir(parents=True, exist_ok=True)\n"
             "    Path(path).write_bytes(data)\n"
             "    return Path(path)\n", (ATOMIC_TESTS, "tests/test_io.py")),
    Mutation("max_age boundary moved by one", LIFECYCLE, "tracks.time_since_update <= self.params.max_age",
             "tracks.time_since_update < self.params.max_age", (BOUNDARIES, "tests/test_lifecycle_motion.py")),
    Mutation("tentative missed tracks not pruned", LIFECYCLE, "self.params.max_age) & ~tentative_missed",
             "self.params.max_age)", (BOUNDARIES, "tests/test_lifecycle_motion.py")),
    # --- six more in the same modules
    Mutation("pair IoU: intersection not taken off the union", GEOMETRY, "    union -= inter\n", "",
             (BOUNDARIES, "tests/test_blocking.py")),
    Mutation("NMS suppresses at IoU == threshold (> -> >=)", GEOMETRY, "iou[i, i + 1:] > iou_threshold",
             "iou[i, i + 1:] >= iou_threshold", (BOUNDARIES, "tests/test_runner.py")),
    Mutation("finalize drops trajectories of exactly min_length rows", LIFECYCLE,
             "counts >= self.params.min_length", "counts > self.params.min_length",
             (BOUNDARIES, "tests/test_lifecycle_motion.py")),
    Mutation("interpolation leaves gaps of exactly max_gap open", LIFECYCLE, "(missing <= max_gap)",
             "(missing < max_gap)", (BOUNDARIES, "tests/test_lifecycle_motion.py")),
    Mutation("mift: time gap off by one (w = miss_rate ** time_since_update)", MIFT,
             "time_since_update[problem.candidates.track_idx] - 1",
             "time_since_update[problem.candidates.track_idx]", (BOUNDARIES, "tests/test_appearance_association.py")),
    Mutation("mif: Mahalanobis gate <= -> <", MIF, "allowed &= (md <= gate) | ", "allowed &= (md < gate) | ",
             (BOUNDARIES, "tests/test_association_mif.py")),
    # --- the tracker's refine policy (births scored by the head, carrying)
    Mutation("refine: vouch at the score (>= -> >)", TRACKER, "sure = person >= policy.vouch_score",
             "sure = person > policy.vouch_score", (REFINE_TESTS,)),
    Mutation("refine: veto at the score (>= -> >)", TRACKER, "keep = person >= policy.veto_score",
             "keep = person > policy.veto_score", (REFINE_TESTS,)),
    Mutation("refine: duplicate test at vouch_max_iou (<= -> <)", TRACKER,
             "        <= policy.vouch_max_iou\n", "        < policy.vouch_max_iou\n",
             (REFINE_TESTS,)),
    Mutation("refine: duplicates of the frame's stronger boxes not tested", TRACKER,
             "stronger = dets.scores[None, :] > dets.scores[cand][:, None]",
             "stronger = np.zeros((len(cand), len(dets.scores)), dtype=bool)",
             (REFINE_TESTS,)),
    Mutation("refine: part test at vouch_max_cover (<= -> <)", TRACKER,
             "        <= policy.vouch_max_cover\n", "        < policy.vouch_max_cover\n", (REFINE_TESTS,)),
    Mutation("refine: part test against the detections only", TRACKER,
             "ok &= np.where(stronger, cover_matrix(dets.boxes[cand], others), 0.0)",
             "ok &= np.where(stronger[:, :len(dets.boxes)], cover_matrix(dets.boxes[cand], dets.boxes), 0.0)",
             (REFINE_TESTS,)),
    Mutation("refine: max_carry off by one (< -> <=)", TRACKER,
             'store.core["carried"][carried] < policy.max_carry', 'store.core["carried"][carried] <= policy.max_carry',
             (REFINE_TESTS,)),
    Mutation("refine: a detection match does not reset the carry count", TRACKER,
             '                store.core["carried"][m_rows] = 0\n', "                pass\n", (REFINE_TESTS,)),
    Mutation("refine: the carry occlusion test ignored", TRACKER, "<= policy.carry_max_iou]", "<= 1.0]",
             (REFINE_TESTS,)),
    Mutation("refine: regressed detections not used", TRACKER,
             "            dets = Detections(refined_boxes, dets.scores)\n", "            pass\n", (REFINE_TESTS,)),
    Mutation("refine: births re-score the regressed detections", TRACKER,
             "None if det_person is None else det_person[free])", "None)", (REFINE_TESTS,)),
    # --- training pairs from the detector's own boxes
    Mutation("refine data: detector positives at IoU > 0.5 (>= -> >)", "mifkit/refine/data.py",
             "label[visible & (best_iou >= cfg.positive_iou)] = POSITIVE",
             "label[visible & (best_iou > cfg.positive_iou)] = POSITIVE", (REFINE_TESTS,)),
    Mutation("refine data: detections on occluded people not negatives", "mifkit/refine/data.py",
             "        label[~visible & (best_iou >= cfg.positive_iou)] = NEGATIVE\n", "", (REFINE_TESTS,)),
    Mutation("refine data: parts of people kept when they overlap a gt box by 0.3", "mifkit/refine/data.py",
             "keep = _clear(cand, every, cfg)", "keep = np.ones(k, dtype=bool)", (REFINE_TESTS,)),
]


def copy_tree(dst: Path) -> None:
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT, check=True,
                           capture_output=True).stdout.decode().split("\0")
    for rel in filter(None, files):
        src = ROOT / rel
        if src.is_file() or src.is_symlink():
            (dst / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / rel, follow_symlinks=False)


def run_tests(copy: Path, tests: tuple[str, ...]) -> int:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(copy), str(copy / "plugins")]))
    existing = [t for t in tests if (copy / t).exists()]
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", *existing],
                          cwd=copy, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).returncode


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("numbers", nargs="*", type=int, help="mutations to apply (1-based; default all)")
    args = parser.parse_args(argv)
    chosen = args.numbers or list(range(1, len(MUTATIONS) + 1))
    bad = 0
    with tempfile.TemporaryDirectory(prefix="mifkit-mutations-") as tmp:
        copy = Path(tmp) / "repo"
        copy_tree(copy)
        clean = {t for m in MUTATIONS for t in m.tests}
        if run_tests(copy, tuple(sorted(clean))) != 0:
            print("the selected tests fail without any mutation: fix them first")
            return 1
        print(f"{'#':>2}  {'mutation':<64} {'file':<50} {'tests run':<60} caught")
        for number in chosen:
            m = MUTATIONS[number - 1]
            path = copy / m.file
            original = path.read_text(encoding="utf-8")
            if original.count(m.old) != 1:
                status = "not applied"
                bad += 1
            else:
                path.write_text(original.replace(m.old, m.new), encoding="utf-8")
                start = time.time()
                code = run_tests(copy, m.tests)
                path.write_text(original, encoding="utf-8")
                status = f"yes ({time.time() - start:.0f} s)" if code != 0 else "NO"
                bad += code == 0
            tests = " ".join(Path(t).name for t in m.tests)
            print(f"{number:>2}  {m.name:<64} {m.file:<50} {tests:<60} {status}", flush=True)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
