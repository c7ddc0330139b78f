"""Tiny files that used to ask for gigabytes (issue 12) now stop cleanly under a 500 MB memory limit.

Each case runs `mifkit` in a child process with `resource.setrlimit(RLIMIT_DATA, 500 MB)`. RLIMIT_DATA
(heap and private mappings, which is where numpy arrays and YAML nodes live) is used rather than
RLIMIT_AS: the address space of a process that imports OpenCV is reserved far beyond what it uses,
and cv2's import itself crashes under a 500 MB RLIMIT_AS.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from helpers import MINI_SEQ, ROOT

resource = pytest.importorskip("resource")

LIMIT_MB = 500
CHILD = """
import resource, sys
resource.setrlimit(resource.RLIMIT_DATA, ({limit} * 2**20, {limit} * 2**20))
from mifkit.cli import main
code = main(sys.argv[1:])
# VmHWM is this process image's own peak; ru_maxrss would keep the forking parent's (pytest's) across exec
try:
    with open("/proc/self/status") as status:
        peak_kb = next(int(line.split()[1]) for line in status if line.startswith("VmHWM:"))
except (OSError, StopIteration):
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print("rc", code, "maxrss_mb", peak_kb // 1024)
"""


def run_limited(*args, timeout: float = 60) -> tuple[int, int, str]:
    """(exit code of mifkit's main, peak RSS in MB, stderr) of `mifkit ARGS` under the limit."""
    proc = subprocess.run([sys.executable, "-c", CHILD.format(limit=LIMIT_MB), *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-2000:]
    _, code, _, rss = proc.stdout.split()[-4:]
    return int(code), int(rss), proc.stderr


def test_the_limit_bites():
    """The harness is meaningful: a 600 MB array fails under it."""
    proc = subprocess.run([sys.executable, "-c",
                           f"import resource; resource.setrlimit(resource.RLIMIT_DATA, ({LIMIT_MB} * 2**20,) * 2)\n"
                           "import numpy as np\ntry:\n    np.ones(600 * 2**20 // 8)\nexcept MemoryError:\n"
                           "    print('MemoryError')\n"], capture_output=True, text=True, timeout=60)
    assert proc.stdout.strip() == "MemoryError", proc.stderr


def test_seq_length_1e9(tmp_path):
    seq = tmp_path / "huge"
    (seq / "det").mkdir(parents=True)
    (seq / "seqinfo.ini").write_text("[Sequence]\nname=huge\nframeRate=30\nseqLength=1000000000\n"
                                     "imWidth=640\nimHeight=480\n")
    (seq / "det" / "det.txt").write_text("1,-1,10,10,20,40,0.9\n")
    code, rss, err = run_limited("run", "kalman", "--data", seq, "--out", tmp_path / "out", "--quiet")
    assert code == 2 and "seqLength: 1000000000 is larger than the limit 1e+06" in err
    assert rss < LIMIT_MB and not (tmp_path / "out").exists()


def test_billion_laughs(tmp_path):
    levels = "a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + "".join(
        f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join(['*' + chr(97 + i)] * 10)}]\n" for i in range(9))
    path = tmp_path / "laughs.yaml"
    path.write_text(levels)
    code, rss, err = run_limited("show", path)
    assert code == 2 and "YAML expands to more than 100000 nodes" in err
    assert rss < LIMIT_MB


def test_history_1e6(tmp_path):
    code, rss, err = run_limited("run", "mift", "--set", "appearance.params.history=1000000", "--data", MINI_SEQ,
                                 "--out", tmp_path / "out", "--quiet")
    assert code == 2 and "appearance.params.history: expected a value <= 256" in err
    assert rss < LIMIT_MB and not (tmp_path / "out").exists()


def test_a_normal_run_fits_the_limit(tmp_path):
    """The limit is not so tight that it is what refuses the cases above."""
    code, rss, err = run_limited("run", "kalman", "--data", MINI_SEQ, "--out", tmp_path / "out", "--quiet")
    assert code == 0, err
    assert rss < LIMIT_MB and (tmp_path / "out" / f"{Path(MINI_SEQ).name}.txt").is_file()
