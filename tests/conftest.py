"""Shared fixtures: paths to committed data and an in-process CLI runner."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from mifkit.cli import main

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
MINI_SEQ = DATA / "seq" / "MOT17-09-FRCNN-mini"
BAD = DATA / "bad"
SHARED_DATA = ROOT.parent / "shared" / "data"


@pytest.fixture
def cli(capsys):
    """Run `mifkit ARGS` in-process; returns (exit code, stdout, stderr)."""

    def run(*args: str) -> tuple[int, str, str]:
        code = main([str(a) for a in args])
        captured = capsys.readouterr()
        return code, captured.out, captured.err

    return run


def needs_shared(path: Path) -> Path:
    """Skip only when ../shared is not beside the repo at all (a fresh clone); where it is, the data
    must be there and readable, so a broken copy fails instead of skipping silently."""
    if not SHARED_DATA.parent.exists():
        pytest.skip(f"../shared not beside the repo (needed: {path})")
    if not path.exists():
        pytest.fail(f"../shared exists but {path} is missing")
    if not os.access(path, os.R_OK | (os.X_OK if path.is_dir() else 0)):
        pytest.fail(f"../shared exists but {path} is not readable")
    return path


@pytest.fixture
def torch_one_thread():
    """One torch intra-op thread for the test: on a shared 2-core machine two threads mostly wait for
    each other. The previous setting is restored afterwards."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
