"""Pipeline YAML: loading with line numbers, `extends:`, `--set` overrides and validation.

A pipeline names one stage per kind (`use:`) with its `params:`. `extends:` inherits a base
pipeline: mappings merge key by key, but a kind whose `use:` changes drops the base's `params:`
for that kind (they belong to another stage), so nothing is merged silently across stages.
"""

from __future__ import annotations

import dataclasses
import difflib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from mifkit.errors import MifkitError, read_text_file
from mifkit.params import as_dict, build_params, param
from mifkit.pipeline_files import resolve_pipeline_path
from mifkit.plugins import Registry
from mifkit.stages import KINDS

TOP_KEYS = ("name", "description", "extends", "detections") + KINDS
OPTIONAL_KINDS = {"camera": "none", "blocking": "none", "reid": "none", "appearance": "none"}

Key = tuple[str, ...]
Locations = dict[Key, tuple[str, int | None]]


@dataclasses.dataclass(frozen=True)
class DetectionParams:
    """Detection preprocessing, applied per sequence before tracking."""

    min_score: float | None = param(None, "drop detections scoring below this (null: keep all)")
    min_score_per_detector: dict[str, float] = param(
        {}, "min_score by detector suffix of the sequence name (DPM, FRCNN, SDP); overrides min_score")
    nms_iou: float | None = param(None, "greedy NMS over each frame's detections at this IoU (null: off)",
                                  ge=0.0, le=1.0)
    min_height: float = param(0.0, "drop detections lower than this many pixels", ge=0.0)


@dataclass
class StageSpec:
    kind: str
    name: str
    params: Any
    provider: str


@dataclass
class Pipeline:
    name: str
    description: str
    source: Path | None
    detections: DetectionParams
    stages: dict[str, StageSpec]

    def to_dict(self) -> dict:
        """The fully resolved pipeline, every default filled in (what `mifkit show` prints)."""
        out: dict[str, Any] = {"name": self.name}
        if self.description:
            out["description"] = self.description
        out["detections"] = as_dict(self.detections)
        for kind in KINDS:
            spec = self.stages[kind]
            out[kind] = {"use": spec.name, "params": as_dict(spec.params)}
        return out

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None)


# --------------------------------------------------------------------------- YAML with locations


def _load_located(path: Path) -> tuple[Any, Locations]:
    text = read_text_file(path, "pipeline file")
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        problem = getattr(err, "problem", None) or str(err)
        raise MifkitError(f"invalid YAML: {problem}", file=path,
                          line=mark.line + 1 if mark is not None else None) from None
    locations: Locations = {}
    if node is None:
        return {}, locations

    def walk(n: yaml.Node, key: Key) -> Any:
        if isinstance(n, yaml.MappingNode):
            out: dict = {}
            for knode, vnode in n.value:
                k = loader.construct_object(knode, deep=True)
                if not isinstance(k, str):
                    raise MifkitError(f"keys must be strings, got {k!r}", file=path, line=knode.start_mark.line + 1)
                if k in out:
                    raise MifkitError("duplicate key (YAML would silently keep only the last one)",
                                      file=path, line=knode.start_mark.line + 1, key=".".join(key + (k,)))
                locations[key + (k,)] = (str(path), knode.start_mark.line + 1)
                out[k] = walk(vnode, key + (k,))
            return out
        if isinstance(n, yaml.SequenceNode):
            return [walk(v, key + (str(i),)) for i, v in enumerate(n.value)]
        try:
            return loader.construct_object(n, deep=True)
        except yaml.YAMLError as err:
            raise MifkitError(f"invalid YAML value: {err}", file=path, line=n.start_mark.line + 1) from None

    try:
        data = walk(node, ())
    finally:
        loader.dispose()
    return data, locations


def _merge(base: Any, over: Any, base_loc: Locations, over_loc: Locations, key: Key) -> Any:
    """Recursive mapping merge; a stage block whose `use` changes drops the base params."""
    if not isinstance(base, dict) or not isinstance(over, dict):
        return over
    if len(key) == 1 and key[0] in KINDS and "use" in over and over.get("use") != base.get("use"):
        for k in [k for k in base_loc if k[:2] == key + ("params",)]:
            del base_loc[k]
        base = {k: v for k, v in base.items() if k != "params"}
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(base[k], v, base_loc, over_loc, key + (k,)) if k in base else v
    return out


def _load_chain(path: Path, seen: tuple[Path, ...] = ()) -> tuple[dict, Locations]:
    path = path.resolve()
    if path in seen:
        chain = " -> ".join(str(p) for p in seen + (path,))
        raise MifkitError(f"`extends` forms a cycle: {chain}", file=path)
    data, loc = _load_located(path)
    if not isinstance(data, dict):
        raise MifkitError("a pipeline must be a YAML mapping (name:, motion:, association:, ...)", file=path, line=1)
    base_ref = data.get("extends")
    if base_ref is None:
        return data, loc
    if not isinstance(base_ref, str):
        raise MifkitError("expected a path to a base pipeline", file=path, line=loc[("extends",)][1], key="extends")
    base_path = (path.parent / base_ref)
    if not base_path.is_file():
        raise MifkitError(f"base pipeline {base_ref!r} not found (resolved to {base_path})",
                          file=path, line=loc[("extends",)][1], key="extends")
    base, base_loc = _load_chain(base_path, seen + (path,))
    own = {k: v for k, v in data.items() if k != "extends"}
    base = {k: v for k, v in base.items() if k not in ("name", "description")}
    merged = _merge(base, own, base_loc, loc, ())
    base_loc.update({k: v for k, v in loc.items() if k != ("extends",)})
    return merged, base_loc


