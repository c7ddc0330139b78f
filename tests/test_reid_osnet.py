"""OSNet x0.25: the shipped MSMT17 checkpoint loads strictly and embeds deterministically."""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from mifkit.errors import MifkitError
from mifkit.reid.extract import ReidExtractor
from mifkit.reid.osnet import PACKAGED_SHA256, OSNet, load_osnet, packaged_weights_path

CROPS = sorted((Path(__file__).parent / "data" / "reid" / "crops").glob("*.jpg"))


pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def osnet_extractor():
    return ReidExtractor("osnet")


def _crops():
    return [cv2.imread(str(p)) for p in CROPS]


def test_packaged_file_is_the_published_checkpoint():
    ref = packaged_weights_path()
    assert ref.is_file()
    assert hashlib.sha256(ref.read_bytes()).hexdigest() == PACKAGED_SHA256
    assert (Path(str(ref)).parent / "LICENSE.torchreid").is_file()


def test_strict_load_and_parameter_count():
    model = load_osnet()
    assert not model.training
    assert sum(p.numel() for p in model.parameters()) == 735_897
    state = torch.load(str(packaged_weights_path()), map_location="cpu", weights_only=True)
    assert set(state) == set(model.state_dict())
    for k, v in model.state_dict().items():
        assert torch.equal(v, state[k]), k


def test_strict_load_rejects_a_mismatch(tmp_path):
    state = OSNet(num_classes=5).state_dict()
    del state["conv5.conv.weight"]
    p = tmp_path / "broken.pth"
    torch.save(state, p)
    with pytest.raises(MifkitError):
        load_osnet(p)


def test_features_unit_norm_and_deterministic(osnet_extractor):
    crops = _crops()
    f1, v1 = osnet_extractor.embed_crops(crops)
    f2, _ = osnet_extractor.embed_crops(crops)
    assert v1 is None
    assert f1.shape == (len(crops), 512) and f1.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(f1, axis=1), 1.0, atol=1e-5)
    assert np.array_equal(f1, f2)
    # distinct people give distinct features
    assert np.abs(f1[0] - f1[1]).max() > 1e-3


def test_batch_size_does_not_change_features():
    crops = (_crops() * 3)[:26]  # one full batch of 26
    big = ReidExtractor("osnet", batch_size=26)
    one = ReidExtractor("osnet", batch_size=1)
    padded = ReidExtractor("osnet", batch_size=8, pad_last=True)
    fb, _ = big.embed_crops(crops)
    f1, _ = one.embed_crops(crops[:3])
    fp, _ = padded.embed_crops(crops[:5])  # padded with 3 blank crops
    np.testing.assert_allclose(fb[:3], f1, atol=1e-5)
    np.testing.assert_allclose(fb[:5], fp, atol=1e-5)
