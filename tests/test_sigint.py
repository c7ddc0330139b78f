"""Ctrl-C during `mifkit run --jobs 2` must end the run with status 130 (issue 12, item 10).

Cause of the swallowed SIGINT: when the signal lands while the parent forks a worker, CPython raises
the KeyboardInterrupt inside an at-fork callback (logging registers one, `_releaseLock`), reports it
as "Exception ignored" and drops it; the run goes on and exits 0. The test makes that timing
certain: an at-fork hook sends SIGINT to the parent right after every fork.
"""

from __future__ import annotations

import subprocess
import sys

from helpers import MINI_SEQ, ROOT

# A shell that starts the suite in the background without job control (`cmd &` in a script) leaves SIGINT
# ignored in every child, and Python then installs no handler for it; the test is about mifkit's handling
# of a Ctrl-C, so the child first takes Python's default handler, as a terminal gives it.
CHILD = """
import os, signal, sys
signal.signal(signal.SIGINT, signal.default_int_handler)
os.register_at_fork(after_in_parent=lambda: os.kill(os.getpid(), signal.SIGINT))
from mifkit.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_sigint_during_a_worker_fork_is_not_swallowed(tmp_path):
    data = tmp_path / "data"
    for name in ("a", "b", "c"):
        seq = data / name
        (seq / "det").mkdir(parents=True)
        info = (MINI_SEQ / "seqinfo.ini").read_text().replace("name=MOT17-09-FRCNN-mini", f"name={name}")
        (seq / "seqinfo.ini").write_text(info)
        (seq / "det" / "det.txt").write_bytes((MINI_SEQ / "det" / "det.txt").read_bytes())
    proc = subprocess.run([sys.executable, "-c", CHILD, "run", "kalman", "--data", str(data), "--out",
                           str(tmp_path / "out"), "--quiet", "--jobs", "2"], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 130, (proc.returncode, proc.stderr[-1000:])
    assert "mifkit: interrupted" in proc.stderr
