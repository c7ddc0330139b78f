"""Shared fixtures: an in-process CLI runner, one torch thread."""

from __future__ import annotations

import pytest

from mifkit.cli import main

# Paths and helpers live in tests/helpers.py (tests import them from there); this file holds fixtures.


@pytest.fixture
def cli(capsys):
    """Run `mifkit ARGS` in-process; returns (exit code, stdout, stderr)."""

    def run(*args: str) -> tuple[int, str, str]:
        code = main([str(a) for a in args])
        captured = capsys.readouterr()
        return code, captured.out, captured.err

    return run


@pytest.fixture
def torch_one_thread():
    """One torch intra-op thread for the test: on a shared 2-core machine two threads mostly wait for
    each other. The previous setting is restored afterwards."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
