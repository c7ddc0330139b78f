"""The plugin layer with in-process plugins and fake entry points (no installation needed)."""

from __future__ import annotations

import importlib.metadata as md
import sys
import types
from dataclasses import dataclass

import pytest

import mifkit.plugins as plugins
from mifkit.errors import MifkitError
from mifkit.params import param
from mifkit.plugins import build_registry, hookimpl
from mifkit.stages import AssociationStage, BlockingStage, Candidates, Matches, Stage


@pytest.fixture(autouse=True)
def no_allow_list(monkeypatch):
    monkeypatch.delenv("MIFKIT_PLUGINS", raising=False)


def make_plugin(module_name: str, *classes) -> types.ModuleType:
    """A plugin module as a third party would write it: a module with a `register_stages` hookimpl."""
    module = types.ModuleType(module_name)

    @hookimpl
    def register_stages():
        return list(classes)

    module.register_stages = register_stages
    return module


@dataclass(frozen=True)
class GateParams:
    width: float = param(2.0, "gate width", gt=0.0)


class WideBlocking(BlockingStage):
    """Every pair is a candidate."""

    name = "wide"
    Params = GateParams

    def candidates(self, track_boxes, detections, frame):
        return Candidates.dense(len(track_boxes), len(detections))


class OtherWideBlocking(BlockingStage):
    """Same (kind, name) as WideBlocking, from another plugin."""

    name = "wide"


class NothingAssociation(AssociationStage):
    """Never matches."""

    name = "nothing"

    def associate(self, problem):
        raise NotImplementedError


def fake_entry_point(monkeypatch, *eps: md.EntryPoint) -> None:
    monkeypatch.setattr(plugins, "_entry_points", lambda: list(eps))


# --------------------------------------------------------------------------- registration


def test_in_process_plugins_register_their_stages():
    registry = build_registry([make_plugin("plug_a", WideBlocking), make_plugin("plug_b", NothingAssociation)],
                              use_entry_points=False)
    entry = registry.get("blocking", "wide")
    assert entry is not None and entry.cls is WideBlocking
    assert entry.provider.plugin == "plug_a" and entry.provider.distribution == "(registered in code)"
    assert registry.names("association") == ["nothing"]
    assert [(e.kind, e.name) for e in registry.entries()] == [("blocking", "wide"), ("association", "nothing")]
    assert registry.get("blocking", "narrow") is None


def test_duplicate_kind_and_name_from_two_plugins_names_both_providers():
    with pytest.raises(MifkitError) as err:
        build_registry([make_plugin("plug_a", WideBlocking), make_plugin("plug_b", OtherWideBlocking)],
                       use_entry_points=False)
    message = str(err.value)
    assert "blocking stage 'wide'" in message
    assert "plug_a" in message and "plug_b" in message
    assert "MIFKIT_PLUGINS" in message  # tells the user how to get out of it


def test_same_name_in_different_kinds_is_not_a_duplicate():
    class WideAssociation(AssociationStage):
        """An association stage that happens to share the name of a blocking stage."""

        name = "wide"

        def associate(self, problem):
            return Matches([], [])

    registry = build_registry([make_plugin("plug_a", WideBlocking), make_plugin("plug_b", WideAssociation)],
                              use_entry_points=False)
    assert registry.get("blocking", "wide").cls is WideBlocking
    assert registry.get("association", "wide").cls is WideAssociation


def test_duplicate_of_an_installed_stage_names_the_distribution(monkeypatch):
    """A plugin re-registering a built-in stage: the message names mifkit's entry point and version."""
    import mifkit

    monkeypatch.setenv("MIFKIT_PLUGINS", "builtin_motion")  # load only the built-in motion stages
    from mifkit.stages import MotionStage

    class MyKalman(MotionStage):
        """A second 'kalman'."""

        name = "kalman"

    with pytest.raises(MifkitError) as err:
        build_registry([make_plugin("my_kalman_plugin", MyKalman)])
    message = str(err.value)
    assert f"builtin_motion (mifkit {mifkit.__version__})" in message
    assert "my_kalman_plugin" in message and "motion stage 'kalman'" in message


