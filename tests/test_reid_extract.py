"""Extraction from a frame: clipping, degenerate boxes, batching, determinism."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mifkit.errors import MifkitError
from tests.helpers import reid_frame_and_boxes, small_mifnet_checkpoint
from mifkit.reid.extract import ReidExtractor

DATA = Path(__file__).parent / "data" / "reid"


pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def small_ckpt(tmp_path_factory):
    return small_mifnet_checkpoint(tmp_path_factory.mktemp("ck") / "small.pt", seed=0)


frame_and_boxes = reid_frame_and_boxes


def test_boxes_partly_outside_and_degenerate(small_ckpt):
    frame, boxes = frame_and_boxes()
    H, W = frame.shape[:2]
    ex = ReidExtractor("mifnet", small_ckpt, batch_size=4)
    extra = np.array([
        [-30.0, -20.0, 40.0, 100.0],      # partly outside (top-left)
        [W - 20.0, H - 50.0, W + 60, H + 80],  # partly outside (bottom-right)
        [W + 10.0, 10.0, W + 50.0, 90.0],  # entirely outside -> degenerate
        [50.0, 60.0, 50.0, 120.0],        # zero width -> degenerate
        [np.nan, 0.0, 10.0, 10.0],        # non-finite -> degenerate
    ])
    all_boxes = np.vstack([boxes, extra])
    f, v = ex.embed(frame, all_boxes)
    n = len(all_boxes)
    assert f.shape == (n, 512) and f.dtype == np.float32 and v.shape == (n,) and v.dtype == np.float32
    valid = ex.last_valid
    assert valid.tolist() == [True] * (len(boxes) + 2) + [False] * 3
    np.testing.assert_allclose(np.linalg.norm(f[valid], axis=1), 1.0, atol=1e-5)
    assert np.all(f[~valid] == 0) and np.all(v[~valid] == 0)
    assert np.all((v[valid] >= 0) & (v[valid] <= 1))
    # the clipped box gives the same feature as the in-image part given directly
    f2, _ = ex.embed(frame, np.array([[0.0, 0.0, 40.0, 100.0]]))
    np.testing.assert_allclose(f2[0], f[len(boxes)], atol=1e-6)


def test_batching_padding_and_determinism(small_ckpt):
    frame, boxes = frame_and_boxes()
    boxes = np.vstack([boxes] * 5)  # 30 boxes
    a = ReidExtractor("mifnet", small_ckpt, batch_size=26)
    b = ReidExtractor("mifnet", small_ckpt, batch_size=1)
    c = ReidExtractor("mifnet", small_ckpt, batch_size=26, pad_last=True, num_threads=1)
    fa, va = a.embed(frame, boxes)
    fa2, va2 = a.embed(frame, boxes)
    fb, vb = b.embed(frame, boxes)
    fc, vc = c.embed(frame, boxes)
    assert np.array_equal(fa, fa2) and np.array_equal(va, va2)
    np.testing.assert_allclose(fa, fb, atol=1e-5)
    np.testing.assert_allclose(va, vb, atol=1e-6)
    np.testing.assert_allclose(fa, fc, atol=1e-5)


def test_empty_and_bad_inputs(small_ckpt):
    frame, _ = frame_and_boxes()
    ex = ReidExtractor("mifnet", small_ckpt)
    f, v = ex.embed(frame, np.zeros((0, 4)))
    assert f.shape == (0, 512) and v.shape == (0,)
    with pytest.raises(MifkitError):
        ex.embed(frame, np.zeros((3, 5)))
    with pytest.raises(MifkitError):
        ex.embed(frame.astype(np.float32), np.zeros((1, 4)))
    with pytest.raises(MifkitError):
        ReidExtractor("resnet")
    with pytest.raises(MifkitError):
        ReidExtractor("mifnet", small_ckpt, batch_size=0)
