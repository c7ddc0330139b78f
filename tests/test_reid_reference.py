"""Reference embeddings of the shipped ReID checkpoints on a fixed crop (labelled regression values,
recorded by tests/data/reid/reference/make_reference.py): random or mis-loaded weights fail."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
cv2 = pytest.importorskip("cv2")

REF = Path(__file__).resolve().parent / "data" / "reid" / "reference"
CROP = REF.parent / "crops" / "1_000001.jpg"


def _cosine(a: np.ndarray, b: np.ndarray) -> float:
    return float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))


def _embed(extractor) -> np.ndarray:
    features, _ = extractor.embed_crops([cv2.imread(str(CROP))])
    return features[0]


@pytest.mark.parametrize("model", ["osnet", "mifnet"])
def test_shipped_checkpoint_reproduces_its_reference_embedding(model, torch_one_thread):
    from mifkit.reid.extract import ReidExtractor

    reference = np.load(REF / f"{model}_1_000001.npy")
    assert reference.shape == (512,) and reference.dtype == np.float32
    assert _cosine(_embed(ReidExtractor(model)), reference) > 0.999


@pytest.mark.parametrize("model", ["osnet", "mifnet"])
def test_the_same_network_without_the_checkpoint_misses_the_reference(model, torch_one_thread):
    """The check can fail: the architecture with its initial (untrained) weights is far off."""
    from mifkit.reid.extract import ReidExtractor

    extractor = ReidExtractor(model)
    torch.manual_seed(0)
    for module in extractor.model.modules():
        if hasattr(module, "reset_parameters"):
            module.reset_parameters()
    reference = np.load(REF / f"{model}_1_000001.npy")
    assert _cosine(_embed(extractor), reference) < 0.99
