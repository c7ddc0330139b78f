"""Declared stage parameters: one dataclass per stage, validated against the pipeline YAML.

A stage declares its parameters as a frozen dataclass whose fields are made with `param(...)`.
The declaration is the single source of defaults: YAML files only override, so code and config
can never disagree on a default.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from typing import Any, Literal, Union, get_args, get_origin, get_type_hints

from mifkit.errors import MifkitError


def param(default: Any, doc: str, *, choices: tuple | None = None, ge: float | None = None,
          le: float | None = None, gt: float | None = None, lt: float | None = None) -> Any:
    """A declared parameter: its default, a one-line doc, and optional bounds or choices."""
    meta = {"doc": doc, "choices": choices, "ge": ge, "le": le, "gt": gt, "lt": lt}
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda: _copy(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _copy(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _copy(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_copy(v) for v in value]
    return value


@dataclasses.dataclass(frozen=True)
class NoParams:
    """For stages without parameters."""


@dataclasses.dataclass(frozen=True)
class ParamInfo:
    name: str
    type_name: str
    default: Any
    doc: str


def describe(params_cls: type) -> list[ParamInfo]:
    """Name, type, default and doc of every declared parameter (for `mifkit stages`)."""
    hints = get_type_hints(params_cls)
    out = []
    for f in dataclasses.fields(params_cls):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc]
        out.append(ParamInfo(f.name, type_name(hints[f.name]), default, f.metadata.get("doc", "")))
    return out


def type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return " | ".join(repr(a) for a in get_args(tp))
    if origin in (Union, types.UnionType):
        return " | ".join(type_name(a) for a in get_args(tp))
    if origin is not None:
        args = ", ".join(type_name(a) for a in get_args(tp))
        return f"{getattr(origin, '__name__', str(origin))}[{args}]"
    if tp is type(None):
        return "null"
    return getattr(tp, "__name__", str(tp))


Locate = typing.Callable[[str], tuple[str | None, int | None]]


def build_params(params_cls: type, raw: dict | None, *, prefix: str, locate: Locate | None = None) -> Any:
    """Validate `raw` (a mapping from YAML) against `params_cls` and return an instance.

    `prefix` is the dotted key of the params block (for messages); `locate(dotted_key)` returns
    the (file, line) a key came from, so errors point at the user's YAML.
    """
    raw = dict(raw or {})
    hints = get_type_hints(params_cls)
    fields = {f.name: f for f in dataclasses.fields(params_cls)}

    def fail(key: str, message: str) -> MifkitError:
        file, line = locate(key) if locate else (None, None)
        return MifkitError(message, file=file, line=line, key=key)

    for name in raw:
        if name not in fields:
            allowed = ", ".join(sorted(fields)) or "(none)"
            close = difflib.get_close_matches(str(name), list(fields), n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise fail(f"{prefix}.{name}", f"unknown parameter; allowed: {allowed}{hint}")
    values = {}
    for name, f in fields.items():
        if name not in raw:
            continue
        key = f"{prefix}.{name}"
        values[name] = _coerce(raw[name], hints[name], key, fail)
        _check_bounds(values[name], f.metadata, key, fail)
    return params_cls(**values)


def _coerce(value: Any, tp: Any, key: str, fail) -> Any:
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin in (Union, types.UnionType):
        errors = []
        for option in get_args(tp):
            try:
                return _coerce(value, option, key, fail)
            except MifkitError as err:
                errors.append(err)
        raise fail(key, f"expected {type_name(tp)}, got {_show(value)}")
    if tp is type(None):
        if value is None:
            return None
        raise fail(key, f"expected null, got {_show(value)}")
    if origin is Literal:
        choices = get_args(tp)
        if value in choices and type(value) is type(choices[choices.index(value)]):
            return value
        close = difflib.get_close_matches(str(value), [str(c) for c in choices], n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise fail(key, f"expected one of {', '.join(repr(c) for c in choices)}, got {_show(value)}{hint}")
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise fail(key, f"expected a boolean (true/false), got {_show(value)}")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise fail(key, f"expected an integer, got {_show(value)}")
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if not math.isfinite(float(value)):
                raise fail(key, f"expected a finite number, got {_show(value)}")
            return float(value)
        raise fail(key, f"expected a number, got {_show(value)}")
    if tp is str:
        if isinstance(value, str):
            return value
        raise fail(key, f"expected a string, got {_show(value)}")
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise fail(key, f"expected a list, got {_show(value)}")
        args = get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise fail(key, f"expected a list of {len(args)} items, got {len(value)}")
            return tuple(_coerce(v, a, f"{key}[{i}]", fail) for i, (v, a) in enumerate(zip(value, args)))
        item = args[0] if args else Any
        items = [_coerce(v, item, f"{key}[{i}]", fail) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise fail(key, f"expected a mapping, got {_show(value)}")
        kt, vt = get_args(tp) or (Any, Any)
        return {_coerce(k, kt, key, fail): _coerce(v, vt, f"{key}.{k}", fail) for k, v in value.items()}
    raise fail(key, f"unsupported parameter type {type_name(tp)}")


def _check_bounds(value: Any, meta: typing.Mapping, key: str, fail) -> None:
    if meta.get("choices") is not None and value not in meta["choices"]:
        raise fail(key, f"expected one of {', '.join(map(repr, meta['choices']))}, got {_show(value)}")
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return
    for bound, ok, word in (("ge", lambda v, b: v >= b, ">="), ("le", lambda v, b: v <= b, "<="),
                            ("gt", lambda v, b: v > b, ">"), ("lt", lambda v, b: v < b, "<")):
        b = meta.get(bound)
        if b is not None and not ok(value, b):
            raise fail(key, f"expected a value {word} {b}, got {_show(value)}")


def _show(value: Any) -> str:
    if isinstance(value, str):
        return repr(value)
    if value is None:
        return "null"
    return f"{value!r} ({type(value).__name__})"


def as_dict(params: Any) -> dict:
    """Plain-data view of a params instance (for `mifkit show` and run metadata)."""
    return {f.name: _copy(getattr(params, f.name)) for f in dataclasses.fields(params)}
