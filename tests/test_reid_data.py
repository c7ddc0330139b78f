"""Data: Market names and identity split, MOT gt dialects, crops, augmentation, tensors."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from mifkit.errors import MifkitError
from mifkit.reid.data import (AugmentConfig, augment, crop_box, load_market, load_mot_sequence, market_identities,
                              parse_size, read_mot_gt, split_identities, to_model_input)

CROPS = sorted((Path(__file__).parent / "data" / "reid" / "crops").glob("*.jpg"))


def fake_market(root: Path) -> Path:
    """A Market-1501-shaped folder built from the fixture crops: identity = TUD id, camera = 1 or 2 by frame."""
    for p in CROPS:
        tid, frame = p.stem.split("_")
        cam = 1 if frame == "000001" else 2
        for k, part in enumerate(("train", "train", "val")):
            d = root / part / f"{int(tid):04d}"
            d.mkdir(parents=True, exist_ok=True)
            shutil.copy(p, d / f"{int(tid):04d}_c{cam}s1_{int(frame) * 10 + k:06d}_0{k + 1}.jpg")
    return root


def test_market_loading_and_identity_split(tmp_path):
    root = fake_market(tmp_path / "m")
    ids = market_identities(root)
    assert ids == ["0001", "0002", "0003", "0004", "0005"]
    tr, ev = split_identities(ids, 2, seed=5)
    assert len(ev) == 2 and set(tr) | set(ev) == set(ids) and not set(tr) & set(ev)
    assert split_identities(ids, 2, seed=5) == (tr, ev)
    assert any(split_identities(ids, 2, seed=s)[1] != ev for s in range(6, 12))
    s = load_market(root, ev)
    assert set(s.pids) == {f"market:{p}" for p in ev}
    assert all(c in ("market:c1", "market:c2") for c in s.cams)
    assert all(v == 1.0 for v in s.vis)
    assert s.images[0].shape == (128, 64, 3)
    with pytest.raises(MifkitError):
        split_identities(ids, 5, seed=0)


def test_bad_market_name_is_a_user_error(tmp_path):
    d = tmp_path / "m" / "train" / "0001"
    d.mkdir(parents=True)
    shutil.copy(CROPS[0], d / "nonsense.jpg")
    with pytest.raises(MifkitError):
        load_market(tmp_path / "m")


def _write_seq(root: Path, gt_lines: list[str]) -> Path:
    (root / "gt").mkdir(parents=True)
    (root / "img1").mkdir()
    (root / "gt" / "gt.txt").write_text("\n".join(gt_lines) + "\n")
    img = np.full((120, 160, 3), 90, np.uint8)
    img[:, 40:80] = (10, 200, 30)
    for f in (1, 2):
        cv2.imwrite(str(root / "img1" / f"{f:06d}.jpg"), img)
    return root


def test_mot17_gt_rules(tmp_path):
    seq = _write_seq(tmp_path / "MOT17-XX", [
        "1,1,10,10,30,60,1,1,0.75",   # pedestrian
        "1,2,50,10,30,60,0,1,1.0",    # flag 0: ignored
        "1,3,90,10,30,60,1,7,1.0",    # static person: not a pedestrian
        "2,1,110,50,60,80,1,1,0.3",   # partly outside the image: clipped, more than half inside
        "2,4,150,100,40,60,1,1,0.5",  # mostly outside: skipped
        "2,5,10,10,30,10,1,1,1.0",    # too small
    ])
    rows = read_mot_gt(seq / "gt" / "gt.txt")
    assert [(r[0], r[1]) for r in rows] == [(1, 1), (2, 1), (2, 4), (2, 5)]
    assert rows[0][6] == 0.75
    s = load_mot_sequence(seq, min_height=24)
    assert s.pids == ["MOT17-XX:1", "MOT17-XX:1"]
    assert s.vis == [0.75, 0.3]
    assert s.images[1].shape == (70, 50, 3)  # clipped to the 160x120 image


def test_mot15_gt_has_unknown_visibility(tmp_path):
    seq = _write_seq(tmp_path / "TUD-X", [
        "1,1,10,10,30,60,1,-1,-1,-1",
        "1,2,60,10,30,60,1,4.48,5.50,0",  # world coordinates in columns 8-10, still a pedestrian
    ])
    s = load_mot_sequence(seq)
    assert s.pids == ["TUD-X:1", "TUD-X:2"]
    assert all(np.isnan(v) for v in s.vis)


def test_crop_box_clips_and_rejects_degenerate():
    img = np.arange(10 * 20 * 3, dtype=np.uint8).reshape(10, 20, 3)
    assert crop_box(img, -5, -5, 5, 5).shape == (5, 5, 3)
    assert crop_box(img, 15, 2, 40, 8).shape == (6, 5, 3)
    assert crop_box(img, 25, 2, 40, 8) is None
    assert crop_box(img, 3, 3, 3, 8) is None
    assert crop_box(img, float("nan"), 0, 4, 4) is None


def test_augment_shapes_determinism_and_occlusion_target():
    img = cv2.imread(str(CROPS[0]))
    donor = cv2.imread(str(CROPS[1]))
    cfg = AugmentConfig(occlude_p=1.0, occlude_frac=(0.25, 0.25), occlude_sides=(1, 0, 0, 0))
    a, fa = augment(img, (64, 32), cfg, np.random.default_rng([1, 2, 3]), donor)
    b, fb = augment(img, (64, 32), cfg, np.random.default_rng([1, 2, 3]), donor)
    assert a.shape == (64, 32, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b) and fa == fb == pytest.approx(0.75)
    none = AugmentConfig(occlude_p=0.0)
    _, f = augment(img, (64, 32), none, np.random.default_rng(0))
    assert f == 1.0


def test_to_model_input_normalises_rgb():
    x = np.zeros((2, 4, 2, 3), np.uint8)
    x[..., 2] = 255  # red in BGR
    t = to_model_input(x)
    assert t.shape == (2, 3, 4, 2)
    assert float(t[0, 0, 0, 0]) == pytest.approx((1 - 0.485) / 0.229, rel=1e-5)
    assert float(t[0, 2, 0, 0]) == pytest.approx((0 - 0.406) / 0.225, rel=1e-5)


def test_parse_size():
    assert parse_size("256x64") == (256, 64)
    assert parse_size([128, 64]) == (128, 64)
    for bad in ("64", "100x64", "8x8"):
        with pytest.raises(MifkitError):
            parse_size(bad)
