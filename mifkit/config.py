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
from typing import Any, Literal

import yaml

from mifkit.errors import MifkitError, read_text_file
from mifkit.params import Locate, as_dict, build_params, param
from mifkit.pipeline_files import resolve_pipeline_path
from mifkit.plugins import Registry
from mifkit.stages import KINDS

TOP_KEYS = ("name", "description", "extends", "detections") + KINDS
OPTIONAL_KINDS = {"camera": "none", "blocking": "none", "reid": "none", "appearance": "none", "refine": "none"}

Key = tuple[str, ...]
Locations = dict[Key, tuple[str, int | None]]


@dataclasses.dataclass(frozen=True)
class DetectionParams:
    """Detection preprocessing, applied per sequence before tracking."""

    score_scale: Literal["auto", "probability", "dpm", "rank", "anchors"] = param(
        "auto", "how raw detector scores map onto the normalised scale every score threshold uses "
                "(see docs/pipelines.md, 'Score thresholds'); auto: as given while scores lie in [0, 1], "
                "else their running rank")
    score_anchors: list[list[float]] | None = param(
        None, "score_scale anchors: [[raw, normalised], ...], increasing, linear in between")
    min_score: float | None = param(None, "drop detections whose normalised score is below this (null: keep all)")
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


# Limits on a pipeline YAML, checked on the parser's event stream BEFORE any node is built, so a
# "billion laughs" file (aliases of aliases) or 10k-deep nesting is refused in milliseconds instead
# of expanding into gigabytes or overflowing the recursion of YAML's composer.
MAX_YAML_BYTES = 1024 * 1024
MAX_YAML_DEPTH = 64  # nested mappings / lists
MAX_YAML_NODES = 100_000  # nodes after expanding every alias (pipelines hold a few hundred)
MAX_EXTENDS_DEPTH = 16  # pipelines in one `extends:` chain
MAX_PATH_BYTES = 1024  # an `extends:` path


def _yaml_error(err: Exception, path: str | Path, text: str, prefix: str = "invalid YAML") -> MifkitError:
    """A located one-line MifkitError from any PyYAML error (scanner, parser, reader, constructor)."""
    if isinstance(err, yaml.reader.ReaderError):  # a control character or a bad byte in the text
        line = text[:err.position].count("\n") + 1
        char = err.character if isinstance(err.character, str) else chr(err.character)
        return MifkitError(f"{prefix}: control character {char!r} is not allowed", file=path, line=line)
    mark = getattr(err, "problem_mark", None) or getattr(err, "context_mark", None)
    return MifkitError(f"{prefix}: {_yaml_problem(err)}", file=path,
                       line=mark.line + 1 if mark is not None else None)


def _mark_line(mark: Any) -> int | None:
    return None if mark is None else mark.line + 1


def check_yaml_limits(text: str, source: str | Path) -> None:
    """Refuse YAML text beyond MAX_YAML_BYTES, MAX_YAML_DEPTH or MAX_YAML_NODES (aliases expanded).

    Walks the parser's events (the parser is iterative, unlike the composer), counting each alias
    as the size of what it refers to, and stops at the first limit crossed."""
    if len(text.encode("utf-8", "surrogatepass")) > MAX_YAML_BYTES:
        raise MifkitError(f"YAML larger than {MAX_YAML_BYTES} bytes (MAX_YAML_BYTES)", file=source)
    sizes: dict[str, int] = {}  # anchor -> expanded node count
    stack: list[list] = []  # open collections: [expanded size so far, anchor]
    total = 0
    try:
        for event in yaml.parse(text, Loader=yaml.SafeLoader):
            if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
                stack.append([1, event.anchor])
                total += 1
                if len(stack) > MAX_YAML_DEPTH:
                    raise MifkitError(f"YAML nested deeper than {MAX_YAML_DEPTH} levels (MAX_YAML_DEPTH)",
                                      file=source, line=_mark_line(event.start_mark))
                continue
            if isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
                size, anchor = stack.pop()
            elif isinstance(event, yaml.ScalarEvent):
                size, anchor = 1, event.anchor
                total += 1
            elif isinstance(event, yaml.AliasEvent):
                size, anchor = sizes.get(event.anchor or "", 1), None
                total += size
            else:
                continue
            if anchor is not None:
                sizes[anchor] = size
            if stack:
                stack[-1][0] += size
            if total > MAX_YAML_NODES:
                raise MifkitError(f"YAML expands to more than {MAX_YAML_NODES} nodes (MAX_YAML_NODES; "
                                  f"aliases count as what they repeat)", file=source,
                                  line=_mark_line(event.start_mark))
    except yaml.YAMLError as err:
        raise _yaml_error(err, source, text) from None


def _load_located(path: Path) -> tuple[Any, Locations]:
    text = read_text_file(path, "pipeline file", max_bytes=MAX_YAML_BYTES)
    check_yaml_limits(text, path)
    try:
        loader = yaml.SafeLoader(text)
        node = loader.get_single_node()
    except yaml.YAMLError as err:
        raise _yaml_error(err, path, text) from None
    locations: Locations = {}
    if node is None:
        return {}, locations

    def walk(n: yaml.Node, key: Key) -> Any:
        if isinstance(n, yaml.MappingNode):
            out: dict = {}
            for knode, vnode in n.value:
                try:
                    k = loader.construct_object(knode, deep=True)
                except (yaml.YAMLError, ValueError, TypeError, OverflowError) as err:
                    raise MifkitError(f"invalid YAML key: {_yaml_problem(err)}", file=path,
                                      line=knode.start_mark.line + 1) from None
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
        except (yaml.YAMLError, ValueError, TypeError, OverflowError) as err:
            raise MifkitError(f"invalid YAML value: {_yaml_problem(err)}", file=path,
                              line=n.start_mark.line + 1) from None

    try:
        data = walk(node, ())
    finally:
        loader.dispose()
    return data, locations


