"""User-facing errors. The CLI prints them on one line and exits with status 2."""

from __future__ import annotations

import os
import stat
from pathlib import Path


class MifkitError(Exception):
    """An error caused by the user's input (a file, a YAML key, a flag), not by a bug.

    `file`, `line` and `key` locate the problem; `str(err)` renders `file:line: key: message`.
    """

    def __init__(self, message: str, *, file: str | Path | None = None, line: int | None = None,
                 key: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.file = str(file) if file is not None else None
        self.line = line
        self.key = key

    def __str__(self) -> str:
        where = ""
        if self.file:
            where = self.file if self.line is None else f"{self.file}:{self.line}"
        parts = [p for p in (where, self.key) if p]
        # One line always: a newline inside a user's key or value is shown escaped, never printed.
        return ": ".join(parts + [self.message]).replace("\r", "\\r").replace("\n", "\\n")


# The largest user text file read (det/gt/result rows, camera-motion files, pipelines): MOT20's
# biggest det.txt is about 40 MB. The bound keeps `/dev/zero` or a huge file from filling memory.
MAX_TEXT_FILE_BYTES = 256 * 1024 * 1024


def _read_bounded(handle, max_bytes: int) -> bytes:
    """At most max_bytes + 1 bytes, read in chunks: read(n) would reserve n bytes up front."""
    chunks: list[bytes] = []
    size = 0
    while size <= max_bytes:
        chunk = handle.read(min(1 << 20, max_bytes + 1 - size))
        if not chunk:
            break
        chunks.append(chunk)
        size += len(chunk)
    return b"".join(chunks)


def read_text_file(path: str | Path, what: str, encoding: str = "utf-8", *,
                   max_bytes: int = MAX_TEXT_FILE_BYTES) -> str:
    """The text of a user's file, or a MifkitError naming the file and what it was expected to be.

    At most `max_bytes` are read (a device or a growing file cannot exhaust memory)."""
    try:
        with open(path, "rb") as handle:
            mode = os.fstat(handle.fileno()).st_mode
            if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
                raise MifkitError(f"{what} is a device, not a file", file=path)
            data = _read_bounded(handle, max_bytes)
    except FileNotFoundError:
        raise MifkitError(f"{what} not found", file=path) from None
    except OSError as err:
        raise MifkitError(f"cannot read {what}: {err.strerror or err}", file=path) from None
    if len(data) > max_bytes:
        raise MifkitError(f"{what} is larger than {max_bytes} bytes", file=path)
    try:
        text = data.decode(encoding)
    except UnicodeDecodeError as err:
        line = data[:err.start].count(b"\n") + 1
        raise MifkitError(f"{what} is not UTF-8 text", file=path, line=line) from None
    # Universal newlines, as Path.read_text gives them (a file saved on Windows parses the same).
    return text.replace("\r\n", "\n").replace("\r", "\n")
