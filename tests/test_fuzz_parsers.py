"""Fuzzing every user-facing parser: each input either parses or raises MifkitError, never another
exception (docs/reliability.md).

The CI profile is deterministic (`derandomize=True`: the same examples every run) and bounded
(well under a minute for the whole file). `MIFKIT_FUZZ_PROFILE=long` explores with a random seed
and many more examples:

    MIFKIT_FUZZ_PROFILE=long .venv/bin/python -m pytest -q tests/test_fuzz_parsers.py --hypothesis-show-statistics
"""

from __future__ import annotations

import json
import os
import string
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from helpers import ROOT
from mifkit.errors import MifkitError
from mifkit.stages import SequenceInfo

PROFILES = {
    "ci": dict(max_examples=300, derandomize=True),
    "long": dict(max_examples=5000, derandomize=False),
}
PROFILE = os.environ.get("MIFKIT_FUZZ_PROFILE", "ci")
if PROFILE not in PROFILES:
    raise RuntimeError(f"MIFKIT_FUZZ_PROFILE must be one of {', '.join(PROFILES)}, got {PROFILE!r}")
FUZZ = settings(**PROFILES[PROFILE], deadline=None, database=None, print_blob=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.function_scoped_fixture])

KALMAN = ROOT / "pipelines" / "kalman.yaml"
SEQ = SequenceInfo("fuzz", 30.0, 50, 640, 480)


