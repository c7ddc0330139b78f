"""Official MOTChallenge metrics (HOTA, CLEAR, Identity) computed by TrackEval.

`evaluate()` scores a folder of MOTChallenge result files (`<sequence>.txt`, rows
`frame, id, x, y, w, h, conf, -1, -1, -1`) against MOTChallenge ground truth with TrackEval's
`MotChallenge2DBox` dataset and its standard preprocessing, so the figures are the ones the
benchmark's own evaluation prints.

How the wrapper maps the user's folders onto what TrackEval expects:

* Ground truth is read in place. TrackEval only reads `GT_FOLDER/<seq>/seqinfo.ini` and
  `GT_FOLDER/<seq>/gt/gt.txt`, so `GT_FOLDER` is the folder that holds the sequence folders, the
  sequence list goes into a seqmap written to a temporary directory (`SEQMAP_FILE`) and
  `SKIP_SPLIT_FOL` drops the `<benchmark>-<split>` level. Nothing is written beside the data.
* Result files are validated here first (a bad row is a `MifkitError` naming file and line, never
  a TrackEval traceback), then copied into `TRACKERS_FOLDER/<tracker>/data/<seq>.txt` inside the
  temporary directory in a normalised form: the same numbers (floats written with `repr`, which
  round-trips exactly), comma separated, no blank lines, class column -1.
* The benchmark is picked per sequence as TrackEval's official MOT runs do (`--BENCHMARK`):
  `MOT15` for the 2D MOT 2015 sequences (their gt has no classes, class column -1, and TrackEval
  skips the distractor matching and class filtering for MOT15: only rows with consider flag 0
  are dropped), `MOT20` for `MOT20-*` (adds `non_mot_vehicle` to the distractor classes),
  `MOT16` / `MOT17` otherwise. Sequences of several benchmarks are evaluated benchmark by
  benchmark and COMBINED is formed with TrackEval's own `combine_sequences` over all of them.
* TrackEval prints a lot (and, without pycocotools, an import error about BURST); all of it is
  captured, at the Python and at the file-descriptor level, so the caller's terminal stays clean.
"""

from __future__ import annotations

import configparser
import contextlib
import io
import json
import math
import numbers
import os
import sys
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from mifkit.errors import MifkitError, read_text_file
from mifkit.io.atomic import atomic_write_text

__all__ = ["evaluate", "evaluate_raw", "format_table", "write_json", "COMBINED", "TRACKER_NAME"]

COMBINED = "COMBINED"
TRACKER_NAME = "mifkit"
PEDESTRIAN = "pedestrian"

# The 2D MOT 2015 sequences (train and test), as listed in the official devkit seqmap.
MOT15_SEQUENCES = frozenset({
    "TUD-Stadtmitte", "TUD-Campus", "PETS09-S2L1", "ETH-Bahnhof", "ETH-Sunnyday", "ETH-Pedcross2",
    "ADL-Rundle-6", "ADL-Rundle-8", "KITTI-13", "KITTI-17", "Venice-2", "TUD-Crossing",
    "PETS09-S2L2", "ETH-Jelmoli", "ETH-Linthescher", "ETH-Crossing", "AVG-TownCentre",
    "ADL-Rundle-1", "ADL-Rundle-3", "KITTI-16", "KITTI-19", "Venice-1",
})
# TrackEval's MotChallenge2DBox class ids (1 = pedestrian ... 13 = crowd).
_VALID_GT_CLASSES = frozenset(range(1, 14))

# Output keys: percentages (TrackEval's value x 100, full precision) and counts.
_HOTA_ARRAY = ("HOTA", "DetA", "AssA", "DetRe", "DetPr", "AssRe", "AssPr", "LocA", "OWTA")
_HOTA_SCALAR = ("HOTA(0)", "LocA(0)", "HOTALocA(0)")
_CLEAR_PERCENT = {"MOTA": "MOTA", "MOTP": "MOTP", "MODA": "MODA", "sMOTA": "sMOTA", "MOTAL": "MOTAL",
                  "Recall": "CLR_Re", "Precision": "CLR_Pr", "CLR_F1": "CLR_F1",
                  "MTR": "MTR", "PTR": "PTR", "MLR": "MLR"}
_CLEAR_COUNT = {"TP": "CLR_TP", "FP": "CLR_FP", "FN": "CLR_FN", "IDSW": "IDSW", "MT": "MT",
                "PT": "PT", "ML": "ML", "Frag": "Frag", "Frames": "CLR_Frames"}
