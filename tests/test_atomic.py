"""The atomic writer's failure paths: whatever fails, the old target stays byte-identical and no
temporary `.part` file is left beside it. Errors are OSErrors (the writer may wrap them as a
user-facing MifkitError that is also an OSError, keeping the errno)."""

from __future__ import annotations

import errno
import os
import stat

import pytest

from mifkit.io import atomic
from mifkit.io.atomic import atomic_write_bytes, atomic_write_text

OLD = b"1,1,10.00,20.00,30.00,40.00,1.00,-1,-1,-1\n"
NEW = b"new content\n" * 1000


@pytest.fixture
def target(tmp_path):
    path = tmp_path / "out" / "SEQ.txt"
    path.parent.mkdir()
    path.write_bytes(OLD)
    return path


def _left_over(folder):
    return sorted(p.name for p in folder.iterdir() if p.name != "SEQ.txt")


def test_success_replaces_the_target_and_leaves_nothing_else(target):
    assert atomic_write_text(target, "é\n") == target
    assert target.read_bytes() == "é\n".encode("utf-8")
    assert _left_over(target.parent) == []


def test_a_failing_write_keeps_the_old_target(target, monkeypatch):
    real_fdopen = os.fdopen

    class FailingFile:
        def __init__(self, fd, mode):
            self.handle = real_fdopen(fd, mode)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.handle.close()

        def fileno(self):
            return self.handle.fileno()

        def write(self, data):
            self.handle.write(data[: len(data) // 2])  # half of it reaches the temporary file
            raise OSError(errno.EIO, "write failed")

    monkeypatch.setattr(atomic.os, "fdopen", FailingFile)
    with pytest.raises(OSError, match="write failed"):
        atomic_write_bytes(target, NEW)
    assert target.read_bytes() == OLD
    assert _left_over(target.parent) == []


def test_a_failing_rename_keeps_the_old_target(target, monkeypatch):
    seen = []

    def failing_replace(src, dst):
        seen.append(os.path.basename(src))
        assert os.path.getsize(src) == len(NEW)  # the complete new content was in the temporary file
        raise OSError(errno.EXDEV, "rename failed")

    monkeypatch.setattr(atomic.os, "replace", failing_replace)
    with pytest.raises(OSError, match="rename failed"):
        atomic_write_bytes(target, NEW)
    assert seen and seen[0].startswith(".SEQ.txt.") and seen[0].endswith(".part")
    assert target.read_bytes() == OLD
    assert _left_over(target.parent) == []


def test_a_full_disk_keeps_the_old_target(target, monkeypatch):
    def no_space(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(atomic.os, "fsync", no_space)  # where a full disk shows with delayed allocation
    with pytest.raises(OSError) as err:
        atomic_write_bytes(target, NEW)
    assert err.value.errno == errno.ENOSPC
    assert target.read_bytes() == OLD
    assert _left_over(target.parent) == []


def test_an_interrupt_between_write_and_rename_keeps_the_old_target(target, monkeypatch):
    def interrupted(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(atomic.os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        atomic_write_bytes(target, NEW)
    assert target.read_bytes() == OLD
    assert _left_over(target.parent) == []


def test_a_read_only_folder_keeps_the_old_target(target, monkeypatch):
    """A folder the user cannot write to: creating the temporary file fails before anything changes.
    As root (who may write anyway) the permission error is simulated at the same call."""
    folder = target.parent
    if os.geteuid() == 0:
        def denied(*args, **kwargs):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))

        monkeypatch.setattr(atomic.tempfile, "mkstemp", denied)
    else:
        folder.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        with pytest.raises(OSError) as err:
            atomic_write_bytes(target, NEW)
        assert err.value.errno == errno.EACCES
    finally:
        folder.chmod(stat.S_IRWXU)
    assert target.read_bytes() == OLD
    assert _left_over(folder) == []


def test_a_read_only_target_file_is_replaced_atomically_not_written_into(target):
    """A read-only result file in a writable folder: the rename replaces it (the old inode is never
    opened for writing), so a reader holding the old file still sees the old bytes."""
    target.chmod(stat.S_IRUSR)
    with target.open("rb") as reader:
        atomic_write_bytes(target, NEW)
        assert reader.read() == OLD
    assert target.read_bytes() == NEW
    assert _left_over(target.parent) == []