def _yaml_problem(err: Exception) -> str:
    """The first line of a construction error, without PyYAML's multi-line mark rendering."""
    problem = getattr(err, "problem", None)
    if problem:
        return problem
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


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
    try:
        path = path.resolve()
    except (OSError, RuntimeError, ValueError) as err:
        raise MifkitError(f"cannot resolve pipeline path: {type(err).__name__}", file=_short(path)) from None
    if len(seen) >= MAX_EXTENDS_DEPTH:
        raise MifkitError(f"`extends` chain longer than {MAX_EXTENDS_DEPTH} pipelines (MAX_EXTENDS_DEPTH)",
                          file=path)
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
    line = loc[("extends",)][1]
    shown = repr(base_ref) if len(base_ref) <= 80 else repr(base_ref[:77]) + "..."
    if "\x00" in base_ref or len(base_ref.encode("utf-8", "surrogatepass")) > MAX_PATH_BYTES:
        raise MifkitError(f"expected a path of at most {MAX_PATH_BYTES} bytes without NUL, got {shown}",
                          file=path, line=line, key="extends")
    if Path(base_ref).suffix.lower() not in (".yaml", ".yml"):
        # Only pipeline files are read: a system file named here is never opened (nor echoed).
        raise MifkitError(f"expected a .yaml or .yml pipeline file, got {shown}", file=path, line=line,
                          key="extends")
    base_path = (path.parent / base_ref)
    try:
        found = base_path.is_file()
    except (OSError, ValueError):
        found = False
    if not found:
        raise MifkitError(f"base pipeline {shown} not found (resolved to {_short(base_path)})",
                          file=path, line=line, key="extends")
    base, base_loc = _load_chain(base_path, seen + (path,))
    own = {k: v for k, v in data.items() if k != "extends"}
    base = {k: v for k, v in base.items() if k not in ("name", "description")}
    merged = _merge(base, own, base_loc, loc, ())
    base_loc.update({k: v for k, v in loc.items() if k != ("extends",)})
    return merged, base_loc


def _short(path: str | Path) -> str:
    text = str(path)
    return text if len(text) <= 200 else text[:197] + "..."


def parse_override(text: str) -> tuple[Key, Any]:
    """`motion.params.alpha=1.3` -> (("motion", "params", "alpha"), 1.3); the value is YAML."""
    if "=" not in text:
        raise MifkitError(f"expected dotted.key=value, got {text!r}", key="--set")
    dotted, raw = text.split("=", 1)
    key = tuple(part for part in dotted.strip().split("."))
    if not all(key):
        raise MifkitError(f"malformed key {dotted!r}", key="--set")
    shown = repr(raw) if len(raw) <= 80 else repr(raw[:77]) + "..."
    try:
        check_yaml_limits(raw, "--set")
        value = yaml.safe_load(raw) if raw.strip() else None
    except MifkitError as err:
        raise MifkitError(f"value of {dotted} is not valid YAML: {err.message}", key="--set") from None
    except (yaml.YAMLError, ValueError, TypeError, OverflowError):
        raise MifkitError(f"value of {dotted} is not valid YAML: {shown}", key="--set") from None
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
    if detections.score_scale == "anchors" or detections.score_anchors is not None:
        from mifkit.scores import make_score_scale

        try:
            make_score_scale("anchors", detections.score_anchors)
        except MifkitError as err:
            raise fail(err.key or "detections.score_anchors", err.message) from None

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
        check_stage_params(entry.cls, params, f"{kind}.params", locate)
        stages[kind] = StageSpec(kind, use, params, str(entry.provider))

    pipeline = Pipeline(name, description, source, detections, stages)
    _check_compatibility(pipeline, registry, fail)
    return pipeline


def check_stage_params(cls: type, params: Any, prefix: str, locate: Locate | None = None) -> None:
    """The stage's own `check(params)` (what its fields' types and bounds cannot say), with the error
    located at the YAML key of the parameter it names."""
    try:
        cls.check(params)  # type: ignore[attr-defined]  # every registered stage class is a Stage
    except MifkitError as err:
        key = f"{prefix}.{err.key}" if err.key else prefix
        file, line = locate(key) if locate else (None, None)
        raise MifkitError(err.message, file=file, line=line, key=key) from None


def _check_compatibility(p: Pipeline, registry: Registry, fail) -> None:
    reid = registry.get("reid", p.stages["reid"].name).cls  # type: ignore[union-attr]  # validated above
    appearance = registry.get("appearance", p.stages["appearance"].name).cls  # type: ignore[union-attr]
    if appearance.active and not reid.active:
        raise fail("appearance.use", f"appearance stage {p.stages['appearance'].name!r} needs a reid stage "
                                     f"(reid.use is 'none')")
    if reid.active and not appearance.active:
        raise fail("reid.use", f"reid stage {p.stages['reid'].name!r} computes embeddings nobody uses "
                               f"(appearance.use is 'none')")