@pytest.mark.parametrize("returned, fragment", [
    (42, "42, which is not a mifkit Stage subclass"),
    (dict, "which is not a mifkit Stage subclass"),
    (Stage, "must subclass one of"),  # the bare base class has no kind
])
def test_register_stages_returning_a_non_stage_is_an_error(returned, fragment):
    with pytest.raises(MifkitError) as err:
        build_registry([make_plugin("bad_plugin", returned)], use_entry_points=False)
    assert "bad_plugin" in str(err.value) and fragment in str(err.value)


def test_stage_without_name_or_dataclass_params_is_an_error():
    class Nameless(BlockingStage):
        """No name."""

    class PlainParams:
        width = 2.0

    class BadParams(BlockingStage):
        """Params is not a dataclass."""

        name = "bad_params"
        Params = PlainParams

    with pytest.raises(MifkitError, match="Nameless has no `name`"):
        build_registry([make_plugin("p1", Nameless)], use_entry_points=False)
    with pytest.raises(MifkitError, match=r"BadParams.Params must be a dataclass"):
        build_registry([make_plugin("p2", BadParams)], use_entry_points=False)


def test_register_stages_raising_is_an_error_naming_the_plugin():
    module = types.ModuleType("crashing_plugin")

    @hookimpl
    def register_stages():
        raise RuntimeError("boom")

    module.register_stages = register_stages
    with pytest.raises(MifkitError, match=r"crashing_plugin.*register_stages\(\) failed: RuntimeError: boom"):
        build_registry([module], use_entry_points=False)


# --------------------------------------------------------------------------- entry points


BROKEN = md.EntryPoint(name="broken", value="no_such_module_xyz", group="mifkit")


def test_broken_plugin_import_is_an_error_naming_it(monkeypatch):
    fake_entry_point(monkeypatch, BROKEN)
    with pytest.raises(MifkitError) as err:
        build_registry()
    message = str(err.value)
    assert "plugin 'broken'" in message and "no_such_module_xyz" in message
    assert "ModuleNotFoundError" in message and "MIFKIT_PLUGINS" in message
    assert err.value.key == "entry point mifkit:broken"


def test_broken_plugin_via_cli_exits_2_with_one_line(monkeypatch, cli):
    fake_entry_point(monkeypatch, BROKEN)
    code, out, err = cli("stages")
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("mifkit: error: ")
    assert "'broken'" in lines[0] and "no_such_module_xyz" in lines[0]
    assert "Traceback" not in err


def test_allow_list_skips_a_broken_plugin_without_importing_it(monkeypatch):
    good = make_plugin("fake_good_plugin", WideBlocking)
    monkeypatch.setitem(sys.modules, "fake_good_plugin", good)  # importable by name, like an installed module
    fake_entry_point(monkeypatch, BROKEN, md.EntryPoint(name="good", value="fake_good_plugin", group="mifkit"))
    with pytest.raises(MifkitError, match="broken"):
        build_registry()
    monkeypatch.setenv("MIFKIT_PLUGINS", "good")
    registry = build_registry()
    assert registry.names("blocking") == ["wide"]
    assert registry.get("blocking", "wide").provider.plugin == "good"
    monkeypatch.setenv("MIFKIT_PLUGINS", " other , good ")  # comma-separated, whitespace tolerated
    assert registry.names("blocking") == build_registry().names("blocking")
    monkeypatch.setenv("MIFKIT_PLUGINS", "other")  # matches nothing: an error naming the allow-list
    with pytest.raises(MifkitError, match="MIFKIT_PLUGINS='other' matches no installed plugin.*good"):
        build_registry()


def test_entry_point_plugin_is_listed_by_cli_stages(monkeypatch, cli):
    good = make_plugin("fake_good_plugin", WideBlocking)
    monkeypatch.setitem(sys.modules, "fake_good_plugin", good)
    fake_entry_point(monkeypatch, md.EntryPoint(name="good", value="fake_good_plugin", group="mifkit"))
    code, out, err = cli("stages")
    assert code == 0, err
    lines = out.splitlines()
    # an EntryPoint made by hand belongs to no distribution: shown as '?'
    assert lines[0] == "blocking/wide  [good (? ?)]  Every pair is a candidate."
    assert lines[1] == "    width: float = 2.0  -- gate width"
