"""`mifkit tune`: search a pipeline's parameters with Optuna, cross-validated by sequence.

A trial is the base pipeline plus `--set`-style overrides drawn from a search space. Every trial
tracks every sequence once (tracking learns nothing, so one run per sequence serves all folds),
scores each sequence with TrackEval once, and combines the per-sequence results per fold with
TrackEval's own `combine_sequences`. The objective is the mean over folds of the metric on each
fold's TRAIN split; the held-out (validation) split of every fold is reported beside it and never
seen by the sampler or by the choice of the best trial (docs/tuning.md says why).

Trials run one after another (seeded TPE sees the same history whatever the executor), each
trial's sequences spread over the executor (`local` or `ray`), so results, the trials CSV and the
best trial do not depend on the executor. The study lives in OUT/study.journal: rerunning the
same command continues it up to `--trials` completed trials.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import difflib
import fcntl
import io
import json
import math
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Union, get_args, get_origin, get_type_hints

import yaml

from mifkit.errors import MifkitError

STUDY_NAME = "mifkit-tune"
JOURNAL = "study.journal"
RANGE_KEYS = ("low", "high", "log", "step", "choices")
SPACE_TOP_KEYS = ("description", "params")
# TrackEval figures (mifkit.evaluation) that make sense as an objective, and which way is better.
MAXIMISE = ("HOTA", "DetA", "AssA", "DetRe", "DetPr", "AssRe", "AssPr", "LocA", "OWTA", "HOTA(0)", "LocA(0)",
            "HOTALocA(0)", "MOTA", "MOTP", "MODA", "sMOTA", "MOTAL", "Recall", "Precision", "CLR_F1", "MTR",
            "IDF1", "IDP", "IDR", "TP", "MT", "IDTP")
MINIMISE = ("IDSW", "FP", "FN", "Frag", "ML", "MLR", "IDFP", "IDFN")
# Plain counts of the data, the same for every trial: no objective.
NOT_OBJECTIVES = ("Frames", "Dets", "GT_Dets", "IDs", "GT_IDs", "PT", "PTR")


# --------------------------------------------------------------------------- search space


@dataclass(frozen=True)
class Dimension:
    """One searched parameter: its dotted pipeline key and its Optuna distribution."""

    key: str  # e.g. lifecycle.params.max_age
    kind: str  # "int", "float" or "categorical"
    low: float | int | None = None
    high: float | int | None = None
    log: bool = False
    step: float | int | None = None
    choices: tuple = ()

    def distribution(self):
        import optuna

        if self.kind == "categorical":
            return optuna.distributions.CategoricalDistribution(self.choices)
        low, high = self.low, self.high
        assert low is not None and high is not None  # set for every numeric range
        if self.kind == "int":
            return optuna.distributions.IntDistribution(int(low), int(high), log=self.log, step=int(self.step or 1))
        return optuna.distributions.FloatDistribution(float(low), float(high), log=self.log,
                                                      step=None if self.step is None else float(self.step))

    def record(self) -> dict:
        """Plain data for the study's settings (a resumed study must search the same space)."""
        out = {k: v for k, v in dataclasses.asdict(self).items() if v is not None and v is not False and v != ()}
        if self.choices:
            out["choices"] = list(self.choices)
        return out


@dataclass(frozen=True)
class SearchSpace:
    source: Path
    description: str
    dims: tuple[Dimension, ...]


def yaml_value(value: Any) -> str:
    """`value` as YAML text that reads back as the same value (an override's right-hand side)."""
    text = yaml.safe_dump(value, default_flow_style=True, width=10_000)
    text = text[:-len("\n...\n")] if text.endswith("\n...\n") else text.rstrip("\n")
    return text


def _declared(pipeline, kind: str):
    """The Params dataclass behind a pipeline key's first part (a stage kind or `detections`)."""
    return pipeline.detections if kind == "detections" else pipeline.stages[kind].params


def _base_value(pipeline, key: str) -> Any:
    parts = key.split(".")
    return getattr(_declared(pipeline, parts[0]), parts[-1])


