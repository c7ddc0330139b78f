"""ReID stages on the bundled TUD-Campus images, and a short real run of the MIFT pipelines."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from mifkit.errors import MifkitError
from mifkit.io.mot import ImageLoader, read_detections, read_seqinfo
from mifkit.stages import Detections, Frame
from mifkit_plugins import reid as reid_mod
from mifkit_plugins.reid import MIFNetReID, OSNetReID, ReIDParams

ROOT = Path(__file__).resolve().parents[1]
CAMPUS = ROOT / "examples" / "data" / "TUD-Campus"
PIPELINES = ROOT / "pipelines"


def trimmed_campus(dst: Path, frames: int) -> Path:
    """A copy of the bundled TUD-Campus cut to its first `frames` frames."""
    seq = dst / "TUD-Campus"
    (seq / "img1").mkdir(parents=True)
    (seq / "det").mkdir()
    (seq / "gt").mkdir()
    for f in range(1, frames + 1):
        shutil.copy(CAMPUS / "img1" / f"{f:06d}.jpg", seq / "img1")
    for sub in ("det/det.txt", "gt/gt.txt"):
        lines = (CAMPUS / sub).read_text().splitlines()
        (seq / sub).write_text("".join(l + "\n" for l in lines if int(float(l.split(",")[0])) <= frames))
    ini = (CAMPUS / "seqinfo.ini").read_text().replace("seqLength=71", f"seqLength={frames}")
    (seq / "seqinfo.ini").write_text(ini)
    return seq


@pytest.fixture(scope="module")
def campus_frame():
    info = read_seqinfo(CAMPUS)
    table = read_detections(CAMPUS / "det" / "det.txt", info)
    sel = table.frames == 1
    dets = Detections(table.boxes[sel], table.scores[sel])
    return info, Frame(1, info, ImageLoader(info)), dets


def test_osnet_embeds_every_detection_unit_norm(campus_frame):
    info, frame, dets = campus_frame
    stage = OSNetReID(ReIDParams(num_threads=1), info)
    emb = stage.embed(frame, dets)
    assert emb.features.shape == (len(dets), 512) and emb.features.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(emb.features, axis=1), 1.0, atol=1e-5)
    assert emb.visibility is None
    # different people look different, the same crop looks the same
    sim = emb.features @ emb.features.T
    assert sim[~np.eye(len(dets), dtype=bool)].max() < 0.999
    assert stage.stats()["crops"] == len(dets)


def test_models_are_cached_per_process_not_per_stage(campus_frame):
    info, frame, dets = campus_frame
    dets = Detections(dets.boxes[:3], dets.scores[:3])
    a = OSNetReID(ReIDParams(num_threads=1), info)
    b = OSNetReID(ReIDParams(num_threads=1), info)
    c = OSNetReID(ReIDParams(batch_size=2, num_threads=1), info)
    assert a.extractor is b.extractor
    assert c.extractor is not a.extractor and c.extractor.batch_size == 2
    # the batch size does not change the features (eval-mode BatchNorm)
    np.testing.assert_allclose(a.embed(frame, dets).features, c.embed(frame, dets).features, atol=1e-5)


def test_mifnet_stage_reads_the_weights_param_and_returns_visibility(tmp_path, campus_frame):
    torch = pytest.importorskip("torch")
    from mifkit.reid.checkpoint import save_checkpoint
    from mifkit.reid.mifnet import MIFNet, MIFNetConfig

    info, frame, dets = campus_frame
    torch.manual_seed(0)
    path = save_checkpoint(tmp_path / "random.pt", MIFNet(MIFNetConfig()).eval())
    stage = MIFNetReID(ReIDParams(weights=str(path), num_threads=1), info)
    emb = stage.embed(frame, dets)
    assert emb.features.shape == (len(dets), 512)
    np.testing.assert_allclose(np.linalg.norm(emb.features, axis=1), 1.0, atol=1e-5)
    assert emb.visibility is not None and emb.visibility.shape == (len(dets),)
    assert ((emb.visibility >= 0) & (emb.visibility <= 1)).all()
    with pytest.raises(MifkitError):
        MIFNetReID(ReIDParams(weights=str(tmp_path / "missing.pt")), info)


def test_bad_input_size_is_a_user_error_found_by_validation():
    """Found while the pipeline is validated (so `mifkit show` reports it), not by the constructor."""
    from mifkit.config import resolve_pipeline
    from mifkit.plugins import build_registry

    with pytest.raises(MifkitError, match="input_size"):
        OSNetReID.check(ReIDParams(input_size=(8, 4)))
    OSNetReID.check(ReIDParams(input_size=(16, 16)))
    with pytest.raises(MifkitError, match="at least 16 x 16") as err:
        resolve_pipeline("mift", build_registry(), ["reid.params.input_size=[8, 4]"])
    assert err.value.key == "reid.params.input_size"


def test_mift_pipelines_track_a_short_real_sequence(cli, tmp_path):
    data = trimmed_campus(tmp_path / "data", 20).parent
    for name in ("mift", "mift_mi"):
        code, out, err = cli("run", PIPELINES / f"{name}.yaml", "--data", data, "--out", tmp_path / name, "--quiet")
        assert code == 0, err
        rows = np.loadtxt(tmp_path / name / "TUD-Campus.txt", delimiter=",", ndmin=2)
        assert len(rows) > 20 and rows[:, 0].max() <= 20
        assert "frames/s" in out + err
    code, out, err = cli("eval", tmp_path / "mift", "--gt", data)
    assert code == 0, err
    assert "IDF1" in out


def test_extractor_cache_can_be_cleared():
    reid_mod.get_extractor("osnet", None, "cpu", 26)
    assert reid_mod._CACHE
    reid_mod.clear_cache()
    assert not reid_mod._CACHE
