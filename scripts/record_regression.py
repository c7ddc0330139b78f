"""Re-record tests/regression_values.json: the tracker's output on the test fixtures, on purpose.

These are regression values, not correctness: they pin what the tracker outputs today (the sha256
of each result file, its row count, HOTA and IDF1) so that any change to the output is noticed by
tests/test_regression_values.py. When a change of output is intended, run

    .venv/bin/python scripts/record_regression.py            # re-record, print what changed
    .venv/bin/python scripts/record_regression.py --check    # only print the changes, write nothing

and commit the new file with the change that caused it. Each changed case is printed as
`case: key old -> new`; cases added or gone are listed too. Exit status 1 with --check when
anything changed.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "plugins"), str(ROOT / "tests")]  # this tree, not another checkout

from helpers import REGRESSION_FILE, regression_cases, run_case  # noqa: E402

NOTE = ("Regression values, not correctness: the output of each shipped pipeline on the test fixtures "
        "as recorded by scripts/record_regression.py (sha256 of the result file, its rows, HOTA and IDF1 "
        "to 1e-6). A change here must be intended: re-record with that script and commit the diff with "
        "the change that caused it.")


def describe_changes(old: dict, new: dict) -> list[str]:
    """One line per difference between two {case: values} maps, old -> new."""
    lines = []
    for name in sorted(set(old) | set(new)):
        if name not in old:
            v = new[name]
            lines.append(f"{name}: new case (HOTA {v['HOTA']}, IDF1 {v['IDF1']}, rows {v['rows']})")
        elif name not in new:
            lines.append(f"{name}: case gone")
        else:
            for key in sorted(set(old[name]) | set(new[name])):
                a, b = old[name].get(key), new[name].get(key)
                if a != b:
                    lines.append(f"{name}: {key} {a} -> {b}")
    return lines


def record() -> dict[str, dict]:
    cases = regression_cases()
    values = {}
    with tempfile.TemporaryDirectory(prefix="mifkit-regression-") as tmp:
        work = Path(tmp)
        for name, case in cases.items():
            values[name] = {**case, **run_case(case, work, work / "out" / name.replace("/", "__"))}
            print(f"  {name}: HOTA {values[name]['HOTA']:.6f} IDF1 {values[name]['IDF1']:.6f} "
                  f"rows {values[name]['rows']}", file=sys.stderr)
    return values


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="print the changes only, write nothing")
    args = parser.parse_args(argv)
    old = json.loads(REGRESSION_FILE.read_text(encoding="utf-8"))["cases"] if REGRESSION_FILE.exists() else {}
    new = record()
    changes = describe_changes(old, new)
    print("\n".join(changes) if changes else "no change")
    if args.check:
        return 1 if changes else 0
    text = json.dumps({"note": NOTE, "cases": new}, indent=1, sort_keys=True) + "\n"
    if not REGRESSION_FILE.exists() or REGRESSION_FILE.read_text(encoding="utf-8") != text:
        from mifkit.io.atomic import atomic_write_text

        atomic_write_text(REGRESSION_FILE, text)
        print(f"wrote {REGRESSION_FILE.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
