"""Option paths end to end through the public CLI, each with an outcome it must have (not a range):
`output_box: detection`, `detections.min_height`, mift's Mahalanobis motion cost on real candidates,
`--jobs` over two different sequences, and the ReID teacher cache. (ecc and ego motion over whole
image sequences run in tests/test_regression_values.py.)"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from helpers import MINI_SEQ, ROOT, make_tud_clip

KALMAN = ROOT / "pipelines" / "kalman.yaml"
MIFT_MI = ROOT / "pipelines" / "mift_mi.yaml"
MINI_NAME = "MOT17-09-FRCNN-mini.txt"


def _rows(path: Path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", ndmin=2)


def test_output_box_detection_writes_the_matched_detection_boxes(cli, tmp_path):
    for name, extra in (("state", []), ("det", ["--set", "lifecycle.params.output_box=detection"])):
        assert cli("run", KALMAN, "--data", MINI_SEQ, "--out", tmp_path / name, "--quiet", *extra)[0] == 0
    det = _rows(MINI_SEQ / "det" / "det.txt")
    written = _rows(tmp_path / "det" / MINI_NAME)
    state = _rows(tmp_path / "state" / MINI_NAME)
    assert len(written) > 100
    # every written box is one of that frame's detections (x, y, w, h), with its score
    for row in written:
        same_frame = det[det[:, 0] == row[0]]
        gap = np.abs(same_frame[:, 2:7] - row[2:7]).max(axis=1)
        assert gap.min() < 0.01, f"frame {row[0]:.0f}: box {row[2:6]} is no detection of the frame"
    # the state boxes are the filter's estimates: mostly not any detection
    off = 0
    for row in state:
        same_frame = det[det[:, 0] == row[0]]
        off += np.abs(same_frame[:, 2:6] - row[2:6]).max(axis=1).min() > 0.01
    assert off > len(state) // 2


def test_min_height_equals_removing_the_short_detections_from_the_file(cli, tmp_path):
    det = _rows(MINI_SEQ / "det" / "det.txt")
    limit = float(np.median(det[:, 5]))  # drops about half of the detections
    seqs = tmp_path / "filtered"
    shutil.copytree(MINI_SEQ, seqs / MINI_SEQ.name)
    lines = (MINI_SEQ / "det" / "det.txt").read_text().splitlines(keepends=True)
    kept = [line for line, h in zip(lines, det[:, 5]) if h >= limit]
    assert 0 < len(kept) < len(lines)
    (seqs / MINI_SEQ.name / "det" / "det.txt").write_text("".join(kept))
    assert cli("run", KALMAN, "--data", MINI_SEQ, "--out", tmp_path / "a", "--quiet",
               "--set", f"detections.min_height={limit}")[0] == 0
    assert cli("run", KALMAN, "--data", seqs / MINI_SEQ.name, "--out", tmp_path / "b", "--quiet")[0] == 0
    assert cli("run", KALMAN, "--data", MINI_SEQ, "--out", tmp_path / "c", "--quiet")[0] == 0
    a = (tmp_path / "a" / MINI_NAME).read_bytes()
    assert a == (tmp_path / "b" / MINI_NAME).read_bytes()
    assert a != (tmp_path / "c" / MINI_NAME).read_bytes()
    assert _rows(tmp_path / "a" / MINI_NAME)[:, 5].min() >= limit - 30  # boxes from tall detections only


def test_mift_mahalanobis_motion_cost_on_real_candidates(cli, tmp_path, monkeypatch):
    from mifkit_plugins.association_appearance import MiftAssociation

    clip = make_tud_clip(tmp_path / "data")
    seen = {"frames": 0, "pairs": 0}
    real = MiftAssociation.associate

    def spy(self, problem):
        if self.params.motion_cost == "mahalanobis" and problem.motion_distance is not None:
            seen["frames"] += len(problem.candidates) > 0
            seen["pairs"] += len(problem.candidates)
        return real(self, problem)

    monkeypatch.setattr(MiftAssociation, "associate", spy)
    outs = {}
    for cost in ("iou", "mahalanobis"):
        out = tmp_path / cost
        assert cli("run", MIFT_MI, "--data", clip, "--out", out, "--quiet",
                   "--set", f"association.params.motion_cost={cost}")[0] == 0
        outs[cost] = (out / "TUD-Campus.txt").read_bytes()
    assert seen["frames"] >= 30 and seen["pairs"] > seen["frames"]
    assert outs["mahalanobis"] != outs["iou"]
    assert len(_rows(tmp_path / "mahalanobis" / "TUD-Campus.txt")) > 50


def test_jobs_over_two_different_sequences_give_each_its_own_bytes(cli, tmp_path):
    seqs = tmp_path / "seqs"
    shutil.copytree(MINI_SEQ, seqs / MINI_SEQ.name)
    other = seqs / "MOT17-09-FRCNN-late"
    shutil.copytree(MINI_SEQ, other)
    ini = (other / "seqinfo.ini").read_text().replace("name=MOT17-09-FRCNN-mini", "name=MOT17-09-FRCNN-late")
    (other / "seqinfo.ini").write_text(ini)
    lines = (other / "det" / "det.txt").read_text().splitlines(keepends=True)
    (other / "det" / "det.txt").write_text("".join(l for l in lines if int(l.split(",")[0]) > 20))
    assert cli("run", KALMAN, "--data", seqs, "--out", tmp_path / "one", "--quiet")[0] == 0
    assert cli("run", KALMAN, "--data", seqs, "--out", tmp_path / "two", "--quiet", "--jobs", "2")[0] == 0
    names = sorted(p.name for p in (tmp_path / "two").glob("*.txt"))
    assert names == ["MOT17-09-FRCNN-late.txt", MINI_NAME]
    for name in names:
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes()
    late = _rows(tmp_path / "two" / "MOT17-09-FRCNN-late.txt")
    assert late[:, 0].min() > 20  # the late sequence's own detections, not the other's
    assert (tmp_path / "two" / names[0]).read_bytes() != (tmp_path / "two" / names[1]).read_bytes()
    # and each equals the sequence tracked alone
    assert cli("run", KALMAN, "--data", other, "--out", tmp_path / "alone", "--quiet")[0] == 0
    assert (tmp_path / "alone" / names[0]).read_bytes() == (tmp_path / "two" / names[0]).read_bytes()


def test_teacher_cache_is_reused_and_gives_the_same_features(tmp_path, monkeypatch, torch_one_thread):
    cv2 = pytest.importorskip("cv2")
    from mifkit.reid import osnet, teacher
    from mifkit.reid.data import SampleSet
    from mifkit.reid.extract import ReidExtractor

    crops = sorted((ROOT / "tests" / "data" / "reid" / "crops").glob("*.jpg"))[:4]
    samples = SampleSet()
    for path in crops:
        samples.add(cv2.imread(str(path)), path.stem.split("_")[0], "c1", float("nan"), path.name)
    cache = tmp_path / "teacher.npz"
    plain, mirror = teacher.osnet_features(samples, cache=cache, progress=False)
    assert cache.is_file() and plain.shape == mirror.shape == (4, 512)
    direct, _ = ReidExtractor("osnet").embed_crops([samples.images[0], samples.images[0][:, ::-1].copy()])
    np.testing.assert_allclose(plain[0], direct[0], atol=1e-5)
    np.testing.assert_allclose(mirror[0], direct[1], atol=1e-5)

    def no_model(*args, **kwargs):
        raise AssertionError("the cache should have answered without the model")

    monkeypatch.setattr(osnet, "load_osnet", no_model)
    again_plain, again_mirror = teacher.osnet_features(samples.subset([2, 0]), cache=cache, progress=False)
    np.testing.assert_array_equal(again_plain, plain[[2, 0]])
    np.testing.assert_array_equal(again_mirror, mirror[[2, 0]])
    targets = teacher.distillation_targets(plain, mirror)
    np.testing.assert_allclose(np.linalg.norm(targets, axis=1), 1.0, atol=1e-6)
    expected = (plain[1] + mirror[1]) / np.linalg.norm(plain[1] + mirror[1])
    np.testing.assert_allclose(targets[1], expected, atol=1e-6)
