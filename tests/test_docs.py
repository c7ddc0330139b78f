"""The generated stage reference matches the code's declarations."""

from __future__ import annotations

from helpers import ROOT


def test_stage_reference_is_current(cli, monkeypatch):
    monkeypatch.setenv("MIFKIT_PLUGINS", "mifkit")  # built-ins only, whatever else is installed
    code, out, _ = cli("stages", "--markdown")
    assert code == 0
    doc = (ROOT / "docs" / "stages.md").read_text()
    assert doc == out, "docs/stages.md is stale: regenerate with `MIFKIT_PLUGINS=mifkit mifkit stages --markdown > docs/stages.md`"


def test_stages_lists_every_kind_with_provider(cli, monkeypatch):
    monkeypatch.setenv("MIFKIT_PLUGINS", "mifkit")
    code, out, _ = cli("stages")
    assert code == 0
    for kind in ("camera", "motion", "blocking", "reid", "appearance", "association", "lifecycle"):
        assert f"{kind}/none" in out or f"{kind}/" in out
    assert "(mifkit 0.1.0)" in out
