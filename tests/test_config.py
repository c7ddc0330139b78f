"""Pipeline YAML resolution: defaults from the stage declaration, extends, overrides."""

from __future__ import annotations

import pytest

from helpers import ROOT
from mifkit.config import resolve_pipeline
from mifkit.errors import MifkitError
from mifkit.plugins import build_registry


@pytest.fixture(scope="module")
def registry():
    return build_registry()


def write(path, text):
    path.write_text(text)
    return path


def test_defaults_come_from_the_stage_declaration(registry, tmp_path):
    p = resolve_pipeline(write(tmp_path / "p.yaml", "motion: {use: kalman}\nassociation: {use: iou}\n"
                                                    "lifecycle: {use: default}\n"), registry)
    assert p.stages["motion"].params.alpha == 1.2 and p.stages["motion"].params.dt == 0.15
    assert p.stages["blocking"].name == "none" and p.name == "p"


def test_extends_overrides_one_stage_and_drops_params_of_a_replaced_stage(registry, tmp_path):
    write(tmp_path / "base.yaml", "name: base\nmotion: {use: kalman, params: {alpha: 1.5}}\n"
                                  "association: {use: iou, params: {min_iou: 0.2}}\nlifecycle: {use: default}\n")
    child = write(tmp_path / "child.yaml", "extends: base.yaml\nname: child\nmotion: {params: {dt: 0.3}}\n")
    p = resolve_pipeline(child, registry)
    assert p.name == "child"
    assert p.stages["motion"].params.alpha == 1.5 and p.stages["motion"].params.dt == 0.3
    assert p.stages["association"].params.min_iou == 0.2


def test_extends_with_other_stage_does_not_inherit_params(tmp_path):
    """A base's params for kalman are not silently handed to another motion stage with a same-named param."""
    from dataclasses import dataclass

    from mifkit.params import param
    from mifkit.plugins import hookimpl
    from mifkit.stages import MotionStage

    @dataclass(frozen=True)
    class OtherParams:
        alpha: float = param(9.0, "same name as kalman's alpha, different meaning")

    class Other(MotionStage):
        name = "other"
        Params = OtherParams

    class Plugin:
        @hookimpl
        def register_stages(self):
            return [Other]

    registry = build_registry([Plugin()])
    write(tmp_path / "base.yaml", "motion: {use: kalman, params: {alpha: 1.5}}\nassociation: {use: iou}\n"
                                  "lifecycle: {use: default}\n")
    write(tmp_path / "same.yaml", "extends: base.yaml\nmotion: {use: kalman}\n")
    write(tmp_path / "swap.yaml", "extends: base.yaml\nmotion: {use: other}\n")
    assert resolve_pipeline(tmp_path / "same.yaml", registry).stages["motion"].params.alpha == 1.5
    assert resolve_pipeline(tmp_path / "swap.yaml", registry).stages["motion"].params.alpha == 9.0
    assert resolve_pipeline(tmp_path / "base.yaml", registry, ["motion.use=other"]).stages["motion"].params.alpha == 9.0


def test_extends_cycle_is_reported(registry, tmp_path):
    write(tmp_path / "a.yaml", "extends: b.yaml\n")
    write(tmp_path / "b.yaml", "extends: a.yaml\n")
    with pytest.raises(MifkitError, match="cycle"):
        resolve_pipeline(tmp_path / "a.yaml", registry)


def test_set_override_and_its_location(registry):
    p = resolve_pipeline(ROOT / "pipelines" / "kalman.yaml", registry, ["motion.params.alpha=1.3",
                                                                         "lifecycle.params.max_age=12"])
    assert p.stages["motion"].params.alpha == 1.3 and p.stages["lifecycle"].params.max_age == 12
    with pytest.raises(MifkitError) as err:
        resolve_pipeline(ROOT / "pipelines" / "kalman.yaml", registry, ["lifecycle.params.max_age=-1"])
    assert ">= 0" in str(err.value) and "--set" in str(err.value)


def test_show_prints_a_resolved_pipeline_that_resolves_to_itself(registry, cli, tmp_path):
    code, out, _ = cli("show", ROOT / "pipelines" / "kalman.yaml")
    assert code == 0
    again = write(tmp_path / "resolved.yaml", out)
    assert resolve_pipeline(again, registry).to_dict() == resolve_pipeline(
        ROOT / "pipelines" / "kalman.yaml", registry).to_dict()