_ID_PERCENT = ("IDF1", "IDP", "IDR")
_ID_COUNT = ("IDTP", "IDFP", "IDFN")
_COUNT_COUNT = {"Dets": "Dets", "GT_Dets": "GT_Dets", "IDs": "IDs", "GT_IDs": "GT_IDs"}

INT_KEYS = frozenset([*_CLEAR_COUNT, *_ID_COUNT, *_COUNT_COUNT])

# Columns of the text table, in order.
TABLE_COLUMNS = ("HOTA", "DetA", "AssA", "MOTA", "MOTP", "IDF1", "IDP", "IDR", "Recall", "Precision",
                 "IDSW", "FP", "FN", "Frag", "MT", "ML")

# TrackEval maps track ids through an array indexed by id (max id + 1 entries), so a huge id is an
# IndexError or gigabytes there; mifkit's own ids count up from 1.
MAX_TRACK_ID = 10_000_000
# As for det.txt (mifkit.io.mot.MAX_COORDINATE): beyond this a box is a broken file, and IoU
# arithmetic on it overflows.
MAX_RESULT_COORDINATE = 1e6

_RESULT_COLUMNS = ("frame", "id", "x", "y", "w", "h", "conf", "class", "visibility", "z")


@dataclass(frozen=True)
class _Sequence:
    name: str           # folder name, also the result file's stem
    folder: Path        # absolute path of the sequence folder (seqinfo.ini, gt/gt.txt)
    length: int         # seqLength from seqinfo.ini
    benchmark: str      # MOT15 / MOT16 / MOT17 / MOT20
    info_name: str | None = None  # `name=` of seqinfo.ini, the stem `mifkit run` writes


def _result_file(results_dir: Path, seq: _Sequence) -> Path | None:
    """The result file of `seq`: `<name>.txt` by seqinfo's `name=` (what `mifkit run` writes), else
    `<folder>.txt` (MOTChallenge's own convention, where the two agree); None when neither exists."""
    for stem in dict.fromkeys(s for s in (seq.info_name, seq.name) if s):
        if "/" in stem or "\\" in stem or "\x00" in stem or stem.startswith("."):
            continue  # never look outside the results folder
        path = results_dir / f"{stem}.txt"
        if path.is_file():
            return path
    return None


# --------------------------------------------------------------------------------------------
# public API


def evaluate(results_dir: Path, gt_dir: Path, *, sequences: list[str] | None = None,
             jobs: int = 1) -> dict[str, dict[str, float]]:
    """Score the result files in `results_dir` against the MOTChallenge ground truth in `gt_dir`.

    `gt_dir` is one sequence folder (with `seqinfo.ini` and `gt/gt.txt`) or a folder of them.
    Every sequence with ground truth is evaluated (or only `sequences`, if given), and each needs
    `results_dir/<sequence>.txt` (an empty file is a valid empty result).

    Returns `{"<seq>": {...}, ..., "COMBINED": {...}}`, sequences in sorted order, COMBINED last.
    Figures are percentages as TrackEval prints them (HOTA 61.9, not 0.619; HOTA, DetA, AssA ...
    are averaged over TrackEval's 19 localisation thresholds), counts (IDSW, FP, FN, TP, Frag, MT,
    PT, ML, IDTP, IDFP, IDFN, Dets, GT_Dets, IDs, GT_IDs, Frames) are ints.

    `jobs` > 1 evaluates sequences in that many worker processes (TrackEval's USE_PARALLEL).
    Raises `MifkitError` for missing or malformed input.
    """
    raw = evaluate_raw(results_dir, gt_dir, sequences=sequences, jobs=jobs)
    return {seq: _flatten(res) for seq, res in raw.items()}


