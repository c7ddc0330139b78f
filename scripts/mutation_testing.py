"""Mutation testing (mutmut 3) of the algorithm modules, one module at a time, in copies of the repo.

    nice -n 10 .venv/bin/python scripts/mutation_testing.py                 # every module
    nice -n 10 .venv/bin/python scripts/mutation_testing.py blocking io     # some modules

Each module is mutated in its own copy of the working tree under a temporary folder (mutmut writes a
`mutants/` folder where it runs, so never here), with the module's files as `only_mutate` and only
the module's own unit tests as the test selection (the end-to-end tests cover everything and would
make each mutant cost seconds). `[tool.mutmut]` in pyproject.toml holds the settings shared by all
modules. Prints per module: mutants, killed, survived, no tests, timeouts, kill rate; writes the
survivors (mutmut's names) to OUT/survivors-<module>.txt and the table to OUT/summary.txt
(`--out`, default runs/mutation). About 20 minutes for all modules on a 2-core machine.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# module -> (files mutmut mutates, test files that judge them)
MODULES: dict[str, tuple[list[str], list[str]]] = {
    "blocking": (["plugins/mifkit_plugins/blocking.py"], ["tests/test_blocking.py"]),
    "motion": (["plugins/mifkit_plugins/motion/*"],
               ["tests/test_motion_kalman.py", "tests/test_lifecycle_motion.py", "tests/test_motion_ego.py",
                "tests/test_boundaries.py"]),
    "appearance": (["plugins/mifkit_plugins/appearance.py"], ["tests/test_appearance.py", "tests/test_boundaries.py"]),
    "association": (["plugins/mifkit_plugins/association.py", "plugins/mifkit_plugins/association_appearance.py"],
                    ["tests/test_association_mif.py", "tests/test_appearance_association.py",
                     "tests/test_appearance_failsafe.py", "tests/test_boundaries.py"]),
    "lifecycle": (["plugins/mifkit_plugins/lifecycle.py"],
                  ["tests/test_lifecycle_motion.py", "tests/test_interpolation_scores.py", "tests/test_boundaries.py"]),
    "assignment": (["mifkit/assignment.py"], ["tests/test_assignment.py"]),
    "io": (["mifkit/io/*", "mifkit/geometry.py"],
           ["tests/test_io.py", "tests/test_atomic.py", "tests/test_boundaries.py", "tests/test_detection_formats.py",
            "tests/test_hostile_inputs.py"]),
}
# Tests written against a module's surviving mutants (tests/test_mutation_kills_<module>[_<part>].py) judge it too.
KILLS = "tests/test_mutation_kills_{}*.py"
STATUSES = ("killed", "survived", "no tests", "timeout", "suspicious", "skipped", "segfault")


def copy_tree(dst: Path) -> None:
    """Tracked and untracked-but-not-ignored files of this working tree (what a fresh clone would hold)."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT, check=True,
                           capture_output=True).stdout.decode().split("\0")
    for rel in filter(None, files):
        src = ROOT / rel
        # a committed symlink to a folder (mifkit/pipelines -> ../pipelines) is not a file: kept as a link
        if (src.is_file() or src.is_symlink()) and not rel.startswith("mutants/"):
            target = dst / _in_copy(rel)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, target, follow_symlinks=False)
    # mutmut imports the mutants from mutants/ on sys.path, which must exist when Python starts
    # (else the editable install's finder serves the original modules)
    (dst / "mutants").mkdir()
    # mutmut copies only the Python sources of mifkit/ into mutants/: the shipped pipelines that
    # `Tracker("mi")` resolves by name through mifkit/pipelines are linked in ahead of it
    (dst / "mutants" / "mifkit").mkdir()
    (dst / "mutants" / "mifkit" / "pipelines").symlink_to(dst / "pipelines", target_is_directory=True)


def _in_copy(rel: str) -> str:
    """Where a repo path lies in the copy: mutmut names a mutant after its file's path, so the
    built-in stage package sits at the top (mifkit_plugins/, as it is imported) instead of plugins/."""
    return rel[len("plugins/"):] if rel.startswith("plugins/mifkit_plugins/") else rel


def configure(copy: Path, files: list[str], tests: list[str], deselect: list[str] | tuple[str, ...] = ()) -> None:
    """Replace [tool.mutmut]'s only_mutate and test selection in the copy's pyproject.toml; `deselect`:
    pytest node ids left out (a test that fails on the unmutated tree stops mutmut before it starts)."""
    pyproject = copy / "pyproject.toml"
    text = pyproject.read_text(encoding="utf-8")
    tests = [t for t in tests if (copy / t).exists()]
    files = [_in_copy(f) for f in files]
    text = re.sub(r"(?m)^source_paths = \[.*?\]$", 'source_paths = ["mifkit", "mifkit_plugins"]', text)
    text = re.sub(r"(?m)^only_mutate = \[.*?\]$", "only_mutate = " + repr(files).replace("'", '"'), text, flags=re.S)
    text = re.sub(r"(?m)^pytest_add_cli_args_test_selection = \[.*?\]$",
                  "pytest_add_cli_args_test_selection = " + repr(tests).replace("'", '"'), text, flags=re.S)
    # mutmut runs the tests from mutants/, so the fixtures that tests find beside the package
    # (helpers.ROOT: examples/, pipelines/) must be copied there too
    if deselect:
        extra = "".join(f', "--deselect", "{node}"' for node in deselect)
        text = re.sub(r"(?m)^(pytest_add_cli_args = \[.*?)\]$", lambda m: m.group(1) + extra + "]", text)
    if not re.search(r"(?m)^also_copy = ", text):
        text = text.replace("[tool.mutmut]\n", '[tool.mutmut]\nalso_copy = ["examples", "pipelines"]\n', 1)
    pyproject.write_text(text, encoding="utf-8")


