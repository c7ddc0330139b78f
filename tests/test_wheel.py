"""The wheel built from this checkout, installed into a throwaway venv and used from outside the repo.

A user who runs `pip install mifkit-0.1.0-py3-none-any.whl` has no checkout: pipelines must come by
name from package data, the ReID weights from the package, and the built-in stages from the wheel's
entry points. The wheel is built from a copy of the sources (so no build/ or *.egg-info lands in the
repository) and installed with --no-deps into a venv that borrows this venv's dependencies (torch is
not reinstalled, nothing is downloaded). Every command runs with its working folder in tmp_path.
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from helpers import MINI_SEQ, ROOT
from helpers import make_tud_clip
from install_helpers import make_venv
from install_helpers import run_in as _run_in
from mifkit.cli import main
from mifkit.evaluation import evaluate

SOURCES = ("pyproject.toml", "README.md", "mifkit", "plugins", "pipelines")
BUILD_JUNK = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "build", "dist")
# one worker builds and installs the wheel (`installed`) once, not each worker that runs a test of it
pytestmark = pytest.mark.xdist_group("wheel")


def run_in(cmd, cwd, **extra_env: str):
    """`install_helpers.run_in` with PYTHONPATH emptied (Python ignores an empty one): what runs
    must come from the installed wheel, never from a source folder on the caller's path."""
    return _run_in(cmd, cwd, PYTHONPATH="", **extra_env)


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(wheel, python, site-packages, bin folder, working folder) of the installed wheel."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, symlinks=True, ignore=BUILD_JUNK)
        else:
            shutil.copy2(ROOT / name, src / name)
    built = run_in([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
                    "-q", "-w", tmp / "dist", src], tmp)
    assert built.returncode == 0, built.stdout + built.stderr
    assert "deprecated" not in built.stderr, built.stderr  # e.g. the license table setuptools warns about
    (wheel,) = (tmp / "dist").glob("mifkit-*.whl")
    python, site = make_venv(tmp / "venv")
    work = tmp / "work"
    work.mkdir()
    inst = run_in([python, "-m", "pip", "install", "--no-deps", "--no-index", "-q", wheel], work)
    assert inst.returncode == 0, inst.stdout + inst.stderr
    return wheel, python, site, python.parent, work


def test_wheel_ships_pipelines_weights_typing_markers_and_entry_points(installed):
    wheel = installed[0]
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        for yaml_file in sorted((ROOT / "pipelines").rglob("*.yaml")):
            rel = yaml_file.relative_to(ROOT / "pipelines").as_posix()
            assert z.read(f"mifkit/pipelines/{rel}") == yaml_file.read_bytes(), rel
        for weights in sorted((ROOT / "mifkit" / "weights").iterdir()):
            assert z.getinfo(f"mifkit/weights/{weights.name}").file_size == weights.stat().st_size
        assert {"mifkit/py.typed", "mifkit_plugins/py.typed"} <= names
        dist_info = next(n.split("/")[0] for n in names if n.endswith(".dist-info/METADATA"))
        entry_points = z.read(f"{dist_info}/entry_points.txt").decode()
        metadata = z.read(f"{dist_info}/METADATA").decode()
    assert "License-Expression: MIT" in metadata
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["entry-points"]["mifkit"]
    assert declared and all(f"{name} = {value}" in entry_points for name, value in declared.items())
    assert not any(n.startswith(("tests/", "pipelines/", "examples/")) for n in names)


def test_mifkit_is_imported_from_the_installed_wheel_not_the_repo(installed):
    _, python, site, _, work = installed
    probe = run_in([python, "-c",
                    "import json, importlib.metadata as md, mifkit, mifkit_plugins\n"
                    "from mifkit.plugins import build_registry\n"
                    "from mifkit.pipeline_files import SHIPPED_DIR\n"
                    "from mifkit.reid.osnet import packaged_weights_path\n"
                    "from mifkit.reid.checkpoint import packaged_mifnet_path\n"
                    "import sys\n"
                    "stage = build_registry().get('motion', 'mi').cls\n"
                    "print(json.dumps({'mifkit': mifkit.__file__, 'plugins': mifkit_plugins.__file__,\n"
                    "  'stage': sys.modules[stage.__module__].__file__, 'pipelines': str(SHIPPED_DIR),\n"
                    "  'osnet': str(packaged_weights_path()), 'mifnet': str(packaged_mifnet_path()),\n"
                    "  'dist': str(md.distribution('mifkit').locate_file('mifkit/__init__.py'))}))"], work)
    assert probe.returncode == 0, probe.stderr
    where = {k: Path(v).resolve() for k, v in json.loads(probe.stdout).items()}
    for key, path in where.items():
        assert path.is_relative_to(site.resolve()), (key, path)
        assert not path.is_relative_to(ROOT), (key, path)
    assert where["dist"] == where["mifkit"]