def evaluate_raw(results_dir: Path, gt_dir: Path, *, sequences: list[str] | None = None,
                 jobs: int = 1) -> dict[str, dict]:
    """`evaluate()` before flattening: TrackEval's own per-metric results (HOTA arrays over its 19
    localisation thresholds included), per sequence and COMBINED, for plots of those curves."""
    results_dir = Path(os.path.abspath(results_dir))
    gt_dir = Path(os.path.abspath(gt_dir))
    if not isinstance(jobs, int) or isinstance(jobs, bool) or jobs < 1:
        raise MifkitError(f"jobs must be a positive integer, got {jobs!r}", key="jobs")
    if not results_dir.is_dir():
        raise MifkitError("results folder not found (expected a folder of <sequence>.txt files)",
                          file=results_dir)

    seqs = _select(_find_sequences(gt_dir), sequences, gt_dir)

    missing = [s.name + ".txt" for s in seqs if _result_file(results_dir, s) is None]
    if missing:
        raise MifkitError(f"missing result file(s) for {len(missing)} of {len(seqs)} sequence(s): "
                          + ", ".join(missing), file=results_dir)

    with tempfile.TemporaryDirectory(prefix="mifkit-eval-") as tmp:
        work = Path(tmp)
        per_benchmark: dict[str, list[_Sequence]] = {}
        for seq in seqs:
            per_benchmark.setdefault(seq.benchmark, []).append(seq)
        # Validate every result file before any evaluation starts.
        for benchmark, group in per_benchmark.items():
            data = work / benchmark / "trackers" / TRACKER_NAME / "data"
            data.mkdir(parents=True)
            for seq in group:
                src = _result_file(results_dir, seq)
                assert src is not None  # checked above: missing files were refused
                (data / f"{seq.name}.txt").write_text(_normalised_results(src, seq), encoding="utf-8")
        raw: dict[str, dict] = {}
        for benchmark, group in sorted(per_benchmark.items()):
            raw.update(_run_trackeval(work / benchmark, group, jobs))

    metrics = _metric_objects()
    ordered = sorted(raw)
    combined = {name: metric.combine_sequences({seq: raw[seq][name] for seq in ordered})
                for name, metric in metrics.items()}
    out = {seq: raw[seq] for seq in ordered}
    out[COMBINED] = combined
    return out


def format_table(results: dict) -> str:
    """An aligned text table: one row per sequence, then COMBINED; percentages with 2 decimals."""
    rows = [name for name in results if name != COMBINED]
    if COMBINED in results:
        rows.append(COMBINED)
    header = ["Sequence", *TABLE_COLUMNS]
    body = []
    for name in rows:
        line = [str(name)]
        for key in TABLE_COLUMNS:
            value = results[name].get(key)
            if value is None:
                line.append("-")
            elif key in INT_KEYS:
                line.append(str(int(value)))
            else:
                line.append(f"{float(value):.2f}")
        body.append(line)
    widths = [max(len(r[i]) for r in [header, *body]) for i in range(len(header))]

    def render(cells: list[str]) -> str:
        first = cells[0].ljust(widths[0])
        rest = [c.rjust(w) for c, w in zip(cells[1:], widths[1:])]
        return "  ".join([first, *rest]).rstrip()

    lines = [render(header), render(["-" * w for w in widths])]
    for i, cells in enumerate(body):
        if rows[i] == COMBINED and i > 0:
            lines.append(render(["-" * w for w in widths]))
        lines.append(render(cells))
    return "\n".join(lines)


def write_json(results: dict, path: Path) -> None:
    """Write `results` as JSON atomically: sorted keys, floats rounded to 6 decimals, ints as ints."""
    text = json.dumps(_json_ready(results), sort_keys=True, indent=2, allow_nan=False)
    atomic_write_text(path, text + "\n")


# --------------------------------------------------------------------------------------------
# ground truth discovery


def _find_sequences(gt_dir: Path) -> list[_Sequence]:
    if not gt_dir.is_dir():
        raise MifkitError("ground-truth folder not found", file=gt_dir)
    if (gt_dir / "seqinfo.ini").is_file():
        candidates = [gt_dir]
    else:
        candidates = sorted(p for p in gt_dir.iterdir() if p.is_dir() and (p / "seqinfo.ini").is_file())
    found = []
    for folder in candidates:
        gt_file = folder / "gt" / "gt.txt"
        if not gt_file.is_file():
            continue  # e.g. a test sequence: no ground truth to score against
        info_name, length = _read_seqinfo(folder / "seqinfo.ini")
        found.append(_Sequence(folder.name, folder, length, _benchmark_for(folder.name, info_name, gt_file),
                               info_name))
    if not found:
        what = "is a sequence folder without gt/gt.txt" if candidates == [gt_dir] else (
            f"has {len(candidates)} sequence folder(s) but none with gt/gt.txt" if candidates else
            "holds no MOTChallenge sequence (a folder with seqinfo.ini and gt/gt.txt)")
        raise MifkitError(f"no ground truth to evaluate against: the folder {what}", file=gt_dir)
    return found