def _param_type(tp: Any) -> tuple[str, tuple]:
    """("int" | "float" | "bool" | "literal" | "str" | "other", literal choices) of a declared type;
    `X | None` counts as X (the range never proposes null)."""
    origin = get_origin(tp)
    if origin is Union or type(tp).__name__ == "UnionType":
        options = [a for a in get_args(tp) if a is not type(None)]
        if len(options) == 1:
            return _param_type(options[0])
        return "other", ()
    if origin is Literal:
        return "literal", get_args(tp)
    for name, t in (("bool", bool), ("int", int), ("float", float), ("str", str)):
        if tp is t:
            return name, ()
    return "other", ()


def load_space(path: str | Path, pipeline, registry, base_overrides: list[str] | None = None) -> SearchSpace:
    """Read and validate a search-space YAML against `pipeline`'s real parameter names and types.

    Every error names the space file, its line and the key, with a "did you mean" where one fits;
    each bound and choice is also validated as a value of the pipeline (the stage's own bounds)."""
    from mifkit.config import _load_located, resolve_pipeline
    from mifkit.stages import KINDS

    path = Path(path)
    if not path.is_file():
        raise MifkitError("search-space file not found", file=path, key="--space")
    data, loc = _load_located(path)

    def fail(message: str, *key: str) -> MifkitError:
        k = tuple(key)
        while k and k not in loc:
            k = k[:-1]
        return MifkitError(message, file=path, line=loc[k][1] if k else 1, key=".".join(key) or None)

    if not isinstance(data, dict) or "params" not in data:
        raise MifkitError("a search space is a mapping with `params:` (dotted pipeline key -> range)",
                          file=path, line=1)
    for k in data:
        if k not in SPACE_TOP_KEYS:
            close = difflib.get_close_matches(k, SPACE_TOP_KEYS, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise fail(f"unknown top-level key; allowed: {', '.join(SPACE_TOP_KEYS)}{hint}", k)
    description = data.get("description") or ""
    if not isinstance(description, str):
        raise fail("expected a string", "description")
    params = data["params"]
    if not isinstance(params, dict) or not params:
        raise fail("expected a non-empty mapping of dotted pipeline keys to ranges", "params")
    firsts = ("detections",) + KINDS
    dims: list[Dimension] = []
    for dotted, spec in params.items():
        where = ("params", dotted)
        parts = dotted.split(".")
        if parts[0] not in firsts:
            close = difflib.get_close_matches(parts[0], firsts, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise fail(f"unknown pipeline section {parts[0]!r}; a key is detections.NAME or KIND.params.NAME "
                       f"(KIND one of {', '.join(KINDS)}){hint}", *where)
        if parts[0] != "detections" and len(parts) == 2 and parts[1] == "use":
            raise fail("tune searches parameters, not stages: compare stages with `mifkit ablate`", *where)
        shape_ok = len(parts) == 2 if parts[0] == "detections" else (len(parts) == 3 and parts[1] == "params")
        if not shape_ok:
            raise fail("expected detections.NAME or KIND.params.NAME", *where)
        declared = _declared(pipeline, parts[0])
        names = [f.name for f in dataclasses.fields(declared)]
        if parts[-1] not in names:
            owner = "detections" if parts[0] == "detections" else \
                f"{parts[0]} stage {pipeline.stages[parts[0]].name!r}"
            close = difflib.get_close_matches(parts[-1], names, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise fail(f"unknown parameter of {owner}; its parameters: {', '.join(names) or '(none)'}{hint}",
                       *where)
        if not isinstance(spec, dict):
            raise fail("expected a range {low:, high:[, log:, step:]} or {choices: [...]}", *where)
        for k in spec:
            if k not in RANGE_KEYS:
                close = difflib.get_close_matches(str(k), RANGE_KEYS, n=1)
                hint = f"; did you mean '{close[0]}'?" if close else ""
                raise fail(f"unknown range key; allowed: {', '.join(RANGE_KEYS)}{hint}", *where, k)
        ptype, literal = _param_type(get_type_hints(type(declared))[parts[-1]])
        dim = _dimension(dotted, spec, ptype, literal, lambda m, *k, at=where: fail(m, *at, *k))
        for value in (dim.choices if dim.kind == "categorical" else (dim.low, dim.high)):
            try:  # the stage's own validation: type and bounds of the parameter
                overrides = list(base_overrides or []) + [f"{dotted}={yaml_value(value)}"]
                resolve_pipeline(pipeline.source, registry, overrides)
            except MifkitError as err:
                raise fail(f"{value!r} is not a valid value: {err.message}", *where) from None
        dims.append(dim)
    return SearchSpace(path, description, tuple(dims))


def _dimension(dotted: str, spec: dict, ptype: str, literal: tuple, fail) -> Dimension:
    def number(name: str, integer: bool):
        value = spec.get(name)
        if integer and not (isinstance(value, int) and not isinstance(value, bool)):
            raise fail(f"expected an integer (the parameter is an int), got {value!r}", name)
        if not integer and not (isinstance(value, (int, float)) and not isinstance(value, bool)
                                and math.isfinite(value)):
            raise fail(f"expected a finite number, got {value!r}", name)
        assert value is not None
        return value if integer else float(value)

    if "choices" in spec:
        extra = [k for k in spec if k != "choices"]
        if extra:
            raise fail("a categorical range has only `choices:`", extra[0])
        choices = spec["choices"]
        if not isinstance(choices, list) or not choices:
            raise fail("empty range: expected a non-empty list of choices", "choices")
        if len({json.dumps(c, sort_keys=True) for c in choices}) != len(choices):
            raise fail("a choice is listed twice", "choices")
        if not all(c is None or isinstance(c, (bool, int, float, str)) for c in choices):
            raise fail("choices must be numbers, strings, booleans or null", "choices")
        return Dimension(dotted, "categorical", choices=tuple(choices))
    if ptype in ("bool", "literal", "str"):
        shown = "true, false" if ptype == "bool" else ", ".join(map(repr, literal)) or "strings"
        raise fail(f"a {ptype} parameter takes `choices:` (e.g. of {shown}), not low/high", *([k for k in spec][:1]))
    if ptype == "other":
        raise fail("only int, float, bool and one-of parameters can be searched")
    for name in ("low", "high"):
        if name not in spec:
            raise fail(f"missing `{name}:` (or give `choices:`)")
    integer = ptype == "int"
    low, high = number("low", integer), number("high", integer)
    if not low < high:
        raise fail(f"empty range: low ({low}) must be below high ({high})", "high")
    log = spec.get("log", False)
    if not isinstance(log, bool):
        raise fail("expected true or false", "log")
    step = spec.get("step")
    if step is not None:
        step = number("step", integer)
        if step <= 0:
            raise fail("expected a step > 0", "step")
        if log:
            raise fail("step and log cannot be combined (Optuna samples a log range continuously)", "step")
        if step > high - low:
            raise fail(f"empty range: step {step} is wider than high - low", "step")
    if log and low <= 0:
        raise fail("a log range needs low > 0", "low")
    return Dimension(dotted, "int" if integer else "float", low, high, log, step)


# --------------------------------------------------------------------------- folds and metrics


def check_metric(name: str) -> str:
    if name in MAXIMISE or name in MINIMISE:
        return "maximize" if name in MAXIMISE else "minimize"
    if name in NOT_OBJECTIVES:
        raise MifkitError(f"{name!r} counts the data, the same for every trial; pick one of "
                          f"{', '.join(MAXIMISE + MINIMISE)}", key="--metric")
    close = difflib.get_close_matches(name, MAXIMISE + MINIMISE, n=1) or \
        difflib.get_close_matches(name.upper(), [m.upper() for m in MAXIMISE + MINIMISE], n=1)
    if close and close[0] not in MAXIMISE + MINIMISE:
        close = [m for m in MAXIMISE + MINIMISE if m.upper() == close[0]]
    hint = f"; did you mean '{close[0]}'?" if close else ""
    raise MifkitError(f"TrackEval has no metric {name!r}; one of {', '.join(MAXIMISE + MINIMISE)}{hint}",
                      key="--metric")


def video_of(name: str) -> str:
    """The footage a sequence shows: MOT17-05-DPM, -FRCNN and -SDP are one video under three detectors."""
    from mifkit.io.mot import DETECTOR_SUFFIX

    return DETECTOR_SUFFIX.sub(lambda m: m.group(0)[len(m.group(1)) + 1:], name)


def make_folds(names: list[str], k: int) -> list[list[str]]:
    """K validation splits by video: the sorted videos go round-robin (video i to fold i mod K), each with
    all of its sequences, so no footage is on both sides of a fold (MOT17's three detector copies)."""
    names = sorted(names)
    if k < 2:
        raise MifkitError(f"expected at least 2 folds, got {k}", key="--folds")
    videos = sorted({video_of(n) for n in names})
    if k > len(videos):
        what = f"{len(names)} sequences" + (f" of {len(videos)} videos" if len(videos) < len(names) else "")
        raise MifkitError(f"{k} folds need at least {k} videos; --data has {what}"
                          + (" (use --val DIR for a separate validation set)" if len(videos) < 2 else ""),
                          key="--folds")
    fold_of = {v: i % k for i, v in enumerate(videos)}
    return [[n for n in names if fold_of[video_of(n)] == i] for i in range(k)]


def combined_metric(raw: dict, sequences: list[str], metric: str) -> float:
    """TrackEval's combination over `sequences` of per-sequence raw results, flattened as mifkit eval."""
    from mifkit.evaluation import _flatten, _metric_objects

    metrics = _metric_objects()
    combined = {name: m.combine_sequences({s: raw[s][name] for s in sorted(sequences)})
                for name, m in metrics.items()}
    return float(_flatten(combined)[metric])


# --------------------------------------------------------------------------- the study


@dataclass
class TuneSetup:
    pipeline_ref: str
    space_path: Path
    data: Path
    metric: str
    trials: int
    out: Path
    folds: int | None = 3
    val: Path | None = None
    seed: int = 0
    overrides: list[str] = dataclasses.field(default_factory=list)
    camera_motion: Path | None = None
    jobs: int = 1
    executor: str = "local"
    ray_address: str | None = None
    progress: bool = False


@dataclass
class TuneResult:
    best_number: int  # position of the best trial among the completed ones (0-based)
    best_params: dict[str, Any]
    best_value: float
    rows: list[dict]
    files: dict[str, Path]


def import_optuna():
    try:
        import optuna
    except ImportError:
        from mifkit.executors import TUNE_EXTRA

        raise MifkitError(f"mifkit tune needs Optuna, an optional extra: {TUNE_EXTRA}", key="tune") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def _sequence_names(folder: Path, key: str) -> list[str]:
    from mifkit.io.mot import find_sequences, read_detections, read_seqinfo

    if not folder.is_dir():
        raise MifkitError("folder not found", file=folder, key=key)
    names = []
    for seq_dir in find_sequences(folder):
        info = read_seqinfo(seq_dir)
        read_detections(seq_dir / "det" / "det.txt", info)
        if not (seq_dir / "gt" / "gt.txt").is_file():
            raise MifkitError(f"sequence {seq_dir.name!r} has no gt/gt.txt: tuning needs ground truth",
                              file=seq_dir, key=key)
        names.append(seq_dir.name)
    return names


class _Lock:
    """One `mifkit tune` per output folder: a second one would interleave trials in the journal."""

    def __init__(self, path: Path) -> None:
        self.handle = open(path, "a+")
        try:
            fcntl.flock(self.handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.handle.close()
            raise MifkitError("another mifkit tune is running on this output folder", file=path.parent,
                              key="--out") from None

    def release(self) -> None:
        self.handle.close()


def _trial_seed(seed: int, completed: int) -> int:
    """The sampler seed of the next trial: from the study seed and how many trials completed, so a
    resumed study proposes exactly what an uninterrupted one would have."""
    return (seed * 1_000_003 + completed * 7_919 + 17) % (2 ** 32)


def tune(setup: TuneSetup) -> TuneResult:
    from mifkit.config import resolve_pipeline
    from mifkit.executors import make_executor
    from mifkit.io.paths import check_output_dir
    from mifkit.plugins import build_registry

    optuna = import_optuna()
    if setup.trials < 1:
        raise MifkitError(f"expected at least one trial, got {setup.trials}", key="--trials")
    direction = check_metric(setup.metric)
    registry = build_registry()
    base = resolve_pipeline(setup.pipeline_ref, registry, setup.overrides)
    space = load_space(setup.space_path, base, registry, setup.overrides)
    train_names = _sequence_names(setup.data, "--data")
    if setup.val is not None:
        val_names = _sequence_names(setup.val, "--val")
        folds = [(train_names, val_names)]
    else:
        splits = make_folds(train_names, setup.folds or 3)
        folds = [([n for n in train_names if n not in split], split) for split in splits]
    if setup.camera_motion is not None and not setup.camera_motion.is_dir():
        raise MifkitError("camera-motion folder not found", file=setup.camera_motion, key="--camera-motion")
    out = setup.out
    check_output_dir(out)
    executor = make_executor(setup.executor, jobs=setup.jobs, ray_address=setup.ray_address)
    out.mkdir(parents=True, exist_ok=True)

    settings = {"pipeline": str(base.source), "set": list(setup.overrides), "space": [d.record() for d in space.dims],
                "metric": setup.metric, "folds": [[tr, va] for tr, va in folds], "seed": setup.seed,
                "val": setup.val is not None}
    lock = _Lock(out / ".tune.lock")
    try:
        study = _open_study(optuna, out, settings, direction)
        completed = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
        bar = None
        if setup.progress:
            from tqdm import tqdm

            bar = tqdm(total=setup.trials, initial=min(len(completed), setup.trials), unit="trial",
                       desc=f"tune {base.name}", leave=False, disable=None)
        try:
            while len(completed) < setup.trials:
                study.sampler = optuna.samplers.TPESampler(seed=_trial_seed(setup.seed, len(completed)))
                trial = study.ask({d.key: d.distribution() for d in space.dims})
                try:
                    figures = _run_trial(trial.params, base, registry, setup, folds, executor, out)
                except BaseException:
                    study.tell(trial, state=optuna.trial.TrialState.FAIL)
                    raise
                for name, value in figures.items():
                    trial.set_user_attr(name, value)
                study.tell(trial, figures["train_mean"])
                completed.append(study.trials[trial.number])
                if bar is not None:
                    pick = max if direction == "maximize" else min
                    bar.set_postfix({f"best {setup.metric}": f"{pick(float(t.value) for t in completed):.2f}"})
                    bar.update(1)
        finally:
            if bar is not None:
                bar.close()
        rows = _rows(completed[:setup.trials] if len(completed) > setup.trials else completed, space)
        best_index = _best_index(rows, direction)
        files = _write_outputs(out, rows, best_index, space, base, setup, folds, direction, completed)
    finally:
        lock.release()
    best = rows[best_index]
    return TuneResult(best_index, {d.key: best["params"][d.key] for d in space.dims}, best["train_mean"], rows, files)


def _open_study(optuna, out: Path, settings: dict, direction: str):
    """The study in OUT/study.journal: created, or continued when its settings are these."""
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    storage = JournalStorage(JournalFileBackend(str(out / JOURNAL)))
    existing = [s.study_name for s in storage.get_all_studies()]
    if STUDY_NAME in existing:
        study = optuna.load_study(study_name=STUDY_NAME, storage=storage)
        recorded = study.user_attrs.get("settings")
        if recorded != json.loads(json.dumps(settings)):
            differing = sorted(k for k in settings if (recorded or {}).get(k) != json.loads(json.dumps(settings[k])))
            raise MifkitError(f"{out / JOURNAL} holds a study with other settings ({', '.join(differing)}); "
                              f"rerun with the same ones to continue it, or pick another --out", key="--out")
        for t in study.trials:  # a trial a killed run left running never finishes: it failed
            if t.state == optuna.trial.TrialState.RUNNING:
                study.tell(t.number, state=optuna.trial.TrialState.FAIL)
        return study
    study = optuna.create_study(study_name=STUDY_NAME, storage=storage, direction=direction)
    study.set_user_attr("settings", settings)
    return study


def trial_overrides(params: dict[str, Any]) -> list[str]:
    return [f"{key}={yaml_value(value)}" for key, value in params.items()]


def _run_trial(params: dict, base, registry, setup: TuneSetup, folds, executor, out: Path) -> dict:
    """Track every sequence with the trial's parameters, score each once, combine per fold."""
    from mifkit.config import resolve_pipeline
    from mifkit.evaluation import evaluate_raw
    from mifkit.runner import RunOptions, run

    overrides = list(setup.overrides) + trial_overrides(params)
    pipeline = resolve_pipeline(base.source, registry, overrides)
    options = RunOptions(camera_motion_dir=setup.camera_motion, progress=False)
    raw: dict = {}
    with tempfile.TemporaryDirectory(prefix=".trial-", dir=out) as tmp:
        sets = [(setup.data, Path(tmp) / "data")] + ([(setup.val, Path(tmp) / "val")] if setup.val else [])
        for data, results_dir in sets:
            run(pipeline, registry, data, results_dir, options, jobs=setup.jobs, overrides=overrides,
                executor=executor)
            raw.update(evaluate_raw(results_dir, data))
    train = [combined_metric(raw, tr, setup.metric) for tr, _ in folds]
    val = [combined_metric(raw, va, setup.metric) for _, va in folds]
    return {"train": train, "val": val, "train_mean": sum(train) / len(train), "val_mean": sum(val) / len(val)}


def _rows(trials, space: SearchSpace) -> list[dict]:
    return [{"trial": i, "params": {d.key: t.params[d.key] for d in space.dims},
             "train_mean": t.user_attrs["train_mean"], "val_mean": t.user_attrs["val_mean"],
             "train": t.user_attrs["train"], "val": t.user_attrs["val"]} for i, t in enumerate(trials)]


def _best_index(rows: list[dict], direction: str) -> int:
    """The first trial with the best mean train figure (ties go to the earlier trial)."""
    sign = 1.0 if direction == "maximize" else -1.0
    return max(range(len(rows)), key=lambda i: (sign * rows[i]["train_mean"], -i))


def _per_fold_choice(rows: list[dict], direction: str) -> list[tuple[int, float, float]]:
    """For each fold, the trial best on that fold's train split and its (train, held-out) figure."""
    sign = 1.0 if direction == "maximize" else -1.0
    out = []
    for f in range(len(rows[0]["train"])):
        i = max(range(len(rows)), key=lambda i: (sign * rows[i]["train"][f], -i))
        out.append((i, rows[i]["train"][f], rows[i]["val"][f]))
    return out


def trials_csv(rows: list[dict], space: SearchSpace, metric: str) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    n_folds = len(rows[0]["train"]) if rows else 0
    writer.writerow(["trial"] + [d.key for d in space.dims] + [f"train_{metric}_mean", f"val_{metric}_mean"]
                    + [f"{split}_{metric}_fold{f + 1}" for f in range(n_folds) for split in ("train", "val")])
    for r in rows:
        cells = [r["trial"]] + [yaml_value(r["params"][d.key]) for d in space.dims]
        cells += [f"{r['train_mean']:.6f}", f"{r['val_mean']:.6f}"]
        cells += [f"{r[split][f]:.6f}" for f in range(n_folds) for split in ("train", "val")]
        writer.writerow(cells)
    return buf.getvalue()


def best_pipeline_yaml(base, best_params: dict[str, Any], out: Path, overrides: list[str], header: str) -> str:
    """A pipeline that `extends:` the base (path relative to OUT) and sets only what changed."""
    from mifkit.config import parse_override

    base_path = Path(os.path.abspath(base.source))
    doc: dict[str, Any] = {"extends": os.path.relpath(base_path, os.path.abspath(out)),
                           "name": f"{base.name}_tuned"}
    sets = [parse_override(text) for text in overrides]
    sets += [(tuple(k.split(".")), v) for k, v in best_params.items()
             if not _same(v, _base_value(base, k))]
    for key, value in sets:
        node = doc
        for part in key[:-1]:
            node = node.setdefault(part, {})
        node[key[-1]] = copy.deepcopy(value)
    body = yaml.safe_dump(doc, sort_keys=False, default_flow_style=False, width=10_000)
    return "".join(f"# {line}\n" for line in header.splitlines()) + body


def _same(a: Any, b: Any) -> bool:
    return type(a) is type(b) and a == b or (isinstance(a, (int, float)) and not isinstance(a, bool)
                                             and isinstance(b, (int, float)) and not isinstance(b, bool) and a == b)


def _write_outputs(out: Path, rows, best_index, space, base, setup: TuneSetup, folds, direction, completed):
    from mifkit.io.atomic import atomic_write_text

    metric = setup.metric
    best = rows[best_index]
    per_fold = _per_fold_choice(rows, direction)
    held_out = sum(v for _, _, v in per_fold) / len(per_fold)
    n_folds = len(folds)
    protocol = "train on --data, validate on --val" if setup.val else f"{n_folds} folds of the sequences"
    header = (f"mifkit tune: trial {best_index} of {len(rows)} is best, {metric} {best['train_mean']:.2f} "
              f"(mean over the train splits; {protocol}), {best['val_mean']:.2f} held out.\n"
              f"Search space: {os.path.relpath(os.path.abspath(setup.space_path), os.path.abspath(out))}.")
    files = {
        "csv": atomic_write_text(out / "trials.csv", trials_csv(rows, space, metric)),
        "best": atomic_write_text(out / "best.yaml",
                                  best_pipeline_yaml(base, best["params"], out, setup.overrides, header)),
    }
    lines = [f"# mifkit tune {base.name}: {metric}, {len(rows)} trials, {protocol}", "",
             f"Best trial: {best_index} ({', '.join(f'{k}={yaml_value(v)}' for k, v in best['params'].items())})", "",
             "| fold | train sequences | validation sequences | train | held out |", "|---|---|---|---|---|"]
    for f, (tr, va) in enumerate(folds):
        lines.append(f"| {f + 1} | {', '.join(tr)} | {', '.join(va)} | {best['train'][f]:.2f} | {best['val'][f]:.2f} |")
    lines.append(f"| mean | | | {best['train_mean']:.2f} | {best['val_mean']:.2f} |")
    lines += ["", "Chosen per fold on that fold's train split alone, scored on its held-out split:", "",
              "| fold | trial | train | held out |", "|---|---|---|---|"]
    lines += [f"| {f + 1} | {i} | {tr:.2f} | {va:.2f} |" for f, (i, tr, va) in enumerate(per_fold)]
    lines.append(f"| mean | | | {held_out:.2f} |")
    files["summary"] = atomic_write_text(out / "summary.md", "\n".join(lines) + "\n")
    files["history"], files["importance"] = _plots(out, rows, space, metric, direction, completed)
    return files


def _plots(out: Path, rows, space: SearchSpace, metric: str, direction: str, completed) -> tuple[Path, Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    from mifkit.io.atomic import atomic_write_bytes

    def save(fig, name: str) -> Path:
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})
        plt.close(fig)
        return atomic_write_bytes(out / name, buf.getvalue())

    xs = [r["trial"] for r in rows]
    train = [r["train_mean"] for r in rows]
    pick = max if direction == "maximize" else min
    best_so_far = [pick(train[:i + 1]) for i in range(len(train))]
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.plot(xs, train, "o", color="tab:blue", label=f"{metric}, mean over train splits (objective)")
    ax.plot(xs, [r["val_mean"] for r in rows], "x", color="tab:orange", label=f"{metric}, mean over held-out splits")
    ax.step(xs, best_so_far, where="post", color="tab:red", label="best objective so far")
    ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    ax.set_xlabel("trial")
    ax.set_ylabel(metric)
    ax.set_title("optimisation history")
    ax.legend(fontsize=8)
    fig.tight_layout()
    history = save(fig, "history.png")

    fig, ax = plt.subplots(figsize=(6.4, max(2.4, 1.2 + 0.5 * len(space.dims))))
    importances = _importances(completed, space, direction)
    if importances is None:
        ax.text(0.5, 0.5, "parameter importance needs more completed trials", ha="center", va="center")
        ax.set_axis_off()
    else:
        keys = [d.key for d in space.dims][::-1]
        ax.barh(keys, [importances.get(k, 0.0) for k in keys], color="tab:blue")
        ax.set_xlabel("importance (PED-ANOVA, share of the total)")
        ax.set_xlim(0, 1)
    ax.set_title("parameter importance")
    fig.tight_layout()
    return history, save(fig, "importance.png")


def _importances(completed, space: SearchSpace, direction: str) -> dict[str, float] | None:
    """Optuna's PED-ANOVA importances (no scikit-learn needed); None while too few trials differ."""
    import optuna
    from optuna.importance import PedAnovaImportanceEvaluator, get_param_importances

    if len(completed) < 3:
        return None
    study = optuna.create_study(direction="maximize" if direction == "maximize" else "minimize")
    study.add_trials(completed)
    try:
        found = get_param_importances(study, evaluator=PedAnovaImportanceEvaluator(),
                                      params=[d.key for d in space.dims])
    except (ValueError, RuntimeError, ZeroDivisionError, IndexError):
        return None
    if not found or not all(math.isfinite(v) for v in found.values()):
        return None
    return dict(found)


# --------------------------------------------------------------------------- command line


def cmd_tune(args) -> int:
    if args.val and args.folds is not None:
        raise MifkitError("give either --folds K or --val DIR, not both", key="--val")
    setup = TuneSetup(args.pipeline, Path(args.space), Path(args.data), args.metric, args.trials, Path(args.out),
                      folds=args.folds if args.folds is not None else 3, val=Path(args.val) if args.val else None,
                      seed=args.seed, overrides=list(args.set),
                      camera_motion=Path(args.camera_motion) if args.camera_motion else None, jobs=args.jobs,
                      executor=args.executor, ray_address=args.ray_address, progress=not args.quiet)
    result = tune(setup)
    sys.stdout.write(result.files["summary"].read_text())
    print("wrote " + ", ".join(str(result.files[k]) for k in ("best", "csv", "summary", "history", "importance")))
    return 0


def register(subparsers) -> None:
    from mifkit.cli import positive_int
    from mifkit.executors import add_executor_options

    p = subparsers.add_parser("tune", help="search a pipeline's parameters with Optuna, cross-validated by sequence")
    p.add_argument("pipeline", help="base pipeline YAML, or the name of a shipped one")
    p.add_argument("--space", required=True, help="search-space YAML (params: dotted key -> range)")
    p.add_argument("--data", required=True, help="folder of MOTChallenge sequences with gt/gt.txt")
    p.add_argument("--metric", default="HOTA", help="TrackEval figure to optimise (default HOTA)")
    p.add_argument("--trials", type=positive_int, required=True,
                   help="completed trials the study should hold (a rerun continues up to this many)")
    p.add_argument("--folds", type=positive_int, help="cross-validation folds over --data's sequences (default 3)")
    p.add_argument("--val", help="a separate folder of validation sequences, instead of --folds")
    p.add_argument("--seed", type=int, default=0, help="sampler seed (default 0)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key of the base pipeline for every trial (repeatable)")
    p.add_argument("--camera-motion", help="folder of GMC-<seq>.txt camera-motion files")
    p.add_argument("--out", required=True, help="folder for the study, best.yaml, trials.csv, summary.md and plots")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_executor_options(p, jobs=True)
    p.set_defaults(func=cmd_tune)
