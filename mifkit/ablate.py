"""`mifkit ablate`: run every row of an ablation file, evaluate it, and write the table.

An ablation file lists pipelines (paths relative to the file), each optionally with `--set` style
overrides::

    name: table1
    description: Table 1 of the paper, motion models
    rows:
      - {label: Ego, pipeline: ../ego.yaml}
      - {label: Kalman, pipeline: ../kalman.yaml, set: ["motion.params.alpha=1.0"]}

Every row is validated (file and line of a bad key) before anything runs. A row that cannot run on
the given data (e.g. a stage needs images the sequences do not have, or camera motion is missing)
gets its reason in the table instead of figures; the other rows still run. The table (MOTA, IDF1,
ID Sw., HOTA and the frames/s of the update loop = sum(frames) / sum(loop seconds)) is printed and
written as OUT/<name>.md and OUT/<name>.csv; each row's result files go to OUT/<row slug>/.
"""

from __future__ import annotations

import csv
import io
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

from mifkit.errors import MifkitError
from mifkit.io.paths import name_problem, safe_output_path

ROW_KEYS = ("label", "pipeline", "set")
TOP_KEYS = ("name", "description", "rows")
COLUMNS = ("Method", "MOTA", "IDF1", "ID Sw.", "HOTA", "frames/s", "note")


@dataclass
class AblationRow:
    label: str
    pipeline: Path
    overrides: list[str]
    line: int | None


@dataclass
class Ablation:
    name: str
    description: str
    source: Path
    rows: list[AblationRow]


@dataclass
class RowResult:
    label: str
    figures: dict[str, float] = field(default_factory=dict)  # MOTA, IDF1, IDSW, HOTA, fps
    note: str = ""


def load_ablation(path: str | Path) -> Ablation:
    """Read and validate an ablation file (structure and pipeline paths); MifkitError with file/line."""
    from mifkit.config import _load_located  # the pipeline loader's located YAML reader

    path = Path(path)
    if not path.is_file():
        raise MifkitError("ablation file not found", file=path)
    data, loc = _load_located(path)

    def line(*key: str) -> int | None:
        return loc.get(tuple(key), (None, None))[1]

    def fail(message: str, *key: str) -> MifkitError:
        k = key
        while k and tuple(k) not in loc:
            k = k[:-1]
        return MifkitError(message, file=path, line=line(*k) if k else 1, key=".".join(key) or None)

    if not isinstance(data, dict):
        raise MifkitError("an ablation file must be a mapping with `rows:` (a list of {label, pipeline})",
                          file=path, line=1)
    for k in data:
        if k not in TOP_KEYS:
            raise fail(f"unknown top-level key; allowed: {', '.join(TOP_KEYS)}", k)
    name = data.get("name", path.stem)
    if name_problem(name) is not None or not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
        raise fail("expected a file-name-safe string (letters, digits, _ . -)", "name")
    description = data.get("description") or ""
    if not isinstance(description, str):
        raise fail("expected a string", "description")
    raw_rows = data.get("rows")
    if not isinstance(raw_rows, list) or not raw_rows:
        raise fail("expected a non-empty list of rows ({label: ..., pipeline: ...})", "rows")
    rows: list[AblationRow] = []
    seen: dict[str, int] = {}
    for i, raw in enumerate(raw_rows):
        key = ("rows", str(i))
        if not isinstance(raw, dict):
            raise fail("expected a mapping with label: and pipeline:", *key)
        for k in raw:
            if k not in ROW_KEYS:
                raise fail(f"unknown key in a row; allowed: {', '.join(ROW_KEYS)}", *key, k)
        label = raw.get("label")
        if not isinstance(label, str) or not label.strip():
            raise fail("every row needs a label (a non-empty string)", *key, "label")
        slug = _slug(label)
        if slug in seen:  # the slug names the row's result folder
            raise fail(f"duplicate label {label!r}: its result folder {slug!r} is also row {seen[slug] + 1}'s",
                       *key, "label")
        seen[slug] = i
        ref = raw.get("pipeline")
        if not isinstance(ref, str):
            raise fail("expected a path to a pipeline YAML (relative to this file)", *key, "pipeline")
        pipeline = (path.parent / ref)
        try:
            found = "\x00" not in ref and pipeline.is_file()
        except OSError:  # e.g. a name longer than the file system allows
            found = False
        if not found:
            raise fail(f"pipeline {ref!r} not found (resolved to {pipeline})", *key, "pipeline")
        overrides = raw.get("set") or []
        if not isinstance(overrides, list) or not all(isinstance(s, str) and "=" in s for s in overrides):
            raise fail("expected a list of 'dotted.key=value' strings", *key, "set")
        rows.append(AblationRow(label, pipeline, list(overrides), line(*key, "label")))
    return Ablation(name, description, path, rows)