@pytest.fixture(scope="module")
def registry():
    from mifkit.plugins import build_registry

    return build_registry()


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def write(path: Path, data: str | bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(data, str):
        data = data.encode("utf-8", "surrogatepass")
    path.write_bytes(data)
    return path


def parses_or_user_error(fn, *args, **kwargs):
    """The property: the call returns, or raises MifkitError with a one-line message."""
    try:
        return fn(*args, **kwargs)
    except MifkitError as err:
        assert "\n" not in str(err), str(err)
        return None


# --------------------------------------------------------------------------- text grammars

NUMBER_TOKENS = st.one_of(
    st.integers(-3, 2000).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(-1e4, 1e4).map(lambda v: f"{v:.2f}"),
    st.sampled_from(["1e308", "-1e308", "1e-320", "nan", "inf", "-inf", "-0", "0x10", "1_000", "", " ", "abc",
                     "１", "1e9", "9" * 40, "+1", ".5", "5.", "1e", "--1", "\x00", "\ufeff1", "٣"]),
)
SEPARATORS = st.sampled_from([",", ", ", "\t", " ", ";", ",,"])
NEWLINES = st.sampled_from(["\n", "\r\n", "\r"])


@st.composite
def row_files(draw, min_cols: int = 7, max_cols: int = 11):
    """Text of comma-separated numeric rows, mostly well-formed, with broken tokens mixed in."""
    ncols = draw(st.integers(0, max_cols + 1))
    good = draw(st.booleans())
    rows = []
    for _ in range(draw(st.integers(0, 12))):
        if good and draw(st.integers(0, 4)):
            frame = draw(st.integers(1, 60))
            cells = [str(frame), str(draw(st.integers(-1, 30)))] + [
                f"{draw(st.floats(-50, 2000)):.2f}" for _ in range(4)] + [f"{draw(st.floats(-3, 3)):.3f}"]
            cells += ["-1"] * max(0, ncols - len(cells))
        else:
            cells = [draw(NUMBER_TOKENS) for _ in range(draw(st.integers(0, max_cols + 1)))]
        rows.append(draw(SEPARATORS).join(cells) if not good else ",".join(cells))
    text = draw(NEWLINES).join(rows)
    if draw(st.booleans()):
        text += "\n"
    if draw(st.integers(0, 9)) == 0:
        text = "\ufeff" + text
    return text


RAW_BYTES = st.binary(max_size=300)


# --------------------------------------------------------------------------- det / gt / result rows


@FUZZ
@given(text=st.one_of(row_files(), st.text(max_size=200)), with_seq=st.booleans())
def test_fuzz_det_rows(workdir, text, with_seq):
    from mifkit.io.mot import MAX_ABS_SCORE, MAX_COORDINATE, read_detections

    table = parses_or_user_error(read_detections, write(workdir / "det.txt", text), SEQ if with_seq else None)
    if table is not None:
        assert np.isfinite(table.boxes).all() and np.isfinite(table.scores).all()
        assert np.abs(table.boxes).max() <= 2 * MAX_COORDINATE and np.abs(table.scores).max() <= MAX_ABS_SCORE
        assert (np.diff(table.frames) >= 0).all() and table.frames.min() >= 1


@FUZZ
@given(data=RAW_BYTES)
def test_fuzz_det_bytes(workdir, data):
    from mifkit.io.mot import read_detections

    parses_or_user_error(read_detections, write(workdir / "det_bytes.txt", data))


@FUZZ
@given(text=st.one_of(row_files(min_cols=6, max_cols=9), RAW_BYTES))
def test_fuzz_gt_rows(workdir, text):
    from mifkit.io.mot import read_gt

    rows = parses_or_user_error(read_gt, write(workdir / "gt.txt", text))
    if rows is not None:
        assert rows.shape[1] == 9


@FUZZ
@given(text=st.one_of(row_files(min_cols=7, max_cols=10), RAW_BYTES))
def test_fuzz_result_rows(workdir, text):
    from mifkit.evaluation import _normalised_results, _Sequence

    seq = _Sequence("fuzz", workdir, 60, "MOT17")
    out = parses_or_user_error(_normalised_results, write(workdir / "result.txt", text), seq)
    if out is not None:  # what eval hands TrackEval: finite, bounded, ten columns
        for line in out.splitlines():
            values = [float(v) for v in line.split(",")]
            assert len(values) == 10 and all(np.isfinite(values)) and 0 <= values[1] <= 10_000_000


# --------------------------------------------------------------------------- seqinfo.ini

SEQINFO_KEYS = st.sampled_from(["name", "imDir", "frameRate", "seqLength", "imWidth", "imHeight", "imExt",
                                "NAME", "seqlength", "other", ""])
SEQINFO_VALUES = st.one_of(NUMBER_TOKENS, st.text(max_size=30),
                           st.sampled_from(["../../x", "/abs", "a/b", "img1", ".jpg", "jpg", "..", "%(x)s",
                                            "x" * 300, "600.7", "1e10"]))


@st.composite
def seqinfo_files(draw):
    lines = [draw(st.sampled_from(["[Sequence]", "[sequence]", "[Other]", "", "[Sequence"]))]
    base = {"name": "s", "frameRate": "30", "seqLength": "50", "imWidth": "640", "imHeight": "480"}
    for key, value in base.items():
        if draw(st.integers(0, 5)):
            lines.append(f"{key}={value}")
    for _ in range(draw(st.integers(0, 6))):
        lines.append(f"{draw(SEQINFO_KEYS)}{draw(st.sampled_from(['=', ': ', ' = ', '']))}{draw(SEQINFO_VALUES)}")
    text = "\n".join(lines)
    return ("\ufeff" + text) if draw(st.integers(0, 9)) == 0 else text


@FUZZ
@given(text=st.one_of(seqinfo_files(), RAW_BYTES))
def test_fuzz_seqinfo(workdir, text):
    from mifkit.io.mot import MAX_SEQ_LENGTH, read_seqinfo
    from mifkit.io.paths import name_problem

    seq_dir = workdir / "seq"
    write(seq_dir / "seqinfo.ini", text)
    info = parses_or_user_error(read_seqinfo, seq_dir)
    if info is not None:
        assert name_problem(info.name) is None
        assert 1 <= info.length <= MAX_SEQ_LENGTH and info.width >= 1 and info.height >= 1


# --------------------------------------------------------------------------- pipeline YAML, extends, --set

STAGE_NAMES = st.sampled_from(["kalman", "iou", "none", "ego", "mif", "integral", "default", "kalmann", ""])
PARAM_KEYS = st.sampled_from(["alpha", "dt", "min_iou", "max_age", "history", "min_hits", "use", "params", "x"])
SCALARS = st.one_of(st.none(), st.booleans(), st.integers(-10**12, 10**12), st.floats(allow_nan=True),
                    st.text(max_size=12), STAGE_NAMES)
KEYS = st.one_of(st.sampled_from(["name", "description", "extends", "detections", "camera", "motion",
                                  "blocking", "reid", "appearance", "association", "lifecycle", "use",
                                  "params", "min_score", "nms_iou"]), PARAM_KEYS, st.text(max_size=8))
TREES = st.recursive(SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                      st.dictionaries(KEYS, inner, max_size=5)),
                     max_leaves=25)
