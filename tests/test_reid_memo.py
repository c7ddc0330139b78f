"""The tests' memos (tests/conftest.py `reid_memo`, `ecc_memo`) give exactly what the model and the
ECC alignment give: the byte-identity and regression tests rely on them to skip repeated work."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mifkit.reid.extract import ReidExtractor


def embed_twice(extractor: ReidExtractor, reid_memo, seed: int):
    """(crops, misses before, first, again): three random crops embedded twice, which is one miss
    and one hit of the memo."""
    crops = np.random.default_rng(seed).integers(0, 256, size=(3, *extractor.input_size, 3), dtype=np.uint8)
    hits, misses = reid_memo["hits"], reid_memo["misses"]
    first, _ = extractor.embed_resized(crops)
    again, _ = extractor.embed_resized(crops)
    assert (reid_memo["hits"], reid_memo["misses"]) == (hits + 1, misses + 1)
    return crops, misses, first, again


def test_reid_memo_is_exact(reid_memo, torch_one_thread):
    extractor = ReidExtractor("osnet")  # its own model (load_osnet caches none): changed below
    crops, misses, first, again = embed_twice(extractor, reid_memo, 3)
    with torch.inference_mode():
        direct = reid_memo["original"](extractor, crops)[0].numpy()
    np.testing.assert_array_equal(first, direct)  # remembered == computed now, bit for bit
    np.testing.assert_array_equal(again, direct)
    other = crops.copy()
    other[0, 0, 0, 0] ^= 1  # one bit of one pixel: another batch, run again
    changed, _ = extractor.embed_resized(other)
    assert reid_memo["misses"] == misses + 2 and not np.array_equal(changed[0], first[0])
    with torch.no_grad():  # weights changed in place: the remembered result is not used
        next(extractor.model.parameters()).mul_(0.5)
    halved, _ = extractor.embed_resized(crops)
    assert reid_memo["misses"] == misses + 3 and not np.array_equal(halved, first)


def test_reid_memo_is_exact_for_the_onnxruntime_backend(reid_memo, torch_one_thread):
    extractor = ReidExtractor("osnet", backend="onnxruntime", ort_threads=1)
    crops, misses, first, again = embed_twice(extractor, reid_memo, 4)
    direct = reid_memo["original_onnx"](extractor, crops)[0]
    np.testing.assert_array_equal(first, direct)
    np.testing.assert_array_equal(again, direct)
    first[:] = 0  # the caller's array is its own: the memo keeps a copy
    np.testing.assert_array_equal(extractor.embed_resized(crops)[0], direct)
    other = crops.copy()
    other[1, 2, 3, 0] ^= 1
    changed, _ = extractor.embed_resized(other)
    assert reid_memo["misses"] == misses + 2 and not np.array_equal(changed[1], direct[1])


@pytest.mark.parametrize("estimator", ["EccCameraMotion", "FlowCameraMotion"])
def test_camera_memo_is_exact(ecc_memo, estimator):
    import cv2

    import mifkit_plugins.camera as camera
    from tests.helpers import TUD_CAMPUS

    frames = [cv2.imread(str(TUD_CAMPUS / "img1" / f"{i:06d}.jpg")) for i in range(1, 7)]
    frames.insert(3, np.zeros_like(frames[0]))  # a blank frame: the alignment fails there and the count says so
    boxes = np.array([[100.0, 100.0, 160.0, 260.0]])
    cls = getattr(camera, estimator)

    def run(align_with_memo: bool) -> tuple[list[np.ndarray], int, list]:
        est = cls()
        if not align_with_memo:  # the original method, bypassing the patched one
            est._align = ecc_memo["originals"][estimator].__get__(est)
        warps, last = [], []
        for f in frames:
            warps.append(est.estimate(f, boxes))
            last.append(sorted((k, v) for k, v in vars(est).items() if k.startswith("last_")))
        return warps, est.failures, last

    fresh, fresh_failures, fresh_last = run(False)
    misses = ecc_memo["misses"]
    first, first_failures, first_last = run(True)
    hits = ecc_memo["hits"]
    again, again_failures, again_last = run(True)
    assert ecc_memo["hits"] == hits + len(frames) - 1 and ecc_memo["misses"] <= misses + len(frames) - 1
    assert fresh_failures == first_failures == again_failures >= 1
    assert fresh_last == first_last == again_last  # the diagnostics (correlation, inliers) are replayed too
    for a, b, c in zip(fresh, first, again):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)
    assert any(not np.allclose(w, np.eye(2, 3)) for w in fresh)  # real motion was estimated