def parse_override(text: str) -> tuple[Key, Any]:
    """`motion.params.alpha=1.3` -> (("motion", "params", "alpha"), 1.3); the value is YAML."""
    if "=" not in text:
        raise MifkitError(f"expected dotted.key=value, got {text!r}", key="--set")
    dotted, raw = text.split("=", 1)
    key = tuple(part for part in dotted.strip().split("."))
    if not all(key):
        raise MifkitError(f"malformed key {dotted!r}", key="--set")
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError:
        raise MifkitError(f"value of {dotted} is not valid YAML: {raw!r}", key="--set") from None
    return key, value


def apply_overrides(data: dict, loc: Locations, overrides: list[str]) -> dict:
    for text in overrides:
        key, value = parse_override(text)
        node = data
        for i, part in enumerate(key[:-1]):
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            if not isinstance(child, dict):
                raise MifkitError(f"cannot set {'.'.join(key)}: {'.'.join(key[:i + 1])} is not a mapping",
                                  key="--set")
            node = child
        if len(key) == 2 and key[0] in KINDS and key[1] == "use" and node.get("use") != value:
            node.pop("params", None)  # a new stage: the old stage's params do not apply
        node[key[-1]] = value
        loc[key] = (f"--set {text}", None)
    return data


# --------------------------------------------------------------------------- validation


def resolve_pipeline(path: str | Path, registry: Registry, overrides: list[str] | None = None) -> Pipeline:
    """A validated pipeline from a YAML path or a shipped name (`mift`, `kalman`, ...)."""
    path = resolve_pipeline_path(path)
    data, loc = _load_chain(path)
    data = apply_overrides(data, loc, list(overrides or []))
    return validate(data, loc, registry, source=path)


def validate(data: dict, loc: Locations, registry: Registry, *, source: Path | None = None) -> Pipeline:
    src = str(source) if source else "<pipeline>"

    def locate(dotted: str) -> tuple[str | None, int | None]:
        key = tuple(dotted.split("."))
        while key:
            if key in loc:
                return loc[key]
            key = key[:-1]
        return src, None

    def fail(dotted: str, message: str) -> MifkitError:
        file, line = locate(dotted)
        return MifkitError(message, file=file, line=line, key=dotted)

    for k in data:
        if k not in TOP_KEYS:
            close = difflib.get_close_matches(k, TOP_KEYS, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise fail(k, f"unknown top-level key; allowed: {', '.join(TOP_KEYS)}{hint}")
    name = data.get("name") or (source.stem if source else "pipeline")
    if not isinstance(name, str):
        raise fail("name", "expected a string")
    description = data.get("description") or ""
    det_raw = data.get("detections") or {}
    if not isinstance(det_raw, dict):
        raise fail("detections", "expected a mapping of detection preprocessing parameters")
    detections = build_params(DetectionParams, det_raw, prefix="detections", locate=locate)

    stages: dict[str, StageSpec] = {}
    for kind in KINDS:
        block = data.get(kind)
        if block is None:
            if kind not in OPTIONAL_KINDS:
                raise fail(kind, f"missing; every pipeline names a {kind} stage (use: one of "
                                 f"{', '.join(registry.names(kind))})")
            block = {"use": OPTIONAL_KINDS[kind]}
        if isinstance(block, str):
            block = {"use": block}
        if not isinstance(block, dict):
            raise fail(kind, "expected a mapping with `use:` and optional `params:`")
        for k in block:
            if k not in ("use", "params"):
                close = difflib.get_close_matches(k, ["use", "params"], n=1)
                hint = f"; did you mean '{close[0]}'?" if close else ""
                raise fail(f"{kind}.{k}", f"unknown key; a stage block has `use:` and `params:`{hint}")
        use = block.get("use")
        names = registry.names(kind)
        if not isinstance(use, str):
            raise fail(f"{kind}.use", f"expected a stage name, one of: {', '.join(names)}")
        entry = registry.get(kind, use)
        if entry is None:
            close = difflib.get_close_matches(use, names, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise fail(f"{kind}.use", f"unknown {kind} stage {use!r}; available: {', '.join(names) or '(none)'}{hint}")
        raw_params = block.get("params") or {}
        if not isinstance(raw_params, dict):
            raise fail(f"{kind}.params", "expected a mapping of parameters")
        params = build_params(entry.cls.Params, raw_params, prefix=f"{kind}.params", locate=locate)
        stages[kind] = StageSpec(kind, use, params, str(entry.provider))

    pipeline = Pipeline(name, description, source, detections, stages)
    _check_compatibility(pipeline, registry, fail)
    return pipeline


def _check_compatibility(p: Pipeline, registry: Registry, fail) -> None:
    reid = registry.get("reid", p.stages["reid"].name).cls
    appearance = registry.get("appearance", p.stages["appearance"].name).cls
    if appearance.active and not reid.active:
        raise fail("appearance.use", f"appearance stage {p.stages['appearance'].name!r} needs a reid stage "
                                     f"(reid.use is 'none')")
    if reid.active and not appearance.active:
        raise fail("reid.use", f"reid stage {p.stages['reid'].name!r} computes embeddings nobody uses "
                               f"(appearance.use is 'none')")
