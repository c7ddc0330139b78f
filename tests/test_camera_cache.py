"""Camera motion computed from images is cached to --camera-motion DIR and read back on the next run."""

from __future__ import annotations

import shutil

from helpers import ROOT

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


def test_motion_without_camera_information_assumes_a_static_camera(cli, tmp_path):
    """mi.yaml on detections alone (no images, no camera-motion file): identity warps and one notice."""
    from helpers import MINI_SEQ

    code, out, err = cli("run", ROOT / "pipelines" / "mi.yaml", "--data", MINI_SEQ, "--out", tmp_path / "a",
                         "--quiet")
    assert code == 0, err
    assert "camera_motion.static_assumed: 1" in out and "camera.identity_warps:" in out
    notices = [line for line in err.splitlines() if line.startswith("notice:")]
    assert len(notices) == 1 and "static camera assumed" in notices[0], err
    # the same as giving identity warps explicitly through a camera-motion file
    gmc = tmp_path / "gmc"
    gmc.mkdir()
    length = int(next(line for line in (MINI_SEQ / "seqinfo.ini").read_text().splitlines()
                      if line.startswith("seqLength=")).split("=")[1])
    (gmc / f"GMC-{MINI_SEQ.name}.txt").write_text(
        "".join(f"{i}\t1.0\t0.0\t0.0\t0.0\t1.0\t0.0\n" for i in range(length)))
    code, out, err = cli("run", ROOT / "pipelines" / "mi.yaml", "--data", MINI_SEQ, "--out", tmp_path / "b",
                         "--camera-motion", gmc, "--quiet")
    assert code == 0 and "notice:" not in err and "static_assumed" not in out
    name = f"{MINI_SEQ.name}.txt"
    assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


def test_cache_records_its_camera_settings_and_other_settings_recompute(cli, tmp_path):
    import json

    seq = short_sequence(tmp_path)
    cache = tmp_path / "gmc"
    cache.mkdir()
    pipeline = ROOT / "pipelines" / "kalman_ecc.yaml"
    base = ("run", pipeline, "--data", seq, "--set", "camera.use=ecc", "--quiet")
    assert cli(*base, "--camera-motion", cache, "--out", tmp_path / "a")[0] == 0
    record = json.loads((cache / "GMC-TUD-Campus-short.source.json").read_text())
    assert record["use"] == "ecc" and record["params"]["gauss_filt_size"] == 5

    # Other ECC settings: the cached warps are stale, so they are recomputed and replaced.
    other = ("--set", "camera.params.gauss_filt_size=3")
    code, out, _ = cli(*base, *other, "--camera-motion", cache, "--out", tmp_path / "b")
    assert code == 0
    assert f"camera.ecc_calls: {FRAMES}" in out and "camera_motion.stale_cache_recomputed: 1" in out
    record = json.loads((cache / "GMC-TUD-Campus-short.source.json").read_text())
    assert record["params"]["gauss_filt_size"] == 3
    assert cli(*base, *other, "--out", tmp_path / "fresh")[0] == 0  # no cache at all
    result = "TUD-Campus-short.txt"
    assert (tmp_path / "b" / result).read_bytes() == (tmp_path / "fresh" / result).read_bytes()

    # The same settings again: read back, nothing recomputed.
    code, out, _ = cli(*base, *other, "--camera-motion", cache, "--out", tmp_path / "c")
    assert code == 0 and "camera.ecc_calls: 0" in out and "stale" not in out
    assert (tmp_path / "c" / result).read_bytes() == (tmp_path / "fresh" / result).read_bytes()


def test_file_without_a_source_record_is_an_input_used_as_given(cli, tmp_path):
    from mifkit.camera.files import read_camera_motion, write_camera_motion
    import numpy as np

    seq = short_sequence(tmp_path)
    given = tmp_path / "given"
    warps = np.tile(np.eye(2, 3), (FRAMES, 1, 1))
    warps[1:, 0, 2] = 3.0  # a 3 px pan per frame that ECC would not find on these frames
    write_camera_motion(given / "GMC-TUD-Campus-short.txt", warps)
    before = (given / "GMC-TUD-Campus-short.txt").read_bytes()
    code, out, _ = cli("run", ROOT / "pipelines" / "kalman_ecc.yaml", "--data", seq, "--set", "camera.use=ecc",
                       "--camera-motion", given, "--out", tmp_path / "a", "--quiet")
    assert code == 0 and "camera.ecc_calls: 0" in out
    assert (given / "GMC-TUD-Campus-short.txt").read_bytes() == before
    assert not (given / "GMC-TUD-Campus-short.source.json").exists()
    assert np.array_equal(read_camera_motion(given / "GMC-TUD-Campus-short.txt"), warps)


def test_stale_cache_without_images_is_a_clear_error(tmp_path):
    """A camera stage that needs no images (a plugin's, say) cannot recompute a stale cache on a
    sequence without images: the error names the cache and its source record."""
    from helpers import MINI_SEQ
    from mifkit.camera.files import camera_motion_filename, write_camera_motion, write_camera_source
    from mifkit.errors import MifkitError
    from mifkit.io.mot import read_seqinfo
    from mifkit.runner import CameraMotionSource
    import numpy as np
    import pytest

    class ImagelessCamera:
        name, active, params = "imageless", True, None

    info = read_seqinfo(MINI_SEQ)
    cache = tmp_path / "gmc"
    target = cache / camera_motion_filename(info.name)
    write_camera_motion(target, np.tile(np.eye(2, 3), (info.length, 1, 1)))
    write_camera_source(target, {"use": "imageless", "params": {"other": 1}})
    with pytest.raises(MifkitError, match="other camera settings.*source.json"):
        CameraMotionSource(ImagelessCamera(), info, cache, "mi")
    write_camera_source(target, {"use": "imageless", "params": {}})  # the same settings: read back
    assert CameraMotionSource(ImagelessCamera(), info, cache, "mi").cached.shape == (info.length, 2, 3)