def _select(found: list[_Sequence], sequences: list[str] | None, gt_dir: Path) -> list[_Sequence]:
    if sequences is None:
        return found
    if isinstance(sequences, str):
        sequences = [sequences]
    wanted = list(dict.fromkeys(str(s) for s in sequences))
    if not wanted:
        raise MifkitError("no sequences selected", key="sequences")
    by_name = {s.name: s for s in found}
    unknown = [s for s in wanted if s not in by_name]
    if unknown:
        raise MifkitError("no ground truth for sequence(s): " + ", ".join(unknown)
                          + " (available: " + ", ".join(sorted(by_name)) + ")", file=gt_dir, key="sequences")
    return [by_name[s] for s in sorted(wanted)]


def _read_seqinfo(ini: Path) -> tuple[str | None, int]:
    parser = configparser.ConfigParser(interpolation=None)
    try:
        parser.read_string(ini.read_text(encoding="utf-8-sig"), source=str(ini))
    except (configparser.Error, UnicodeDecodeError, OSError) as err:
        raise MifkitError(f"cannot read seqinfo.ini: {err}", file=ini) from None
    if not parser.has_section("Sequence"):
        raise MifkitError("no [Sequence] section", file=ini)
    section = parser["Sequence"]
    raw = section.get("seqLength")
    if raw is None:
        raise MifkitError("missing seqLength", file=ini, key="seqLength")
    try:
        length = int(raw.strip())
    except ValueError:
        raise MifkitError(f"seqLength is not an integer: {raw!r}", file=ini, key="seqLength") from None
    if length < 1:
        raise MifkitError(f"seqLength must be at least 1, got {length}", file=ini, key="seqLength")
    name = section.get("name")
    return (name.strip() if name else None), length


def _benchmark_for(folder_name: str, info_name: str | None, gt_file: Path) -> str:
    """The TrackEval BENCHMARK an official run would use for this sequence."""
    for name in (folder_name, info_name):
        if not name:
            continue
        for prefix in ("MOT20", "MOT17", "MOT16"):
            if name.startswith(prefix + "-"):
                return prefix
        if name in MOT15_SEQUENCES:
            return "MOT15"
    # Not a named benchmark sequence: MOT16/17/20-style gt carries valid class ids in column 8;
    # MOT15-style gt has -1 there (or no such column) and is evaluated as MOT15.
    return "MOT17" if _gt_has_classes(gt_file) else "MOT15"


def _gt_has_classes(gt_file: Path) -> bool:
    try:
        with gt_file.open(encoding="utf-8-sig") as handle:
            for line in handle:
                fields = _split(line)
                if not fields:
                    continue
                if len(fields) < 8:
                    return False
                try:
                    cls = float(fields[7])
                except ValueError:
                    return False
                if cls not in _VALID_GT_CLASSES:
                    return False
    except (OSError, UnicodeDecodeError) as err:
        raise MifkitError(f"cannot read ground truth: {err}", file=gt_file) from None
    return True


# --------------------------------------------------------------------------------------------
# result files


def _split(line: str) -> list[str]:
    line = line.strip()
    if not line:
        return []
    fields = [f.strip() for f in line.split(",")] if "," in line else line.split()
    if fields and fields[-1] == "":
        fields.pop()  # trailing comma
    return fields


