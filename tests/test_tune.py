"""`mifkit tune` on the two 30-frame MOT17 fixture sequences: a 2-parameter space, 2 folds, a few
trials; local vs Ray (the same trials and best trial), resuming, the outputs, and each bad input."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import pytest
import yaml

from helpers import BAD, DATA, MINI_SEQ
from mifkit.errors import MifkitError

pytest.importorskip("optuna", reason="mifkit[tune] not installed (scripts/setup.sh installs it)")

SEQS = DATA / "motion" / "seqs"
BASE = """\
name: base
detections: {min_score: 0.5}
motion: {use: kalman}
association: {use: mif}
lifecycle: {use: default, params: {min_hits: 2, min_length: 3}}
"""
SPACE = """\
description: two parameters of the base
params:
  lifecycle.params.max_age: {low: 5, high: 40, step: 5}
  association.params.min_iou: {low: 0.1, high: 0.5}
"""


@pytest.fixture
def setup_files(tmp_path):
    (tmp_path / "cfg").mkdir()
    base = tmp_path / "cfg" / "base.yaml"
    base.write_text(BASE)
    space = tmp_path / "cfg" / "space.yaml"
    space.write_text(SPACE)
    return base, space


def tune_args(base, space, out, trials=3, *extra):
    return ("tune", base, "--space", space, "--data", SEQS, "--folds", "2", "--trials", str(trials),
            "--out", out, "--quiet", *extra)


def read_csv(path: Path) -> list[dict]:
    return list(csv.DictReader(path.open()))


def test_tune_writes_best_pipeline_csv_and_plots(cli, setup_files, tmp_path):
    from mifkit.config import resolve_pipeline
    from mifkit.evaluation import evaluate
    from mifkit.plugins import build_registry

    base, space = setup_files
    out = tmp_path / "out"
    code, stdout, err = cli(*tune_args(base, space, out))
    assert code == 0, err
    rows = read_csv(out / "trials.csv")
    assert [r["trial"] for r in rows] == ["0", "1", "2"]
    assert list(rows[0])[:5] == ["trial", "lifecycle.params.max_age", "association.params.min_iou",
                                 "train_HOTA_mean", "val_HOTA_mean"]
    # folds of sorted names: fold 1 validates on MOT17-05, fold 2 on MOT17-10; the objective is the
    # mean of the train splits, each fold's own figures beside it
    for r in rows:
        assert float(r["train_HOTA_mean"]) == pytest.approx(
            (float(r["train_HOTA_fold1"]) + float(r["train_HOTA_fold2"])) / 2, abs=1e-5)
        assert float(r["val_HOTA_fold1"]) == pytest.approx(float(r["train_HOTA_fold2"]), abs=1e-6)
    best = max(range(len(rows)), key=lambda i: (float(rows[i]["train_HOTA_mean"]), -i))
    assert f"Best trial: {best} " in stdout
    # best.yaml extends the base by a relative path and sets only the trial's changed parameters
    doc = yaml.safe_load((out / "best.yaml").read_text())
    assert doc["extends"] == "../cfg/base.yaml" and doc["name"] == "base_tuned"
    assert set(doc) <= {"extends", "name", "lifecycle", "association"}
    registry = build_registry()
    tuned = resolve_pipeline(out / "best.yaml", registry)
    assert tuned.stages["lifecycle"].params.max_age == int(rows[best]["lifecycle.params.max_age"])
    assert tuned.stages["association"].params.min_iou == float(rows[best]["association.params.min_iou"])
    assert tuned.stages["lifecycle"].params.min_hits == 2  # the base's own values are inherited
    # the CSV's fold figure is what mifkit run + mifkit eval give for the best pipeline
    assert cli("run", out / "best.yaml", "--data", SEQS, "--out", tmp_path / "rerun", "--quiet")[0] == 0
    held_out = evaluate(tmp_path / "rerun", SEQS, sequences=["MOT17-05-FRCNN"])["COMBINED"]["HOTA"]
    assert float(rows[best]["val_HOTA_fold1"]) == pytest.approx(held_out, abs=1e-6)
    for name in ("history.png", "importance.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "held out" in (out / "summary.md").read_text()
    assert not list(out.glob(".trial-*"))  # trial result folders are temporary


def test_folds_keep_the_detector_copies_of_a_video_together():
    from mifkit.tune import make_folds

    names = [f"MOT17-{v:02d}-{d}" for v in (2, 4, 5, 9, 10, 11, 13) for d in ("SDP", "DPM", "FRCNN")]
    folds = make_folds(names + ["TUD-Campus"], 3)
    assert sorted(n for f in folds for n in f) == sorted(names + ["TUD-Campus"])
    for fold in folds:
        videos = {n.rsplit("-", 1)[0] for n in fold if n.startswith("MOT17")}
        assert all(f"{v}-{d}" in fold for v in videos for d in ("DPM", "FRCNN", "SDP"))
    assert folds[0][:3] == ["MOT17-02-DPM", "MOT17-02-FRCNN", "MOT17-02-SDP"]
    with pytest.raises(MifkitError, match="3 folds need at least 3 videos; --data has 6 sequences of 2 videos"):
        make_folds(names[:6], 3)


def test_fold_combination_equals_trackeval_combined(tmp_path, cli):
    from mifkit.evaluation import evaluate, evaluate_raw
    from mifkit.tune import combined_metric, make_folds

    assert make_folds(["c", "a", "b", "d", "e"], 2) == [["a", "c", "e"], ["b", "d"]]
    assert cli("run", "kalman", "--data", SEQS, "--out", tmp_path, "--quiet")[0] == 0
    raw = evaluate_raw(tmp_path, SEQS)
    both = evaluate(tmp_path, SEQS)["COMBINED"]
    for metric in ("HOTA", "IDF1", "IDSW"):
        assert combined_metric(raw, ["MOT17-05-FRCNN", "MOT17-10-FRCNN"], metric) == pytest.approx(both[metric])
    one = evaluate(tmp_path, SEQS, sequences=["MOT17-10-FRCNN"])["COMBINED"]["MOTA"]
    assert combined_metric(raw, ["MOT17-10-FRCNN"], "MOTA") == pytest.approx(one)


def test_resume_continues_the_study_as_if_uninterrupted(cli, setup_files, tmp_path):
    base, space = setup_files
    assert cli(*tune_args(base, space, tmp_path / "resumed", 2))[0] == 0
    assert len(read_csv(tmp_path / "resumed" / "trials.csv")) == 2
    # a trial a killed run left running: marked failed on resume, its proposal made again
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    storage = JournalStorage(JournalFileBackend(str(tmp_path / "resumed" / "study.journal")))
    optuna.load_study(study_name="mifkit-tune", storage=storage).ask()
    assert cli(*tune_args(base, space, tmp_path / "resumed", 4))[0] == 0
    assert cli(*tune_args(base, space, tmp_path / "once", 4))[0] == 0
    for name in ("trials.csv", "best.yaml", "summary.md", "history.png"):
        assert (tmp_path / "resumed" / name).read_bytes() == (tmp_path / "once" / name).read_bytes(), name
    # other settings on the same study: refused, not mixed in
    code, _, err = cli(*tune_args(base, space, tmp_path / "once", 4, "--metric", "IDF1"))
    assert code == 2 and "other settings (metric)" in err and len(err.strip().splitlines()) == 1


# --------------------------------------------------------------------------- Ray


@pytest.mark.xdist_group("ray")
def test_ray_executor_gives_the_same_trials_and_best(cli, setup_files, tmp_path, ray_cluster):
    base, space = setup_files
    assert cli(*tune_args(base, space, tmp_path / "local"))[0] == 0
    assert cli(*tune_args(base, space, tmp_path / "ray", 3, "--executor", "ray"))[0] == 0
    for name in ("trials.csv", "best.yaml", "summary.md"):
        assert (tmp_path / "local" / name).read_bytes() == (tmp_path / "ray" / name).read_bytes(), name


@pytest.mark.xdist_group("ray")
def test_run_on_ray_is_byte_identical(cli, tmp_path, ray_cluster):
    for executor in ("local", "ray"):
        assert cli("run", "kalman", "--data", MINI_SEQ.parent, "--out", tmp_path / executor, "--quiet",
                   "--executor", executor)[0] == 0
    name = "MOT17-09-FRCNN-mini.txt"
    assert (tmp_path / "local" / name).read_bytes() == (tmp_path / "ray" / name).read_bytes()
    assert len((tmp_path / "ray" / name).read_bytes()) > 1000


@pytest.mark.xdist_group("ray")
def test_user_error_inside_a_ray_task_is_the_same_one_line(ray_cluster):
    from mifkit.executors import RayExecutor
    from mifkit.pipeline_files import resolve_pipeline_path
    from mifkit.runner import RunOptions, _worker

    # a det.txt with a NaN on line 6: the task reads it, and its own error comes back unchanged
    seq = BAD / "det_nan"
    task = (seq, resolve_pipeline_path("kalman_ecc"), [], RunOptions(progress=False), None)
    with pytest.raises(MifkitError) as caught:
        list(RayExecutor().map(_worker, [task]))
    assert type(caught.value) is MifkitError and Path(caught.value.file) == seq / "det" / "det.txt"
    assert str(caught.value).endswith("det.txt:6: NaN or infinite value")
    assert "\n" not in str(caught.value) and "ray" not in str(caught.value).lower()


# --------------------------------------------------------------------------- bad input


def _one_line_error(cli, *args) -> str:
    code, _, err = cli(*args)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1, err
    return err


@pytest.mark.parametrize("space_text, expected", [
    ("params:\n  lifecycle.params.max_ag: {low: 5, high: 40}\n",
     r"space.yaml:2: params.lifecycle.params.max_ag: unknown parameter of lifecycle stage 'default'.*"
     r"did you mean 'max_age'"),
    ("params:\n  lifecycle.params.max_age: {low: 40, high: 40}\n", r"space.yaml:2: .*empty range"),
    ("params:\n  association.params.min_iou: {low: 0.1, high: 0.5}\n  lifecycle.params.min_hits: {choices: []}\n",
     r"space.yaml:3: .*empty range: expected a non-empty list"),
    ("params:\n  motoin.params.alpha: {low: 1, high: 2}\n", r"space.yaml:2: .*did you mean 'motion'"),
    ("params:\n  lifecycle.params.max_age: {low: 5, hihg: 40}\n", r"space.yaml:2: .*did you mean 'high'"),
    ("params:\n  lifecycle.params.max_age: {low: 5.5, high: 40}\n", r"expected an integer"),
    ("params:\n  association.params.min_iou: {low: 0.1, high: 1.5}\n", r"1.5 is not a valid value: expected a value <= 1"),
    ("params:\n  association.params.min_iou: {low: 0.0, high: 0.5, log: true}\n", r"log range needs low > 0"),
    ("params:\n  motion.use: {choices: [kalman, mi]}\n", r"not stages"),
    ("parms:\n  motion.params.alpha: {low: 1, high: 2}\n", r"space.yaml:1: .*mapping with `params:`"),
])
def test_bad_search_space_is_one_located_line(cli, setup_files, tmp_path, space_text, expected):
    import re

    base, space = setup_files
    space.write_text(space_text)
    err = _one_line_error(cli, *tune_args(base, space, tmp_path / "out"))
    assert re.search(expected, err), err
    assert not (tmp_path / "out").exists()  # nothing written before the inputs are known good


@pytest.mark.parametrize("extra, expected", [
    (("--metric", "HOTTA"), "TrackEval has no metric 'HOTTA'; .*did you mean 'HOTA'"),
    (("--metric", "GT_IDs"), "counts the data"),
    (("--executor", "ray", "--ray-address", "127.0.0.1:9"), "no Ray cluster answers at '127.0.0.1:9'"),
    (("--executor", "ray", "--ray-address", "not-an-address"), "expected HOST:PORT"),
    (("--ray-address", "127.0.0.1:9"), "--ray-address needs --executor ray"),
    (("--folds", "3"), "3 folds need at least 3 videos"),
    (("--val", str(MINI_SEQ.parent)), "either --folds K or --val DIR"),
])
def test_bad_options_are_one_line(cli, setup_files, tmp_path, extra, expected):
    import re

    base, space = setup_files
    args = list(tune_args(base, space, tmp_path / "out"))
    if "--folds" in extra:
        i = args.index("--folds")
        del args[i:i + 2]
    err = _one_line_error(cli, *args, *extra)
    assert re.search(expected, err), err
    assert not (tmp_path / "out").exists()


def test_run_with_unreachable_ray_address_is_one_line(cli, tmp_path):
    err = _one_line_error(cli, "run", "kalman", "--data", MINI_SEQ, "--out", tmp_path / "o", "--executor", "ray",
                          "--ray-address", "127.0.0.1:9")
    assert "no Ray cluster answers" in err


def test_missing_extra_names_the_install_command(cli, setup_files, tmp_path, monkeypatch):
    base, space = setup_files
    monkeypatch.setitem(sys.modules, "optuna", None)  # import optuna -> ImportError
    err = _one_line_error(cli, *tune_args(base, space, tmp_path / "out"))
    assert "pip install 'mifkit[tune]'" in err
    monkeypatch.setitem(sys.modules, "ray", None)
    err = _one_line_error(cli, "run", "kalman", "--data", MINI_SEQ, "--out", tmp_path / "o", "--executor", "ray")
    assert "pip install 'mifkit[tune]'" in err


@pytest.mark.xdist_group("ray")
def test_ablate_on_ray_writes_the_same_rows(cli, tmp_path, ray_cluster):
    gmc = DATA / "motion" / "gmc"
    (tmp_path / "base.yaml").write_text(BASE)
    (tmp_path / "ab.yaml").write_text("name: tiny\nrows:\n  - {label: Kalman, pipeline: base.yaml}\n"
                                      "  - {label: MI, pipeline: base.yaml, set: ['motion.use=mi']}\n")
    tables = {}
    for executor in ("local", "ray"):
        code, _, err = cli("ablate", tmp_path / "ab.yaml", "--data", SEQS, "--camera-motion", gmc,
                           "--out", tmp_path / executor, "--quiet", "--executor", executor)
        assert code == 0, err
        # every column but frames/s (a timing) is the same
        tables[executor] = [r[:5] + r[6:] for r in csv.reader((tmp_path / executor / "tiny.csv").open())]
    assert tables["local"] == tables["ray"] and len(tables["ray"]) == 3 and tables["ray"][2][4] != ""
    for row in ("kalman", "mi"):
        for f in (tmp_path / "local" / row).glob("*.txt"):
            assert f.read_bytes() == (tmp_path / "ray" / row / f.name).read_bytes()


def test_shipped_example_space_is_valid_for_mi():
    from mifkit.config import resolve_pipeline
    from mifkit.plugins import build_registry
    from mifkit.tune import load_space

    registry = build_registry()
    space = load_space(DATA.parent.parent / "examples" / "tune" / "mi_space.yaml",
                       resolve_pipeline("mi", registry), registry)
    kinds = {d.key: d.kind for d in space.dims}
    assert kinds["lifecycle.params.max_age"] == "int" and kinds["motion.params.alpha"] == "float"
    assert kinds["association.params.second_round"] == "categorical"
