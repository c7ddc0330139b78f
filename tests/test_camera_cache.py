"""Camera motion computed from images is cached to --camera-motion DIR and read back on the next run."""

from __future__ import annotations

import shutil

from conftest import ROOT

TUD = ROOT / "examples" / "data" / "TUD-Campus"
FRAMES = 12


def short_sequence(tmp_path):
    seq = tmp_path / "TUD-Campus-short"
    (seq / "img1").mkdir(parents=True)
    (seq / "det").mkdir()
    text = (TUD / "seqinfo.ini").read_text().replace("seqLength=71", f"seqLength={FRAMES}")
    (seq / "seqinfo.ini").write_text(text.replace("name=TUD-Campus", "name=TUD-Campus-short"))
    rows = [r for r in (TUD / "det" / "det.txt").read_text().splitlines() if int(r.split(",")[0]) <= FRAMES]
    (seq / "det" / "det.txt").write_text("\n".join(rows) + "\n")
    for f in range(1, FRAMES + 1):
        shutil.copy(TUD / "img1" / f"{f:06d}.jpg", seq / "img1")
    return seq


def test_ecc_warps_are_cached_and_reused(cli, tmp_path):
    seq = short_sequence(tmp_path)
    cache = tmp_path / "gmc"
    cache.mkdir()
    pipeline = ROOT / "pipelines" / "kalman_ecc.yaml"
    args = ("run", pipeline, "--data", seq, "--set", "camera.use=ecc", "--camera-motion", cache, "--quiet")
    code, first, _ = cli(*args, "--out", tmp_path / "a")
    assert code == 0
    cached = cache / "GMC-TUD-Campus-short.txt"
    lines = cached.read_text().splitlines()
    assert len(lines) == FRAMES and lines[0].split("\t")[:7] == ["0", "1.000000", "0.000000", "0.000000",
                                                                  "0.000000", "1.000000", "0.000000"]
    assert f"camera.ecc_calls: {FRAMES}" in first
    before = cached.stat().st_mtime_ns
    code, second, _ = cli(*args, "--out", tmp_path / "b")
    assert code == 0
    assert "camera.ecc_calls" not in second or "camera.ecc_calls: 0" in second  # nothing recomputed
    assert cached.stat().st_mtime_ns == before
    result = "TUD-Campus-short.txt"
    assert (tmp_path / "a" / result).read_bytes() == (tmp_path / "b" / result).read_bytes()


def test_motion_with_camera_needs_images_or_files(cli, tmp_path):
    from conftest import MINI_SEQ

    code, _, err = cli("run", ROOT / "pipelines" / "mi.yaml", "--data", MINI_SEQ, "--out", tmp_path, "--quiet")
    assert code == 2 and "camera" in err and "--camera-motion" in err
