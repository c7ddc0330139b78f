"""The shared-data rule of the suite: skip only without ../shared; with it, missing or unreadable data fails."""

from __future__ import annotations

import pytest

import helpers


def test_without_shared_the_test_skips(tmp_path, monkeypatch):
    monkeypatch.setattr(helpers, "SHARED_DATA", tmp_path / "shared" / "data")
    with pytest.raises(pytest.skip.Exception):
        helpers.needs_shared(tmp_path / "shared" / "data" / "MOT17")


def test_with_shared_but_the_data_missing_the_test_fails(tmp_path, monkeypatch):
    (tmp_path / "shared").mkdir()
    monkeypatch.setattr(helpers, "SHARED_DATA", tmp_path / "shared" / "data")
    with pytest.raises(pytest.fail.Exception, match="missing"):
        helpers.needs_shared(tmp_path / "shared" / "data" / "MOT17")


def test_with_shared_but_the_data_unreadable_the_test_fails(tmp_path, monkeypatch):
    data = tmp_path / "shared" / "data" / "MOT17"
    data.mkdir(parents=True)
    monkeypatch.setattr(helpers, "SHARED_DATA", tmp_path / "shared" / "data")
    monkeypatch.setattr(helpers.os, "access", lambda path, mode: False)  # as root, chmod would not stop a read
    with pytest.raises(pytest.fail.Exception, match="not readable"):
        helpers.needs_shared(data)
    monkeypatch.undo()
    monkeypatch.setattr(helpers, "SHARED_DATA", tmp_path / "shared" / "data")
    assert helpers.needs_shared(data) == data
