"""Where mifkit may write: result names that cannot leave the output folder, and output folders
checked before any tracking work starts (a read-only disk found after an hour of tracking is lost work).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from mifkit.errors import MifkitError

# A sequence name becomes a file name (`<name>.txt`, `GMC-<name>.source.json`, and the writer's
# temporary `.<name>.txt.XXXXXXXX.part`); 200 UTF-8 bytes leave room for those inside the usual
# 255-byte limit of a file name.
MAX_NAME_BYTES = 200

_CONTROL = re.compile(r"[\x00-\x1f\x7f]")


def name_problem(name: object) -> str | None:
    """Why `name` is not a safe bare file stem, or None when it is (one rule for every writer)."""
    if not isinstance(name, str):
        return f"expected a string, got {type(name).__name__}"
    if not name.strip():
        return "empty name"
    if name != name.strip():
        return "leading or trailing whitespace"
    if "\x00" in name:
        return "contains a NUL character"
    if _CONTROL.search(name):
        return "contains a control character"
    if "/" in name or "\\" in name:
        return "contains a path separator"
    if ".." in name:
        return "contains '..'"
    if name.startswith("."):
        return "starts with '.' (hidden file)"
    if os.path.isabs(name) or re.match(r"^[A-Za-z]:", name):
        return "is an absolute path"
    if len(name.encode("utf-8", "surrogatepass")) > MAX_NAME_BYTES:
        return f"longer than {MAX_NAME_BYTES} bytes (MAX_NAME_BYTES)"
    return None


def check_name(name: object, *, file: str | Path | None = None, key: str | None = None) -> str:
    """`name` when it is a safe bare file stem (like MOT17-05-FRCNN), else a MifkitError at file/key."""
    problem = name_problem(name)
    if problem is not None:
        shown = repr(name) if len(repr(name)) <= 80 else repr(name)[:77] + "..."
        raise MifkitError(f"unsafe sequence name {shown}: {problem}; expected a bare file name like "
                          f"MOT17-05-FRCNN", file=file, key=key)
    return name  # type: ignore[return-value]


def safe_output_path(out_dir: str | os.PathLike, name: str, suffix: str = "") -> Path:
    """`out_dir/<name><suffix>`, refusing any name whose file would resolve outside `out_dir`.

    Every write of a file named after user data goes through here: the name is checked as a bare
    stem and the resolved parent must be `out_dir` itself, so `..`, absolute names, separators and
    symlinked tricks in the name cannot leave the folder the user named."""
    stem = check_name(name)
    if "/" in suffix or "\\" in suffix or "\x00" in suffix:
        raise ValueError(f"suffix {suffix!r} must not contain a separator")  # a programming error
    real_dir = os.path.realpath(out_dir)
    resolved = os.path.normpath(os.path.join(real_dir, stem + suffix))
    if os.path.dirname(resolved) != real_dir or os.path.basename(resolved) != stem + suffix:
        raise MifkitError(f"refusing to write {stem + suffix!r}: it resolves outside the output folder",
                          file=os.fspath(out_dir))
    # An existing symlink at the target is replaced by the atomic rename, never written through.
    return Path(out_dir) / (stem + suffix)


def _first_existing(path: Path) -> Path:
    """`path` or its nearest ancestor that exists (an output folder is created on first write)."""
    path = Path(os.path.abspath(path))
    while not os.path.lexists(path) and path != path.parent:
        path = path.parent
    return path


def check_output_dir(path: str | os.PathLike, *, key: str = "--out") -> Path:
    """Refuse an output folder that cannot be created or written, before any work is done.

    Nothing is created here; the folder appears with its first result file."""
    path = Path(path)
    if len(os.fsencode(os.path.abspath(path))) > 4000:
        raise MifkitError("output path is too long", key=key)
    if any(len(part.encode("utf-8", "surrogatepass")) > 255 for part in path.parts):
        raise MifkitError("a component of the output path is longer than 255 bytes", file=_short(path), key=key)
    existing = _first_existing(path)
    if not existing.is_dir():
        what = "is a file" if existing == Path(os.path.abspath(path)) else f"lies under the file {existing}"
        raise MifkitError(f"output folder {what}; expected a folder (or a path that can be created)",
                          file=path, key=key)
    if not os.access(existing, os.W_OK | os.X_OK):
        raise MifkitError(f"output folder is not writable: {_why_unwritable(existing)}", file=path, key=key)
    return path


def check_output_file(path: str | os.PathLike, *, key: str) -> Path:
    """Refuse an output file path that is a folder or sits where nothing can be written."""
    path = Path(path)
    if path.is_dir():
        raise MifkitError("is a folder; expected a file name", file=path, key=key)
    if path.name in ("", ".", ".."):
        raise MifkitError("expected a file name", file=path, key=key)
    check_output_dir(path.parent if str(path.parent) else Path("."), key=key)
    if path.exists() and not os.access(path, os.W_OK) and not os.access(path.parent, os.W_OK):
        raise MifkitError("file is not writable", file=path, key=key)
    return path


def _why_unwritable(folder: Path) -> str:
    try:
        if os.statvfs(folder).f_flag & os.ST_RDONLY:
            return f"{folder} is on a read-only file system"
    except OSError:
        pass
    return f"no write permission on {folder}"


def _short(path: Path) -> str:
    text = str(path)
    return text if len(text) <= 120 else text[:117] + "..."
