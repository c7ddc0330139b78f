"""Throwaway virtual environments for the install tests (the example plugin, the mifkit wheel).

The developer's venv is never modified: pip installs into, and uninstalls from, the new venv only,
and every command runs in a subprocess with its own working folder.
"""

from __future__ import annotations

import os
import subprocess
import sysconfig
import venv
from pathlib import Path


def clean_env(**extra: str) -> dict[str, str]:
    """This process's environment without the plugin allow-list, plus `extra`."""
    env = {k: v for k, v in os.environ.items() if k != "MIFKIT_PLUGINS"}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    env.update(extra)
    return env


def run_in(cmd, cwd, **extra_env: str) -> subprocess.CompletedProcess:
    """Run `cmd` (any path-likes) in `cwd`, capturing text output."""
    return subprocess.run([str(c) for c in cmd], cwd=cwd, env=clean_env(**extra_env), capture_output=True,
                          text=True, timeout=180)


def make_venv(path: Path) -> tuple[Path, Path]:
    """A fresh venv whose site also sees this interpreter's site-packages (mifkit, pip, setuptools).

    `--system-site-packages` is not enough when the tests already run inside a venv: it exposes the
    *base* interpreter's site-packages, not this venv's. Instead a .pth line calls site.addsitedir on
    this interpreter's site-packages, behind the new venv's own (processing its .pth files, so an
    editable mifkit install keeps working). What is installed into the new venv comes first on
    sys.path, so it shadows the same package of the parent. Returns (python, purelib).
    """
    venv.EnvBuilder(with_pip=False).create(path)
    python = path / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    purelib = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    parents = dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib"))
    (Path(purelib) / "_mifkit_parent_site.pth").write_text(
        "".join(f"import site; site.addsitedir({p!r})\n" for p in parents))
    return python, Path(purelib)
