"""Where a pipeline argument points: a YAML path, or the name of a pipeline shipped with mifkit.

The shipped pipelines are package data (`mifkit/pipelines/`, in the repository a symlink to the
top-level `pipelines/` the docs name), so `mifkit run mift` and `Tracker("mift")` work from an
installed wheel with no checkout around. A path that exists always wins, so a user's own `mift.yaml`
in the working folder is never shadowed by the shipped one.
"""

from __future__ import annotations

import difflib
from pathlib import Path

from mifkit.errors import MifkitError

SHIPPED_DIR = Path(__file__).resolve().parent / "pipelines"
SUFFIXES = (".yaml", ".yml")


def shipped_pipelines() -> dict[str, Path]:
    """Shipped pipeline names (file stems, sorted) -> their files; ablation tables are not pipelines."""
    if not SHIPPED_DIR.is_dir():
        return {}
    files = [p for p in SHIPPED_DIR.iterdir() if p.suffix in SUFFIXES and p.is_file()]
    return {p.stem: p for p in sorted(files, key=lambda p: p.name)}


def _looks_like_name(text: str) -> bool:
    return bool(text) and "/" not in text and "\\" not in text and not text.startswith(".")


def _shown(text: str, limit: int = 120) -> str:
    """The argument as an error message may echo it: printable and bounded (it may be hostile)."""
    if text.isprintable() and len(text) <= limit:
        return text
    return repr(text[:limit]) + ("..." if len(text) > limit else "")


def _kind_of(path: Path) -> str | None:
    """Whether `path` is a "file", a "dir" or absent (None); a path the OS refuses (too long, NUL)
    counts as absent rather than crashing."""
    try:
        if path.is_file():
            return "file"
        return "dir" if path.is_dir() else None
    except (OSError, ValueError):
        return None


def resolve_pipeline_path(name_or_path: str | Path) -> Path:
    """The pipeline file for a path or a shipped name (`mift`, `mift.yaml`); MifkitError if neither."""
    text = str(name_or_path)
    if not text:
        raise MifkitError("expected a pipeline YAML path or a shipped pipeline name, got an empty string",
                          key="pipeline")
    path = Path(text)
    kind = _kind_of(path)
    if kind == "file":
        return path
    if kind == "dir":
        raise MifkitError("expected a pipeline YAML file, got a folder", file=_shown(text))
    shipped = shipped_pipelines()
    if _looks_like_name(text):
        stem = text[: -len(path.suffix)] if path.suffix in SUFFIXES else text
        if stem in shipped:
            return shipped[stem]
    stem = path.stem if path.suffix in SUFFIXES else path.name
    close = difflib.get_close_matches(stem[:200], list(shipped), n=1)
    hint = f"; did you mean '{close[0]}'?" if close else ""
    names = ", ".join(shipped) or f"none found in {SHIPPED_DIR}"
    raise MifkitError(f"pipeline file not found, and not a shipped pipeline name (shipped: {names}){hint}",
                      file=_shown(text))
