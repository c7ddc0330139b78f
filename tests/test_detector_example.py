"""The example plugin's detector stage: a user's own model wrapped as a callable, found by the registry."""

from __future__ import annotations

import numpy as np

from helpers import ROOT
from mifkit.plugins import build_registry
from mifkit.stages import Frame, SequenceInfo

EXAMPLE = ROOT / "examples" / "mifkit-example-plugin"
SEQ = SequenceInfo("synthetic", 25.0, 30, 320, 240)


def test_wrapped_model_detects_a_moving_block(monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLE))
    import mifkit_example_plugin.stages as stages

    monkeypatch.setenv("MIFKIT_PLUGINS", "mifkit")
    entry = build_registry([stages]).get("detector", "motion_blobs")
    assert entry is not None and entry.provider.plugin == "mifkit_example_plugin.stages"
    det = entry.cls(entry.cls.Params(history=20), SEQ)
    rng = np.random.default_rng(0)
    background = rng.integers(0, 60, size=(240, 320, 3), dtype=np.uint8)
    for i in range(1, 26):
        image = background.copy()
        x = 20 + 8 * i
        image[60:160, x:x + 40] = rng.integers(150, 256, size=(100, 40, 3))  # a textured 40 x 100 walker
        out = det.detect(Frame(i, SEQ, lambda _, image=image: image))
    assert len(out) == 1
    np.testing.assert_allclose(out.boxes[0], [x, 60, x + 40, 160], atol=3)
    assert 0.2 <= out.scores[0] <= 1.0 and out.boxes.dtype == np.float64
