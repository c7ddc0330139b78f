"""OSNet x0.25 (MSMT17) features of sample crops, for distillation targets and for evaluating OSNet.

Features of each crop and of its mirror image are computed once and can be kept in an ``.npz`` cache keyed by
sample name and crop size, so several runs (and ``mifkit reid eval --model osnet``) share the CPU work.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from mifkit.io.atomic import atomic_write_bytes
from mifkit.reid.data import SampleSet


def _keys(samples: SampleSet) -> list[str]:
    return [f"{n}|{im.shape[0]}x{im.shape[1]}" for n, im in zip(samples.names, samples.images)]


def osnet_features(samples: SampleSet, *, cache: str | Path | None = None, batch_size: int = 64,
                   device: str = "cpu", progress: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(plain, mirrored) OSNet features, each (N, 512) float32 L2-normalised, in sample order."""
    from mifkit.reid.extract import batched_embed
    from mifkit.reid.osnet import INPUT_SIZE, load_osnet

    keys = _keys(samples)
    known: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    cache = Path(cache) if cache else None
    if cache is not None and cache.is_file():
        with np.load(cache, allow_pickle=False) as z:
            for k, a, b in zip(z["keys"].tolist(), z["plain"], z["mirror"]):
                known[k] = (a, b)
    missing = [i for i, k in enumerate(keys) if k not in known]
    if missing:
        model = load_osnet()
        crops = [samples.images[i] for i in missing]
        plain, _ = batched_embed(model, crops, INPUT_SIZE, False, batch_size=batch_size, device=device,
                                 progress=progress, desc="osnet")
        mirror, _ = batched_embed(model, [np.ascontiguousarray(c[:, ::-1]) for c in crops], INPUT_SIZE, False,
                                  batch_size=batch_size, device=device, progress=progress, desc="osnet-flip")
        for j, i in enumerate(missing):
            known[keys[i]] = (plain[j], mirror[j])
        if cache is not None:
            all_keys = sorted(known)
            buf = io.BytesIO()
            np.savez(buf, keys=np.asarray(all_keys), plain=np.stack([known[k][0] for k in all_keys]),
                     mirror=np.stack([known[k][1] for k in all_keys]))
            atomic_write_bytes(cache, buf.getvalue())
    plain = np.stack([known[k][0] for k in keys]).astype(np.float32)
    mirror = np.stack([known[k][1] for k in keys]).astype(np.float32)
    return plain, mirror


def distillation_targets(plain: np.ndarray, mirror: np.ndarray) -> np.ndarray:
    """Flip-averaged, re-normalised teacher features: the target of every augmented view of a crop."""
    t = plain + mirror
    return (t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)).astype(np.float32)