def _normalised_results(path: Path, seq: _Sequence) -> str:
    """Validate one MOTChallenge result file; return it in the canonical form TrackEval reads."""
    text = read_text_file(path, "result file", encoding="utf-8-sig")

    out: list[str] = []
    seen: dict[tuple[int, int], int] = {}
    for lineno, line in enumerate(text.splitlines(), start=1):
        fields = _split(line)
        if not fields:
            continue
        if len(fields) < 7:
            raise MifkitError(
                f"expected at least 7 comma-separated values (frame, id, x, y, w, h, conf, ...), "
                f"found {len(fields)}", file=path, line=lineno)
        values = []
        for col, field in enumerate(fields):
            try:
                value = float(field)
            except ValueError:
                name = _RESULT_COLUMNS[col] if col < len(_RESULT_COLUMNS) else f"column {col + 1}"
                raise MifkitError(f"{name} (column {col + 1}) is not a number: {field!r}",
                                  file=path, line=lineno) from None
            if not math.isfinite(value):
                name = _RESULT_COLUMNS[col] if col < len(_RESULT_COLUMNS) else f"column {col + 1}"
                raise MifkitError(f"{name} (column {col + 1}) is not finite: {field!r}",
                                  file=path, line=lineno)
            values.append(value)
        frame_f, id_f, x, y, w, h, conf = values[:7]
        if frame_f != int(frame_f) or not 1 <= frame_f <= seq.length:
            raise MifkitError(f"frame must be an integer from 1 to {seq.length} (seqLength of "
                              f"{seq.name}), got {fields[0]}", file=path, line=lineno)
        if id_f != int(id_f) or not 0 <= id_f <= MAX_TRACK_ID:
            raise MifkitError(f"track id must be a non-negative integer of at most {MAX_TRACK_ID} "
                              f"(MAX_TRACK_ID), got {fields[1]}",
                              file=path, line=lineno)
        if max(abs(x), abs(y), w, h) > MAX_RESULT_COORDINATE:
            raise MifkitError(f"box coordinate beyond {MAX_RESULT_COORDINATE:g} pixels (MAX_RESULT_COORDINATE)",
                              file=path, line=lineno)
        if w < 0 or h < 0:
            raise MifkitError(f"box width and height must not be negative, got w={fields[4]} h={fields[5]}",
                              file=path, line=lineno)
        if len(values) >= 8 and values[7] > 1:
            raise MifkitError(f"class (column 8) must be -1 or 1 (pedestrian) in a tracking result, "
                              f"got {fields[7]}", file=path, line=lineno)
        frame, tid = int(frame_f), int(id_f)
        first = seen.setdefault((frame, tid), lineno)
        if first != lineno:
            raise MifkitError(f"track id {tid} appears twice in frame {frame} (first on line {first})",
                              file=path, line=lineno)
        out.append(f"{frame},{tid},{x!r},{y!r},{w!r},{h!r},{conf!r},-1,-1,-1\n")
    return "".join(out)


# --------------------------------------------------------------------------------------------
# TrackEval


@contextlib.contextmanager
def _quiet() -> Iterator[io.StringIO]:
    """Capture everything TrackEval prints: sys.stdout/stderr, warnings and the raw fds 1 and 2
    (worker processes and C code write there directly)."""
    buffer = io.StringIO()
    saved: list[tuple[int, int]] = []
    sink = None
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    try:
        sink = tempfile.TemporaryFile(mode="w+b")
        for fd in (1, 2):
            try:
                saved.append((fd, os.dup(fd)))
            except OSError:
                continue
            os.dup2(sink.fileno(), fd)
    except OSError:
        pass
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(buffer), \
                contextlib.redirect_stderr(buffer):
            warnings.simplefilter("ignore")
            yield buffer
    finally:
        for fd, copy in reversed(saved):
            os.dup2(copy, fd)
            os.close(copy)
        if sink is not None:
            sink.seek(0)
            buffer.write(sink.read().decode("utf-8", "replace"))
            sink.close()


TRACKEVAL_INSTALL = "pip install --no-deps trackeval==1.3.0"


def _trackeval():
    """TrackEval, imported on first use; where it is absent, a one-line error with the install command.

    It is not a dependency of mifkit: TrackEval requires opencv-python, which would install a second
    `cv2` over mifkit's opencv-python-headless, hence --no-deps (the libraries it imports, numpy,
    scipy, matplotlib, pycocotools and tabulate, come with mifkit).
    """
    try:
        with _quiet():
            import trackeval  # noqa: PLC0415  (heavy, and prints on import without pycocotools)
    except ModuleNotFoundError as err:
        if err.name != "trackeval":
            raise MifkitError(f"TrackEval is installed but cannot import {err.name!r}, a module it needs",
                              key="eval") from None
        raise MifkitError(f"mifkit eval needs TrackEval, which is not installed: {TRACKEVAL_INSTALL} "
                          "(--no-deps: its opencv-python requirement would clash with mifkit's "
                          "opencv-python-headless over the cv2 module)", key="eval") from None
    return trackeval


def _metric_objects() -> dict:
    trackeval = _trackeval()
    with _quiet():
        return {
            "HOTA": trackeval.metrics.HOTA(),
            "CLEAR": trackeval.metrics.CLEAR({"THRESHOLD": 0.5, "PRINT_CONFIG": False}),
            "Identity": trackeval.metrics.Identity({"THRESHOLD": 0.5, "PRINT_CONFIG": False}),
            "Count": trackeval.metrics.Count(),
        }


