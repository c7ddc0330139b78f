"""`mifkit ablate` on a tiny fixture: two 30-frame MOT17 sequences (no images) and their GMC files."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from mifkit.ablate import format_markdown, load_ablation, run_ablation, write_tables
from mifkit.cli import main
from mifkit.errors import MifkitError

FIXTURE = Path(__file__).parent / "data" / "motion"
DATA = FIXTURE / "seqs"
GMC = FIXTURE / "gmc"
REPO_PIPELINES = Path(__file__).resolve().parents[1] / "pipelines"

BASE = """\
name: base
detections: {min_score: 0.5}
motion: {use: kalman}
association: {use: mif}
lifecycle: {use: default, params: {min_hits: 2, min_length: 3}}
"""


def write_setup(tmp: Path) -> Path:
    (tmp / "base.yaml").write_text(BASE)
    (tmp / "kecc.yaml").write_text("extends: base.yaml\nname: kecc\nmotion: {use: kalman_ecc}\n")
    (tmp / "ego.yaml").write_text("extends: base.yaml\nname: ego\nmotion: {use: ego}\n")
    (tmp / "mi_nocam.yaml").write_text("extends: base.yaml\nname: mi\nmotion: {use: mi}\n")
    ab = tmp / "ab.yaml"
    ab.write_text("name: tiny\nrows:\n"
                  "  - {label: Kalman, pipeline: base.yaml}\n"
                  "  - {label: Kalman+ECC, pipeline: kecc.yaml}\n"
                  "  - {label: Ego, pipeline: ego.yaml}\n"
                  "  - {label: Kalman a=1, pipeline: base.yaml, set: ['motion.params.alpha=1.0']}\n")
    return ab


def test_ablate_writes_markdown_and_csv(tmp_path):
    ab = write_setup(tmp_path)
    out = tmp_path / "out"
    results = run_ablation(load_ablation(ab), DATA, out, camera_motion=GMC)
    md, cs = write_tables(results, out, "tiny")
    assert [r.label for r in results] == ["Kalman", "Kalman+ECC", "Ego", "Kalman a=1"]
    for r in (results[0], results[1], results[3]):
        assert set(r.figures) == {"MOTA", "IDF1", "IDSW", "HOTA", "fps"}
        assert 0.0 < r.figures["HOTA"] <= 100.0 and r.figures["fps"] > 0
        assert r.note == ""
    assert results[2].figures == {} and "needs images" in results[2].note
    # the overridden row really ran with other parameters: its tracks differ
    assert (out / "kalman" / "MOT17-10-FRCNN.txt").read_text() != (out / "kalman_a_1" / "MOT17-10-FRCNN.txt").read_text()
    rows = list(csv.reader(cs.open()))
    assert rows[0] == ["Method", "MOTA", "IDF1", "ID Sw.", "HOTA", "frames/s", "note"]
    assert rows[1][0] == "Kalman" and float(rows[1][4]) == pytest.approx(results[0].figures["HOTA"], abs=0.01)
    assert rows[3][1] == "" and "needs images" in rows[3][6]
    text = md.read_text()
    assert text == format_markdown(results)
    assert text.splitlines()[0].startswith("| Method") and "| Kalman+ECC" in text


def test_row_without_camera_motion_assumes_a_static_camera(tmp_path):
    """No camera stage and no --camera-motion: MI runs with identity warps (Ic = 0), exactly as with
    camera-motion files that hold the identity."""
    ab = write_setup(tmp_path)
    ab.write_text("rows:\n  - {label: MI, pipeline: mi_nocam.yaml}\n  - {label: Kalman, pipeline: base.yaml}\n")
    results = run_ablation(load_ablation(ab), DATA, tmp_path / "out")  # no --camera-motion
    assert results[0].note == "" and results[0].figures["HOTA"] > 0 and results[1].figures["HOTA"] > 0
    still = tmp_path / "still"
    still.mkdir()
    for seq in sorted(DATA.iterdir()):
        n = int(next(line for line in (seq / "seqinfo.ini").read_text().splitlines()
                     if line.startswith("seqLength=")).split("=")[1])
        (still / f"GMC-{seq.name}.txt").write_text("".join(f"{i}\t1\t0\t0\t0\t1\t0\n" for i in range(n)))
    explicit = run_ablation(load_ablation(ab), DATA, tmp_path / "explicit", camera_motion=still)
    accuracy = ("HOTA", "MOTA", "IDF1", "IDSW")
    assert [explicit[0].figures[k] for k in accuracy] == [results[0].figures[k] for k in accuracy]
    for seq in sorted(DATA.iterdir()):
        name = f"{seq.name}.txt"
        assert (tmp_path / "out" / "mi" / name).read_bytes() == (tmp_path / "explicit" / "mi" / name).read_bytes()


def test_cli_ablate(tmp_path, capsys):
    ab = write_setup(tmp_path)
    ab.write_text("name: cli\nrows:\n  - {label: Kalman, pipeline: base.yaml}\n")
    rc = main(["ablate", str(ab), "--data", str(DATA), "--camera-motion", str(GMC), "--out", str(tmp_path / "o"),
               "--quiet"])
    assert rc == 0
    assert (tmp_path / "o" / "cli.md").is_file() and (tmp_path / "o" / "cli.csv").is_file()
    assert "| Kalman" in capsys.readouterr().out


@pytest.mark.parametrize("text, line, words", [
    ("rows:\n  - {label: A, pipeline: base.yaml}\n  - {label: B, pipelin: base.yaml}\n", 3, "unknown key"),
    ("rows:\n  - {label: A, pipeline: missing.yaml}\n", 2, "not found"),
    ("rows:\n  - {label: A, pipeline: base.yaml}\n  - {label: A, pipeline: base.yaml}\n", 3, "duplicate label"),
    ("rows:\n  - {label: A b, pipeline: base.yaml}\n  - {label: a-b, pipeline: base.yaml}\n", 3, "result folder"),
    ("name: t\nrowz: []\n", 2, "unknown top-level key"),
    ("rows: []\n", 1, "non-empty list"),
    ("rows:\n  - {label: A, pipeline: base.yaml, set: [alpha]}\n", 2, "dotted.key=value"),
])
def test_validation_errors_point_at_file_and_line(tmp_path, text, line, words):
    write_setup(tmp_path)
    ab = tmp_path / "bad.yaml"
    ab.write_text(text)
    with pytest.raises(MifkitError) as err:
        load_ablation(ab)
    assert err.value.line == line and words in str(err.value)
    assert str(ab) in str(err.value)


def test_bad_row_pipeline_is_reported_before_running(tmp_path):
    write_setup(tmp_path)
    (tmp_path / "typo.yaml").write_text("extends: base.yaml\nmotion: {use: kalman, params: {alhpa: 1.0}}\n")
    ab = tmp_path / "ab.yaml"
    ab.write_text("rows:\n  - {label: A, pipeline: base.yaml}\n  - {label: T, pipeline: typo.yaml}\n")
    with pytest.raises(MifkitError) as err:
        run_ablation(load_ablation(ab), DATA, tmp_path / "out", camera_motion=GMC)
    assert "alhpa" in str(err.value) and "row 'T'" in str(err.value)
    assert not (tmp_path / "out" / "a").exists()  # nothing ran


def test_repository_table1_file_is_valid():
    ab = load_ablation(REPO_PIPELINES / "ablations" / "table1.yaml")
    assert [r.label for r in ab.rows] == ["Ego", "ECC", "Kalman", "Kalman+ECC", "MI"]