EXTENDS = st.sampled_from(["base.yaml", "missing.yaml", "p.yaml", "../p.yaml", "/etc/passwd", "base", "",
                           "sub/", "x" * 2000 + ".yaml", "\x00.yaml"])
YAML_SNIPPETS = st.sampled_from(["&a [1, 2]", "*a", "!!python/object:os.system x", "!!binary xx", "? [a]: b",
                                 "{", "]", "- - -", "%YAML 1.1\n---", "--- !!set {a}", "<<: *a", "\t",
                                 "\x07", "\ufeff", "2001-13-45", "!!float x", "!!int 0x", "&a {b: *a}"])


@st.composite
def pipeline_texts(draw):
    tree = draw(st.dictionaries(KEYS, TREES, max_size=6))
    if draw(st.booleans()):
        tree["motion"] = {"use": draw(STAGE_NAMES), "params": draw(st.dictionaries(PARAM_KEYS, SCALARS, max_size=3))}
        tree["association"] = {"use": draw(STAGE_NAMES)}
    if draw(st.booleans()):
        tree["extends"] = draw(EXTENDS)
    text = yaml.safe_dump(tree, allow_unicode=True)
    if draw(st.booleans()):  # break it somewhere
        pos = draw(st.integers(0, len(text)))
        text = text[:pos] + draw(st.one_of(YAML_SNIPPETS, st.text(max_size=6))) + text[pos:]
    return text


@FUZZ
@example(text="? '\n\n  '\n: null\n")  # found: a newline in a key made a two-line message
@given(text=st.one_of(pipeline_texts(), st.text(max_size=120)))
def test_fuzz_pipeline_yaml(workdir, registry, text):
    from mifkit.config import resolve_pipeline

    folder = workdir / "pipe"
    write(folder / "base.yaml", "motion: {use: kalman}\nassociation: {use: iou}\n")
    (folder / "sub").mkdir(exist_ok=True)
    pipeline = parses_or_user_error(resolve_pipeline, write(folder / "p.yaml", text), registry)
    if pipeline is not None:
        assert set(pipeline.stages) >= {"motion", "association", "lifecycle"}
        yaml.safe_load(pipeline.to_yaml())  # the resolved form round-trips


@FUZZ
@given(key=st.one_of(st.sampled_from(["motion.params.alpha", "lifecycle.params.max_age", "motion.use",
                                      "appearance.params.history", "detections.min_score", "motion",
                                      "a..b", ".x", "motion.params", "name"]), st.text(max_size=20)),
       value=st.one_of(YAML_SNIPPETS, st.text(max_size=30), SCALARS.map(lambda v: yaml.safe_dump(v).strip()
                                                                           .removesuffix("..."))),
       sep=st.sampled_from(["=", "==", ":", ""]))
def test_fuzz_set_overrides(registry, key, value, sep):
    from mifkit.config import resolve_pipeline

    parses_or_user_error(resolve_pipeline, KALMAN, registry, [f"{key}{sep}{value}"])


# --------------------------------------------------------------------------- camera-motion files


@st.composite
def camera_motion_texts(draw):
    lines = []
    for i in range(draw(st.integers(0, 8))):
        if draw(st.integers(0, 3)):
            cells = [str(i)] + [f"{draw(st.floats(-2, 2)):.6f}" for _ in range(6)]
        else:
            cells = [draw(NUMBER_TOKENS) for _ in range(draw(st.integers(0, 9)))]
        lines.append(draw(st.sampled_from(["\t", " ", "  ", ","])).join(cells) + draw(st.sampled_from(["\t", ""])))
    return "\n".join(lines)


@FUZZ
@given(text=st.one_of(camera_motion_texts(), RAW_BYTES), n_frames=st.one_of(st.none(), st.integers(0, 10)),
       first_frame=st.integers(1, 5), source=st.one_of(st.text(max_size=40), st.sampled_from(
           ['{"use": "ecc"}', "[1]", "{", "null", '"x"', "\xff"])))
