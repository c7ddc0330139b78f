"""User-facing errors. The CLI prints them on one line and exits with status 2."""

from __future__ import annotations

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
        return ": ".join(parts + [self.message])


def read_text_file(path: str | Path, what: str, encoding: str = "utf-8") -> str:
    """The text of a user's file, or a MifkitError naming the file and what it was expected to be."""
    try:
        return Path(path).read_text(encoding=encoding)
    except FileNotFoundError:
        raise MifkitError(f"{what} not found", file=path) from None
    except UnicodeDecodeError:
        raise MifkitError(f"{what} is not UTF-8 text", file=path) from None
    except OSError as err:
        raise MifkitError(f"cannot read {what}: {err.strerror or err}", file=path) from None
