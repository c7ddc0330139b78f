"""Tests a plugin author would keep next to the plugin: `pytest` from this folder runs them.

They need mifkit installed, not this plugin (pyproject.toml puts this folder on sys.path).
"""

from __future__ import annotations

from pathlib import Path

import mifkit_example_plugin.stages as stages
import numpy as np
import pytest
from mifkit_example_plugin.association import greedy_match
from mifkit_example_plugin.blocking import RadiusBlocking, RadiusParams

from mifkit.config import resolve_pipeline
from mifkit.params import describe
from mifkit.plugins import build_registry
from mifkit.stages import Detections, SequenceInfo

HERE = Path(__file__).resolve().parents[1]
SEQ = SequenceInfo("test-seq", 30.0, 10, 1920, 1080)


def test_register_stages_passes_mifkit_checks():
    # build_registry applies the same checks as for an installed plugin (kind base, name, Params)
    registry = build_registry([stages], use_entry_points=False)
    assert registry.names("blocking") == ["radius"] and registry.names("association") == ["greedy"]
    for entry in registry.entries():
        assert entry.cls.summary(), f"{entry.name}: the first docstring line is shown by `mifkit stages`"
        assert all(p.doc for p in describe(entry.cls.Params))


def test_radius_keeps_only_nearby_detections():
    stage = RadiusBlocking(RadiusParams(k=1.0), SEQ)
    tracks = np.array([[100.0, 100.0, 140.0, 200.0]])  # height 100, centre (120, 150)
    dets = Detections(np.array([[110.0, 130.0, 150.0, 230.0],  # 32 px away: candidate
                                [400.0, 100.0, 440.0, 200.0]]),  # 300 px away: not
                      np.ones(2))
    c = stage.candidates(tracks, dets, frame=None)
    assert c.track_idx.tolist() == [0] and c.det_idx.tolist() == [0]


def test_greedy_prefers_the_best_pair():
    rows, cols = greedy_match(np.array([0, 0, 1]), np.array([0, 1, 0]), np.array([0.6, 0.5, 0.9]))
    assert rows.tolist() == [0, 1] and cols.tolist() == [1, 0]


def test_example_pipeline_resolves(monkeypatch):
    repo_pipeline = HERE.parents[1] / "pipelines" / "kalman.yaml"
    if not repo_pipeline.is_file():
        pytest.skip("the example pipeline extends the mifkit repository's pipelines/kalman.yaml")
    # built-in stages from the installed mifkit only, this plugin from source (even if also installed)
    monkeypatch.setenv("MIFKIT_PLUGINS", "mifkit")
    registry = build_registry([stages])
    pipeline = resolve_pipeline(HERE / "pipelines" / "kalman_radius.yaml", registry)
    assert pipeline.stages["blocking"].name == "radius"
    assert pipeline.stages["motion"].name == "kalman"