def _dataset_config(root: Path, group: list[_Sequence], gt_folder: Path) -> dict:
    """TrackEval's MotChallenge2DBox config for one benchmark's sequences, with a seqmap in `root`
    (shared by the evaluation and the per-frame CLEAR events of `mifkit.events`)."""
    seqmap = root / "seqmap.txt"
    seqmap.write_text("name\n" + "".join(f"{s.name}\n" for s in group), encoding="utf-8")
    dataset_config = {
        "GT_FOLDER": str(gt_folder),
        "TRACKERS_FOLDER": str(root / "trackers"),
        "OUTPUT_FOLDER": str(root / "output"),
        "TRACKERS_TO_EVAL": [TRACKER_NAME],
        "CLASSES_TO_EVAL": [PEDESTRIAN],
        "BENCHMARK": group[0].benchmark,
        "SPLIT_TO_EVAL": "train",
        "INPUT_AS_ZIP": False,
        "PRINT_CONFIG": False,
        "DO_PREPROC": True,
        "TRACKER_SUB_FOLDER": "data",
        "OUTPUT_SUB_FOLDER": "",
        "TRACKER_DISPLAY_NAMES": None,
        "SEQMAP_FOLDER": None,
        "SEQMAP_FILE": str(seqmap),
        "SEQ_INFO": None,
        "GT_LOC_FORMAT": "{gt_folder}/{seq}/gt/gt.txt",
        "SKIP_SPLIT_FOL": True,
    }
    return dataset_config


def _run_trackeval(root: Path, group: list[_Sequence], jobs: int) -> dict[str, dict]:
    """Evaluate the sequences of one benchmark; returns {seq: {metric name: TrackEval result}}."""
    trackeval = _trackeval()
    benchmark = group[0].benchmark
    gt_folders = {s.folder.parent for s in group}
    if len(gt_folders) != 1:  # cannot happen with one gt_dir, but never guess
        raise MifkitError("sequences of one evaluation must share a parent folder")
    dataset_config = _dataset_config(root, group, gt_folders.pop())
    eval_config = {
        "USE_PARALLEL": jobs > 1 and len(group) > 1,
        "NUM_PARALLEL_CORES": max(1, min(jobs, len(group))),
        "BREAK_ON_ERROR": True,
        "RETURN_ON_ERROR": False,
        "LOG_ON_ERROR": None,  # its default writes error_log.txt into site-packages
        "PRINT_RESULTS": False,
        "PRINT_ONLY_COMBINED": False,
        "PRINT_CONFIG": False,
        "TIME_PROGRESS": False,
        "DISPLAY_LESS_PROGRESS": True,
        "OUTPUT_SUMMARY": False,
        "OUTPUT_EMPTY_CLASSES": False,
        "OUTPUT_DETAILED": False,
        "PLOT_CURVES": False,
    }
    metrics = _metric_objects()
    with _quiet() as log:
        try:
            evaluator = trackeval.Evaluator(eval_config)
            dataset = trackeval.datasets.MotChallenge2DBox(dataset_config)
            output, messages = evaluator.evaluate(
                [dataset], [metrics["HOTA"], metrics["CLEAR"], metrics["Identity"]])
        except trackeval.utils.TrackEvalException as err:
            failed = err
        else:
            failed = None
    if failed is not None:
        raise MifkitError(f"TrackEval ({benchmark}) rejected the input: {failed}",
                          file=group[0].folder.parent) from None
    res = output[dataset.get_name()][TRACKER_NAME]
    if res is None:  # only reachable if TrackEval swallowed an error
        msg = messages[dataset.get_name()][TRACKER_NAME]
        raise MifkitError(f"TrackEval ({benchmark}) failed: {msg}\n{log.getvalue()[-2000:]}")
    return {s.name: res[s.name][PEDESTRIAN] for s in group}


def _flatten(res: dict) -> dict[str, float]:
    hota, clear, ident, count = res["HOTA"], res["CLEAR"], res["Identity"], res["Count"]
    out: dict[str, float] = {}
    for key in _HOTA_ARRAY:
        out[key] = 100.0 * float(np.mean(hota[key]))  # what TrackEval's summary prints
    for key in _HOTA_SCALAR:
        out[key] = 100.0 * float(hota[key])
    for key, field in _CLEAR_PERCENT.items():
        out[key] = 100.0 * float(clear[field])
    for key, field in _CLEAR_COUNT.items():
        out[key] = int(clear[field])
    for key in _ID_PERCENT:
        out[key] = 100.0 * float(ident[key])
    for key in _ID_COUNT:
        out[key] = int(ident[key])
    for key, field in _COUNT_COUNT.items():
        out[key] = int(count[field])
    return out


def _json_ready(value):
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        number = float(value)
        return round(number, 6) if math.isfinite(number) else None
    return str(value)
