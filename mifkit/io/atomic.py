"""Atomic file writes: a crash never leaves a half-written result that looks complete.

Every output file of mifkit (result files, eval JSON, ablation tables, camera-motion caches) is
written here, so three promises hold for all of them:

* the file appears whole or not at all (temporary file beside it, fsync, rename);
* it gets the permissions a plain `open(path, "w")` would give, `0o666 & ~umask`, also when it
  replaces an existing file (the new content is a new file; its old mode is not kept);
* a temporary file left behind by a killed run (`.<name>.XXXXXXXX.part`, this writer's own
  pattern, in the same folder) is removed before the same target is written again.

A failed write (full disk, read-only file system, a file where a folder should be) raises
`OutputError`, a `MifkitError` (one line, exit 2) that is also an `OSError`.
"""

from __future__ import annotations

import contextlib
import errno as errno_codes
import os
import re
import tempfile
import threading
from pathlib import Path
from typing import BinaryIO, Iterator

from mifkit.errors import MifkitError

_UMASK_LOCK = threading.Lock()
# tempfile.mkstemp names: prefix + 8 characters of this alphabet + suffix.
_RANDOM_PART = r"[a-z0-9_]{8}"


class OutputError(MifkitError, OSError):
    """Writing an output file failed for a reason outside mifkit (disk full, read-only, permissions)."""

    def __init__(self, message: str, *, file: str | Path | None = None, errno: int | None = None) -> None:
        super().__init__(message, file=file)
        self.errno = errno


def current_umask() -> int:
    """The process umask, read without changing it where the OS tells it (Linux /proc)."""
    try:
        with open("/proc/self/status", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    with _UMASK_LOCK:  # elsewhere: set and restore it at once
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def remove_stale_parts(path: str | os.PathLike) -> list[Path]:
    """Delete `.<name>.XXXXXXXX.part` files of target `path` (left by a killed run); returns them.

    Only regular files in the target's own folder that match this writer's pattern are touched."""
    path = Path(path)
    pattern = re.compile(re.escape(f".{path.name}.") + _RANDOM_PART + re.escape(".part"))
    removed: list[Path] = []
    try:
        entries = list(os.scandir(path.parent))
    except OSError:
        return removed
    for entry in entries:
        if pattern.fullmatch(entry.name) and entry.is_file(follow_symlinks=False):
            try:
                os.unlink(entry.path)
                removed.append(Path(entry.path))
            except FileNotFoundError:
                pass
    return removed


def _output_error(err: OSError, path: Path) -> OutputError:
    reason = err.strerror or str(err)
    if err.errno == errno_codes.ENOSPC:
        reason = "no space left on device"
    elif err.errno == errno_codes.EROFS:
        reason = "read-only file system"
    elif err.errno in (errno_codes.ENOTDIR, errno_codes.EEXIST) and not path.parent.is_dir():
        reason = "a file is in the way of its folder"
    elif err.errno == errno_codes.EISDIR:
        reason = "a folder is in the way"
    return OutputError(f"cannot write output file: {reason}", file=path, errno=err.errno)


@contextlib.contextmanager
def atomic_stream(path: str | os.PathLike) -> Iterator[BinaryIO]:
    """A binary file to write `path` through: a temporary file beside it, fsynced and renamed over
    `path` when the block ends normally, deleted when it raises. For outputs written as they are
    produced (a live stream's online tracks), so memory does not grow with the stream."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.is_dir():
            raise IsADirectoryError(errno_codes.EISDIR, "is a folder", str(path))
        remove_stale_parts(path)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    except OSError as err:
        raise _output_error(err, path) from None
    try:
        with os.fdopen(fd, "wb") as handle:
            os.fchmod(handle.fileno(), 0o666 & ~current_umask())
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException as err:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(err, OSError) and not isinstance(err, MifkitError):
            raise _output_error(err, path) from None
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write `data` to a temporary file beside `path`, fsync it, then rename it over `path`."""
    with atomic_stream(path) as handle:
        handle.write(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))