def test_installed_cli_runs_shipped_pipelines_by_name_and_evaluates(installed, tmp_path):
    _, python, site, bin_dir, work = installed
    mifkit = bin_dir / "mifkit"  # the console script the wheel installed
    assert not (work / "pipelines").exists() and not (work / "mift.yaml").exists()

    shown = run_in([mifkit, "show", "mift"], work)
    assert shown.returncode == 0, shown.stderr
    assert shown.stdout.startswith("# resolved from mift\n")
    assert "# reid: osnet from builtin_reid (mifkit 0.1.0)" in shown.stdout
    assert "\nname: mift\n" in shown.stdout

    data = tmp_path / "data"
    shutil.copytree(MINI_SEQ, data / MINI_SEQ.name)
    ran = run_in([mifkit, "run", "kalman", "--data", data, "--out", tmp_path / "out", "--quiet"], work)
    assert ran.returncode == 0, ran.stderr
    assert ran.stdout.startswith("kalman: 1 sequence(s)")
    result = tmp_path / "out" / f"{MINI_SEQ.name}.txt"
    # the same pipeline from the repository, in this process, writes the same bytes
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["run", str(ROOT / "pipelines" / "kalman.yaml"), "--data", str(data),
                     "--out", str(tmp_path / "repo_out"), "--quiet"]) == 0
    assert result.read_bytes() == (tmp_path / "repo_out" / result.name).read_bytes()
    assert len(np.loadtxt(result, delimiter=",", ndmin=2)) > 100

    scored = run_in([mifkit, "eval", tmp_path / "out", "--gt", data, "--json", tmp_path / "scores.json"], work)
    assert scored.returncode == 0, scored.stderr
    assert MINI_SEQ.name in scored.stdout and "COMBINED" in scored.stdout
    figures = json.loads((tmp_path / "scores.json").read_text())
    expected = evaluate(tmp_path / "repo_out", data)[MINI_SEQ.name]
    assert figures[MINI_SEQ.name]["HOTA"] == pytest.approx(float(expected["HOTA"]), abs=1e-6)  # the JSON rounds to 6 decimals
    assert 0 < figures[MINI_SEQ.name]["HOTA"] < 100

    unknown = run_in([mifkit, "run", "mfit", "--data", data, "--out", tmp_path / "never", "--quiet"], work)
    assert unknown.returncode == 2
    err = unknown.stderr.strip().splitlines()
    assert len(err) == 1 and "shipped: " in err[0] and "did you mean 'mift'?" in err[0], unknown.stderr
    assert not (tmp_path / "never").exists()


def test_installed_cli_tracks_a_video_with_the_packaged_hog_detector(installed, tmp_path):
    _, python, site, bin_dir, work = installed
    import cv2

    frames = sorted((ROOT / "examples" / "data" / "TUD-Campus" / "img1").glob("*.jpg"))[:6]
    video = tmp_path / "clip.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 25, (640, 480))
    for f in frames:
        writer.write(cv2.imread(str(f)))
    writer.release()
    ran = run_in([bin_dir / "mifkit", "track", video, "--detector", "hog", "--detector-set", "scale=1.3",
                  "--pipeline", "kalman", "--set", "lifecycle.params.min_length=1", "--out", tmp_path / "out",
                  "--quiet"], work)
    assert ran.returncode == 0, ran.stderr
    assert ran.stdout.startswith("kalman: clip, 6 frame(s)")
    assert (tmp_path / "out" / "clip.txt").is_file() and (tmp_path / "out" / "clip.jsonl").is_file()
    assert len((tmp_path / "out" / "clip.jsonl").read_text().splitlines()) == 6


def test_installed_mift_loads_the_packaged_reid_weights_and_ablation_rows_resolve(installed, tmp_path):
    _, python, site, bin_dir, work = installed
    clip = make_tud_clip(tmp_path / "tud", n_frames=20)
    ran = run_in([bin_dir / "mifkit", "run", "mift", "--data", clip.parent, "--out", tmp_path / "out",
                  "--quiet"], work, OMP_NUM_THREADS="1")
    assert ran.returncode == 0, ran.stderr
    crops = next(line for line in ran.stdout.splitlines() if line.startswith("reid.crops:"))
    assert float(crops.split(":")[1]) > 0  # the ReID model ran on the clip
    rows = np.loadtxt(tmp_path / "out" / "TUD-Campus.txt", delimiter=",", ndmin=2)
    assert len(rows) > 0 and rows[:, 0].max() <= 20

    # the ablation tables ship too, and their relative rows resolve inside the installed package
    rows_probe = run_in([python, "-c",
                         "from mifkit.ablate import load_ablation\n"
                         "from mifkit.config import resolve_pipeline\n"
                         "from mifkit.pipeline_files import SHIPPED_DIR\n"
                         "from mifkit.plugins import build_registry\n"
                         "registry = build_registry()\n"
                         "for table in sorted((SHIPPED_DIR / 'ablations').glob('*.yaml')):\n"
                         "    for row in load_ablation(table).rows:\n"
                         "        p = resolve_pipeline(row.pipeline, registry, row.overrides)\n"
                         "        print(table.stem, row.label, p.name, row.pipeline.resolve())"], work)
    assert rows_probe.returncode == 0, rows_probe.stderr
    lines = rows_probe.stdout.splitlines()
    assert {line.split()[0] for line in lines} == {p.stem for p in (ROOT / "pipelines" / "ablations").glob("*.yaml")}
    assert all(Path(line.split()[-1]).is_relative_to(site.resolve()) for line in lines)
