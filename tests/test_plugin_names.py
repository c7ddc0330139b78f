"""Entry-point names are unique across distributions."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from mifkit import plugins
from mifkit.errors import MifkitError


def fake_ep(name, value, dist):
    return SimpleNamespace(name=name, value=value, dist=SimpleNamespace(name=dist, version="1.0"))


def test_same_name_from_two_distributions_is_an_error(monkeypatch):
    eps = [fake_ep("builtin_motion", "mifkit_plugins.motion", "mifkit"),
           fake_ep("builtin_motion", "evil.motion", "other-dist")]
    monkeypatch.setattr(plugins.md, "entry_points", lambda group: eps)
    with pytest.raises(MifkitError) as err:
        plugins._entry_points()
    assert "mifkit" in str(err.value) and "other-dist" in str(err.value) and "builtin_motion" in str(err.value)


def test_same_distribution_seen_twice_counts_once(monkeypatch):
    eps = [fake_ep("b", "x.b", "d"), fake_ep("a", "x.a", "d"), fake_ep("a", "x.a", "d")]
    monkeypatch.setattr(plugins.md, "entry_points", lambda group: eps)
    assert [ep.name for ep in plugins._entry_points()] == ["a", "b"]