def test_fuzz_camera_motion(workdir, text, n_frames, first_frame, source):
    from mifkit.camera.files import read_camera_motion, read_camera_source

    path = write(workdir / "GMC-x.txt", text)
    warps = parses_or_user_error(read_camera_motion, path, n_frames=n_frames, first_frame=first_frame)
    if warps is not None:
        assert warps.ndim == 3 and warps.shape[1:] == (2, 3) and np.isfinite(warps).all()
        if n_frames:
            assert len(warps) == n_frames
    write(workdir / "GMC-x.source.json", source)
    record = read_camera_source(path)  # never raises: an unreadable record reads as {}
    assert record is None or isinstance(record, dict)


# --------------------------------------------------------------------------- detection formats (MOT, CSV, JSONL)

CSV_COLUMNS = st.sampled_from(["frame", "x1", "y1", "x2", "y2", "score", "class", "FRAME", "x", "", "frame "])
JSON_VALUES = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(-5, 100), st.floats(allow_nan=False),
                                     st.text(max_size=6)),
                           lambda inner: st.one_of(st.lists(inner, max_size=5),
                                                   st.dictionaries(st.sampled_from(
                                                       ["frame", "box", "boxes", "score", "scores", "class",
                                                        "classes", "x"]), inner, max_size=5)),
                           max_leaves=20)


@st.composite
def csv_texts(draw):
    header = draw(st.lists(CSV_COLUMNS, min_size=0, max_size=8))
    if draw(st.booleans()):
        header = ["frame", "x1", "y1", "x2", "y2", "score"] + header[:2]
    lines = [",".join(header)]
    for _ in range(draw(st.integers(0, 8))):
        lines.append(",".join(draw(NUMBER_TOKENS) if draw(st.integers(0, 3)) == 0 else
                              str(draw(st.integers(0, 50))) for _ in range(draw(st.integers(0, len(header) + 1)))))
    return "\n".join(lines)


@st.composite
def jsonl_texts(draw):
    lines = []
    for _ in range(draw(st.integers(0, 6))):
        if draw(st.booleans()):
            obj = {"frame": draw(st.integers(-1, 20)),
                   "box": [draw(st.floats(-10, 100)) for _ in range(draw(st.integers(3, 5)))],
                   "score": draw(st.floats(allow_nan=True, allow_infinity=True))}
            lines.append(json.dumps(obj))
        else:
            lines.append(json.dumps(draw(JSON_VALUES)) if draw(st.integers(0, 4)) else draw(st.text(max_size=15)))
    return "\n".join(lines)


@FUZZ
@example(content=b",", suffix=".txt", fmt="auto")  # found by the long profile: no header, UnboundLocalError
@example(content="[" * 100_000, suffix=".jsonl", fmt="auto")  # found: RecursionError in json.loads
@example(content="\ufeff1,0,0.00,0.00,0.00,0.00,0.000\n", suffix=".txt", fmt="mot")  # found: a BOM, ValueError
@given(content=st.one_of(row_files(), csv_texts(), jsonl_texts(), RAW_BYTES),
       suffix=st.sampled_from([".txt", ".csv", ".jsonl", ".json", ".dat"]),
       fmt=st.sampled_from(["auto", "mot", "csv", "jsonl", "xml"]))
def test_fuzz_detection_formats(workdir, content, suffix, fmt):
    detections = pytest.importorskip("mifkit.io.detections")
    path = write(workdir / f"dets{suffix}", content)
    table = parses_or_user_error(detections.read_detection_file, path, format=fmt)
    if table is not None:
        assert np.isfinite(table.boxes).all() and np.isfinite(table.scores).all()
        assert len(table.lines) == len(table.frames) and (np.diff(table.frames) >= 0).all()


# --------------------------------------------------------------------------- names


@FUZZ
@given(name=st.text(alphabet=string.printable + "\x00é/\\.", max_size=40))
def test_fuzz_result_names(workdir, name):
    from mifkit.io.paths import safe_output_path

    target = parses_or_user_error(safe_output_path, workdir, name, ".txt")
    assume(target is not None)
    assert os.path.dirname(os.path.realpath(target)) == os.path.realpath(workdir)