def _slug(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", label).strip("_").lower() or "row"


def _image_problem(pipeline, registry, data: Path) -> str | None:
    """Why the pipeline cannot run on `data` for lack of images (None if it can)."""
    from mifkit.io.mot import find_sequences, read_seqinfo

    needy = [f"{kind} '{spec.name}'" for kind, spec in pipeline.stages.items()
             if registry.get(kind, spec.name).cls.needs_images and registry.get(kind, spec.name).cls.active]
    if not needy:
        return None
    seqs = [read_seqinfo(s) for s in find_sequences(data)]
    without = [s.name for s in seqs if not s.has_images]
    if not without:
        return None
    return (f"not run: {', '.join(needy)} needs images, {len(without)} of {len(seqs)} sequences have none "
            f"(e.g. {without[0]})")


def run_ablation(ablation: Ablation, data: Path, out: Path, *, gt: Path | None = None,
                 camera_motion: Path | None = None, jobs: int = 1, progress: bool = False,
                 registry=None, executor=None) -> list[RowResult]:
    from mifkit.config import resolve_pipeline
    from mifkit.evaluation import evaluate
    from mifkit.plugins import build_registry
    from mifkit.runner import RunOptions, run

    registry = registry or build_registry()
    gt = gt or data
    pipelines = []
    for row in ablation.rows:  # validate every row before running any
        try:
            pipelines.append(resolve_pipeline(row.pipeline, registry, row.overrides))
        except MifkitError as err:
            raise MifkitError(f"row {row.label!r}: {err}", file=ablation.source, line=row.line) from None
    options = RunOptions(camera_motion_dir=camera_motion, progress=progress)
    results: list[RowResult] = []
    for row, pipeline in zip(ablation.rows, pipelines):
        res = RowResult(row.label)
        results.append(res)
        problem = _image_problem(pipeline, registry, data)
        if problem:
            res.note = problem
            continue
        row_out = out / _slug(row.label)
        try:
            seq_results = run(pipeline, registry, data, row_out, options, jobs=jobs, overrides=row.overrides,
                              executor=executor)
        except MifkitError as err:
            res.note = f"not run: {err}"
            continue
        from mifkit.cli import show_text
        from mifkit.report import write_run_record

        write_run_record(row_out, show_text(pipeline, row.pipeline, row.overrides), seq_results)
        figures = evaluate(row_out, gt, jobs=jobs)["COMBINED"]
        frames = sum(r.frames for r in seq_results)
        loop = sum(r.loop_seconds for r in seq_results)
        res.figures = {"MOTA": figures["MOTA"], "IDF1": figures["IDF1"], "IDSW": figures["IDSW"],
                       "HOTA": figures["HOTA"], "fps": frames / loop if loop > 0 else float("nan")}
    return results


def _cells(r: RowResult) -> list[str]:
    f = r.figures
    if not f:
        return [r.label, "", "", "", "", "", r.note]
    return [r.label, f"{f['MOTA']:.2f}", f"{f['IDF1']:.2f}", f"{int(f['IDSW'])}", f"{f['HOTA']:.2f}",
            f"{f['fps']:.0f}", r.note]


def format_markdown(results: list[RowResult]) -> str:
    rows = [list(COLUMNS)] + [_cells(r) for r in results]
    widths = [max(len(row[i]) for row in rows) for i in range(len(COLUMNS))]

    def render(cells):
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths)) + " |"

    lines = [render(rows[0]), "| " + " | ".join("-" * w for w in widths) + " |"]
    lines += [render(r) for r in rows[1:]]
    return "\n".join(lines) + "\n"


def format_csv(results: list[RowResult]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(COLUMNS)
    for r in results:
        writer.writerow(_cells(r))
    return buf.getvalue()


def write_tables(results: list[RowResult], out: Path, name: str) -> tuple[Path, Path]:
    from mifkit.io.atomic import atomic_write_text

    md = atomic_write_text(safe_output_path(out, name, ".md"), format_markdown(results))
    cs = atomic_write_text(safe_output_path(out, name, ".csv"), format_csv(results))
    return md, cs


def cmd_ablate(args) -> int:
    ablation = load_ablation(args.ablation)
    data = Path(args.data)
    if not data.is_dir():
        raise MifkitError("data folder not found", file=data, key="--data")
    cm = None
    if args.camera_motion is not None:
        cm = Path(args.camera_motion)
        if not cm.is_dir():
            raise MifkitError("camera-motion folder not found", file=cm, key="--camera-motion")
    if args.jobs < 1:
        raise MifkitError(f"expected a positive number of jobs, got {args.jobs}", key="--jobs")
    out = Path(args.out)
    from mifkit.executors import make_executor

    executor = make_executor(args.executor, jobs=args.jobs, ray_address=args.ray_address)
    results = run_ablation(ablation, data, out, gt=Path(args.gt) if args.gt else None, camera_motion=cm,
                           jobs=args.jobs, progress=not args.quiet, executor=executor)
    md, cs = write_tables(results, out, ablation.name)
    sys.stdout.write(format_markdown(results))
    print(f"wrote {md} and {cs}")
    if args.report:
        from mifkit.report import write_report

        ran = [(r, ablation.rows[i]) for i, r in enumerate(results) if r.figures]
        if not ran:
            raise MifkitError("no row of the ablation ran: nothing to report", file=ablation.source, key="--report")
        record = {"name": ablation.name, "description": ablation.description,
                  "rows": [{"label": r.label, "figures": r.figures, "note": r.note} for r in results]}
        page = write_report([out / _slug(row.label) for _, row in ran], Path(args.gt) if args.gt else data,
                            out / f"{ablation.name}.html", names=[r.label for r, _ in ran],
                            title=f"mifkit ablation {ablation.name}", ablation=record)
        print(f"wrote {page}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("ablate", help="run every row of an ablation file, evaluate, write the table")
    p.add_argument("ablation", help="ablation YAML (rows of label + pipeline)")
    p.add_argument("--data", required=True, help="folder of MOTChallenge sequences")
    p.add_argument("--gt", help="ground-truth folder (default: --data)")
    p.add_argument("--camera-motion", help="folder of GMC-<seq>.txt camera-motion files")
    p.add_argument("--jobs", type=int, default=1, help="sequences tracked (and evaluated) in parallel")
    from mifkit.executors import add_executor_options

    add_executor_options(p)
    p.add_argument("--out", required=True, help="folder for the per-row results and the table")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--report", action="store_true",
                   help="also write OUT/<name>.html: the table as grouped bars and every row's full report")
    p.set_defaults(func=cmd_ablate)
