"""Shared fixtures: an in-process CLI runner, one torch thread."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from mifkit.cli import main

# Paths and helpers live in tests/helpers.py (tests import them from there); this file holds fixtures.


@pytest.fixture
def cli(capsys):
    """Run `mifkit ARGS` in-process; returns (exit code, stdout, stderr)."""

    def run(*args: str) -> tuple[int, str, str]:
        code = main([str(a) for a in args])
        captured = capsys.readouterr()
        return code, captured.out, captured.err

    return run


@pytest.fixture
def torch_one_thread():
    """One torch intra-op thread for the test: on a shared 2-core machine two threads mostly wait for
    each other. The previous setting is restored afterwards."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)



@pytest.fixture(scope="session")
def _reid_memo_store():
    """The remembered ReID forward passes (by torch model, or by the sha1 of an onnxruntime session's
    graph), the models' weight fingerprints and the hit counts."""
    import weakref

    return weakref.WeakKeyDictionary(), {}, weakref.WeakKeyDictionary(), {"hits": 0, "misses": 0}


@pytest.fixture
def reid_memo(_reid_memo_store, monkeypatch):
    """ReID forward passes remembered across the session, keyed by the model's weights and the exact
    input batch. The byte-identity and regression tests run one sequence through several pipelines,
    and the Tracker and `mifkit run` over the same frames, so the same crops are embedded again and
    again. A forward pass is a pure function of (weights, batch) - tests/test_reid_memo.py checks that
    a remembered result equals a fresh one - so only repeated work is skipped; every test that asks
    for a batch no test has embedded before runs the model."""
    import hashlib

    import torch

    from mifkit.reid.extract import ReidExtractor, weights_digest

    original = ReidExtractor._forward
    original_onnx = ReidExtractor._forward_onnx
    by_model, by_graph, fingerprints, counts = _reid_memo_store

    def fingerprint(model: torch.nn.Module) -> bytes:
        """sha1 of every weight and buffer, recomputed when a tensor is replaced or changed in place."""
        tensors = list(model.state_dict().values())
        state = tuple((t.data_ptr(), t._version) for t in tensors)
        known = fingerprints.get(model)
        if known is None or known[0] != state:
            known = fingerprints[model] = (state, weights_digest(model))
        return known[1]

    def remembered(method, copy):
        def forward(self, batch):
            # torch: the model's weights identify what it computes; onnxruntime: the graph its session
            # was made from at construction (shipped or exported)
            graph = self.graph_digest
            key = (self.backend, getattr(self, "precision", "float32"),  # onnxruntime, openvino: one _forward_onnx
                   fingerprint(self.model) if graph is None else graph, str(self.device),
                   batch.shape, batch.dtype.str,
                   hashlib.sha1(batch.tobytes()).digest())
            memo = by_model.setdefault(self.model, {}) if graph is None else by_graph.setdefault(graph, {})
            if key in memo:
                counts["hits"] += 1
                emb, vis = memo[key]
                return copy(emb), (None if vis is None else copy(vis))
            counts["misses"] += 1
            emb, vis = method(self, batch)
            memo[key] = (copy(emb), None if vis is None else copy(vis))
            return emb, vis
        return forward

    monkeypatch.setattr(ReidExtractor, "_forward", remembered(original, lambda t: t.clone()))
    monkeypatch.setattr(ReidExtractor, "_forward_onnx", remembered(original_onnx, np.copy))
    counts["original"], counts["original_onnx"] = original, original_onnx
    return counts


@pytest.fixture
def ray_cluster():
    """A local Ray instance, started by the first test that asks for it and shut down after the last
    of a consecutive run of such tests (`pytest_runtest_teardown`): the Ray tests of every module
    carry `xdist_group("ray")`, so with `--dist loadgroup` one worker runs them one after another on
    one instance, and no later test forks a process with Ray's threads alive."""
    ray = pytest.importorskip("ray", reason="Ray not installed (mifkit[tune]; scripts/setup.sh installs it)")
    if not ray.is_initialized():
        # one CPU: one worker process to start (each imports Ray for about 2 s of CPU); the tests
        # compare results, not parallelism
        ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    yield ray


def pytest_runtest_teardown(item, nextitem):
    if "ray_cluster" in getattr(item, "fixturenames", ()) and \
            (nextitem is None or "ray_cluster" not in getattr(nextitem, "fixturenames", ())):
        ray = sys.modules.get("ray")
        if ray is not None and ray.is_initialized():
            ray.shutdown()


@pytest.fixture(scope="session")
def _ecc_memo_store():
    return {}, {"hits": 0, "misses": 0}


@pytest.fixture
def ecc_memo(_ecc_memo_store, monkeypatch):
    """Camera alignments (the `ecc` and `flow` estimators' `_align`) remembered across the session,
    keyed by the estimator's class and settings and the exact working images and masks: the
    byte-identity and regression tests align the same frames for several pipelines, and for the
    Tracker and `mifkit run`. `_align` is a pure function of those (its failure count and `last_*`
    diagnostics are replayed), which tests/test_reid_memo.py checks for both."""
    import hashlib

    from mifkit_plugins.camera import EccCameraMotion, FlowCameraMotion

    memo, counts = _ecc_memo_store

    def digest(a) -> bytes:
        if a is None:
            return b""
        return hashlib.sha1(np.ascontiguousarray(a).tobytes()).digest() + str(a.shape).encode()

    def memoised(original):
        def align(self, prev, prev_mask, small, mask):
            settings = tuple(sorted((k, v) for k, v in vars(self).items() if not k.startswith(("_", "last_"))
                                    and k not in ("calls", "failures", "guard")))
            key = (type(self).__name__, settings, self.effective_downscale, self._full_shape,
                   digest(prev), digest(prev_mask), digest(small), digest(mask))
            if key in memo:
                counts["hits"] += 1
                result, failed, last = memo[key]
            else:
                counts["misses"] += 1
                before = self.failures
                result = original(self, prev, prev_mask, small, mask)
                last = {k: v for k, v in vars(self).items() if k.startswith("last_")}
                memo[key] = (None if result is None else result.copy(), self.failures - before, last)
                return result
            self.failures += failed
            vars(self).update(last)
            return None if result is None else result.copy()
        return align

    counts["originals"] = {}
    for cls in (EccCameraMotion, FlowCameraMotion):
        counts["originals"][cls.__name__] = cls._align
        monkeypatch.setattr(cls, "_align", memoised(cls._align))
    counts["original"] = counts["originals"]["EccCameraMotion"]
    return counts


def pytest_collection_modifyitems(config, items):
    """Tests marked `heavy` first (a stable sort, the same order on every xdist worker): started last,
    one of them kept one worker busy for its 20 s while the other had finished."""
    items.sort(key=lambda item: item.get_closest_marker("heavy") is None)


@pytest.fixture(scope="session")
def mpntrack_mot17():
    """`evaluate` of MPNTrack's published MOT17 train results on all 21 sequences: the parity test
    checks it against the published figures and the events test reads three sequences of it (their
    figures do not depend on the other sequences). Both carry `xdist_group("mpntrack")`."""
    from helpers import SHARED_DATA, needs_shared

    from mifkit.evaluation import evaluate

    return evaluate(needs_shared(SHARED_DATA / "peer_results" / "MPNTrack"),
                    needs_shared(SHARED_DATA / "MOT17" / "train"), jobs=2)
