"""Pipelines by name (package data) and the packaging details a user meets first."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from helpers import MINI_SEQ, ROOT
from mifkit.config import resolve_pipeline
from mifkit.errors import MifkitError
from mifkit.pipeline_files import SHIPPED_DIR, resolve_pipeline_path, shipped_pipelines
from mifkit.plugins import build_registry


def test_shipped_pipelines_are_the_repository_pipelines_through_the_package_symlink():
    link = ROOT / "mifkit" / "pipelines"
    assert link.is_symlink() and os.readlink(link) == "../pipelines"  # relative: valid in any clone
    assert SHIPPED_DIR.resolve() == (ROOT / "pipelines").resolve()
    shipped = shipped_pipelines()
    assert list(shipped) == sorted(p.stem for p in (ROOT / "pipelines").glob("*.yaml"))
    assert {"mift", "mi", "kalman"} <= set(shipped) and "table1" not in shipped  # ablations are not pipelines


def test_names_with_or_without_suffix_and_an_existing_path_wins(tmp_path, monkeypatch):
    assert resolve_pipeline_path("mift") == resolve_pipeline_path("mift.yaml") == SHIPPED_DIR / "mift.yaml"
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mift.yaml").write_text("motion: {use: kalman}\nassociation: {use: iou}\n")
    assert resolve_pipeline_path("mift.yaml") == Path("mift.yaml")  # the user's file, not the shipped one
    assert resolve_pipeline_path("mift") == SHIPPED_DIR / "mift.yaml"  # no file named `mift` here
    (tmp_path / "kalman").mkdir()
    with pytest.raises(MifkitError, match="got a folder"):
        resolve_pipeline_path("kalman")


@pytest.mark.parametrize("arg, hint", [("mfit", "mift"), ("kalmn.yaml", "kalman"), ("conf/kalman_mf.yaml", "kalman_mif"),
                                       ("./mi.yaml", "mi")])
def test_unknown_names_list_the_shipped_ones_with_a_did_you_mean(tmp_path, monkeypatch, arg, hint):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(MifkitError) as err:
        resolve_pipeline_path(arg)
    text = str(err.value)
    assert text.startswith(f"{arg}: pipeline file not found") and f"did you mean '{hint}'?" in text
    assert "shipped: ecc, ego, kalman," in text


@pytest.mark.parametrize("arg, expected", [
    ("", "pipeline: expected a pipeline YAML path or a shipped pipeline name, got an empty string"),
    ("a" * 5000 + ".yaml", "'" + "a" * 120 + "'...: pipeline file not found"),  # too long for the OS
    ("mi\x00ft", "'mi\\x00ft': pipeline file not found"),
])
def test_hostile_pipeline_arguments_fail_on_one_bounded_line(tmp_path, monkeypatch, arg, expected):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(MifkitError) as err:
        resolve_pipeline_path(arg)
    assert str(err.value).startswith(expected) and len(str(err.value)) < 400 and "\n" not in str(err.value)


def test_resolve_pipeline_by_name_equals_by_path(tmp_path, monkeypatch):
    registry = build_registry()
    monkeypatch.chdir(tmp_path)  # outside the repository: no `pipelines/` folder here
    for name in ("kalman", "mi", "mift"):
        by_name = resolve_pipeline(name, registry, ["lifecycle.params.max_age=7"])
        by_path = resolve_pipeline(ROOT / "pipelines" / f"{name}.yaml", registry, ["lifecycle.params.max_age=7"])
        assert by_name.name == name and by_name.to_dict() == by_path.to_dict()


def test_cli_show_and_run_accept_names(cli, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, _ = cli("show", "kalman")
    assert code == 0 and out.startswith("# resolved from kalman\n") and "\nname: kalman\n" in out
    code, out, err = cli("run", "kalmna", "--data", MINI_SEQ, "--out", tmp_path / "out", "--quiet")
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1 and "did you mean 'kalman'?" in err
    assert not (tmp_path / "out").exists()


def test_eval_without_trackeval_prints_the_install_command(cli, tmp_path, monkeypatch):
    code, _, _ = cli("run", "kalman", "--data", MINI_SEQ, "--out", tmp_path / "out", "--quiet")
    assert code == 0
    monkeypatch.setitem(sys.modules, "trackeval", None)  # `import trackeval` now fails as if absent
    code, out, err = cli("eval", tmp_path / "out", "--gt", MINI_SEQ)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert "pip install --no-deps trackeval==1.3.0" in lines[0] and "opencv-python" in lines[0]