def parse_results(text: str) -> dict[str, str]:
    """`mutmut results --all true` lines ('    name: status') -> {name: status}."""
    out = {}
    for line in text.splitlines():
        name, sep, status = line.strip().rpartition(": ")
        if sep and status in STATUSES:
            out[name] = status
    return out


# One process prints every survivor's diff (mutmut's own diff code); `mutmut show` per mutant costs
# a second or more of start-up each, minutes for a module with a few hundred survivors.
_DIFFS = """
import sys
from mutmut.mutation.diff_apply import find_mutant, get_diff_for_mutant
for line in sys.stdin.read().splitlines():
    name, status = line.split(" ", 1)
    print(f"# {name}: {status}")
    print(get_diff_for_mutant(name, path=find_mutant(name).path))
"""


def survivor_diffs(survivors: list[str], results: dict[str, str], copy: Path, env: dict[str, str]) -> list[str]:
    """`# name: status` and the diff of each survivor; falls back to `mutmut show` per mutant where
    mutmut's internals moved (they are not a public API)."""
    listing = "".join(f"{m} {results[m]}\n" for m in survivors)
    done = subprocess.run([sys.executable, "-c", _DIFFS], cwd=copy, env=env, input=listing, capture_output=True,
                          text=True, check=False)
    if done.returncode == 0:
        return [done.stdout]
    return [subprocess.run([sys.executable, "-m", "mutmut", "show", m], cwd=copy, env=env, capture_output=True,
                           text=True, check=False).stdout for m in survivors]


def run_module(name: str, work: Path, out: Path, max_children: int,
               deselect: list[str] | tuple[str, ...] = (), examples: int = 0) -> dict[str, str]:
    files, tests = MODULES[name]
    tests = [*tests, *sorted(p.relative_to(ROOT).as_posix() for p in ROOT.glob(KILLS.format(name)))]
    copy = work / name
    copy_tree(copy)
    configure(copy, files, tests, deselect)
    env = dict(os.environ, PYTHONPATH=str(copy / "mutants"))
    if examples:  # hypothesis properties with this many fixed examples (tests/test_blocking.py reads it)
        env["MIFKIT_HYPOTHESIS_EXAMPLES"] = str(examples)
    mutmut = [sys.executable, "-m", "mutmut"]
    log = out / f"mutmut-{name}.log"
    with log.open("w") as handle:
        subprocess.run(mutmut + ["run", "--max-children", str(max_children)], cwd=copy, env=env,
                       stdout=handle, stderr=subprocess.STDOUT, check=False)
    listing = subprocess.run(mutmut + ["results", "--all", "true"], cwd=copy, env=env, capture_output=True,
                             text=True, check=False).stdout
    results = parse_results(listing)
    # Diffs of the mutants that ran and lived; the untested ones only by name (one `mutmut show` each
    # costs a second, and a module without unit tests has hundreds).
    survivors = [m for m, s in sorted(results.items()) if s not in ("killed", "no tests")]
    lines = [f"# {m}: no tests" for m, s in sorted(results.items()) if s == "no tests"]
    lines += survivor_diffs(survivors, results, copy, env)
    (out / f"survivors-{name}.txt").write_text("\n".join(lines), encoding="utf-8")
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("modules", nargs="*", choices=[[], *MODULES], default=[], metavar="MODULE",
                        help=f"modules to mutate (default all: {', '.join(MODULES)})")
    parser.add_argument("--out", default=str(ROOT / "runs" / "mutation"))
    parser.add_argument("--max-children", type=int, default=2, help="mutants tested in parallel")
    parser.add_argument("--keep", action="store_true", help="keep the copies (to inspect mutants)")
    parser.add_argument("--deselect", action="append", default=[], metavar="NODEID",
                        help="leave out a test that fails on the unmutated tree (repeatable)")
    parser.add_argument("--examples", type=int, default=0, metavar="N",
                        help="run hypothesis properties with N derandomised examples per mutant (0: as the suite)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="mifkit-mutation-"))
    header = f"{'module':<12} {'mutants':>7} {'killed':>6} {'survived':>8} {'no tests':>8} {'timeout':>7} " \
             f"{'kill rate':>9} {'minutes':>7}"
    rows = [header]
    print(header, flush=True)
    try:
        for name in args.modules or list(MODULES):
            start = time.time()
            results = run_module(name, work, out, args.max_children, args.deselect, args.examples)
            counts = {s: sum(1 for v in results.values() if v == s) for s in STATUSES}
            total = len(results)
            rate = 100.0 * counts["killed"] / total if total else 0.0
            row = (f"{name:<12} {total:>7} {counts['killed']:>6} {counts['survived']:>8} {counts['no tests']:>8} "
                   f"{counts['timeout']:>7} {rate:>8.1f}% {(time.time() - start) / 60:>7.1f}")
            rows.append(row)
            print(row, flush=True)
            if not args.keep:
                shutil.rmtree(work / name, ignore_errors=True)
    finally:
        (out / "summary.txt").write_text("\n".join(rows) + "\n", encoding="utf-8")
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
