"""The example third-party plugin (examples/mifkit-example-plugin): its stages, and a real install.

The install test builds the example distribution with pip into a fresh virtual environment under
tmp_path (the developer's venv is never modified) and drives the `mifkit` CLI of that environment
in subprocesses, exactly as a user who ran `pip install mifkit-example-plugin` would.
"""

from __future__ import annotations

import importlib.metadata as md
import shutil
import types
from pathlib import Path

import numpy as np
import pytest

from helpers import MINI_SEQ, ROOT
from install_helpers import make_venv, run_in
from mifkit.config import resolve_pipeline
from mifkit.errors import MifkitError
from mifkit.plugins import build_registry
from mifkit.stages import AssociationInput, Candidates, Detections, TrackView

EXAMPLE = ROOT / "examples" / "mifkit-example-plugin"
PIPELINE = EXAMPLE / "pipelines" / "kalman_radius.yaml"
PROVIDER = "example (mifkit-example-plugin 0.1.0)"


@pytest.fixture
def example(monkeypatch):
    """The example package imported from its source folder (not installed)."""
    monkeypatch.syspath_prepend(str(EXAMPLE))
    import mifkit_example_plugin.association as association
    import mifkit_example_plugin.blocking as blocking
    import mifkit_example_plugin.stages as stages

    return types.SimpleNamespace(association=association, blocking=blocking, stages=stages)


def random_boxes(rng, n):
    xy = rng.uniform(0, 800, size=(n, 2))
    wh = np.column_stack([rng.uniform(5, 80, n), rng.uniform(10, 250, n)])
    return np.column_stack([xy, xy + wh])


# --------------------------------------------------------------------------- radius blocking


def brute_force_radius(tracks, dets, k, min_radius):
    pairs = []
    for t, tb in enumerate(tracks):
        r = max(k * (tb[3] - tb[1]), min_radius)
        for d, db in enumerate(dets):
            dx = (tb[0] + tb[2]) / 2 - (db[0] + db[2]) / 2
            dy = (tb[1] + tb[3]) / 2 - (db[1] + db[3]) / 2
            if r > 0 and dx * dx + dy * dy < r * r:
                pairs.append((t, d))
    return pairs


@pytest.mark.parametrize("seed", range(6))
def test_radius_candidates_match_brute_force_and_are_sorted(example, seed):
    rng = np.random.default_rng(seed)
    tracks, dets = random_boxes(rng, rng.integers(1, 25)), random_boxes(rng, rng.integers(1, 30))
    k, min_radius = [(0.5, 0.0), (1.0, 0.0), (2.0, 0.0), (0.2, 60.0), (1.0, 30.0), (3.0, 0.0)][seed]
    c = example.blocking.radius_candidates(tracks, dets, k, min_radius)
    got = list(zip(c.track_idx.tolist(), c.det_idx.tolist()))
    assert got == brute_force_radius(tracks, dets, k, min_radius)  # same pairs, in (track, det) order
    assert got == sorted(got)
    assert c.n_tracks == len(tracks) and c.n_dets == len(dets)
    assert c.track_idx.dtype == np.intp and c.det_idx.dtype == np.intp
    assert 0 < len(c) < len(tracks) * len(dets) or seed == 5  # the gate actually removes pairs


def test_radius_boundary_empty_inputs_and_degenerate_boxes(example):
    rc = example.blocking.radius_candidates
    track = np.array([[0.0, 0.0, 10.0, 100.0]])  # centre (5, 50), height 100
    dets = np.array([[0.0, 99.0, 10.0, 101.0],  # centre (5, 100): distance 50
                     [0.0, 149.0, 10.0, 151.0],  # distance 100: not below k*h = 100
                     [0.0, 148.0, 10.0, 150.0]])  # distance 99
    c = rc(track, dets, 1.0)
    assert c.det_idx.tolist() == [0, 2]
    assert len(rc(np.zeros((0, 4)), dets, 1.0)) == 0 and rc(np.zeros((0, 4)), dets, 1.0).n_dets == 3
    assert len(rc(track, np.zeros((0, 4)), 1.0)) == 0
    flat = np.array([[0.0, 50.0, 10.0, 50.0]])  # zero height: no radius unless min_radius is set
    assert len(rc(flat, dets, 1.0)) == 0
    assert rc(flat, dets, 1.0, min_radius=100.0).det_idx.tolist() == [0, 2]


# --------------------------------------------------------------------------- greedy association


def greedy_reference(t, d, s):
    """The textbook sequential greedy: walk pairs best first, take a pair if both ends are free."""
    order = sorted(range(len(t)), key=lambda i: (-s[i], t[i], d[i]))
    used_t, used_d, out = set(), set(), []
    for i in order:
        if t[i] not in used_t and d[i] not in used_d:
            used_t.add(t[i])
            used_d.add(d[i])
            out.append((t[i], d[i]))
    return sorted(out)


@pytest.mark.parametrize("seed", range(40))
def test_vectorised_greedy_equals_sequential_greedy(example, seed):
    rng = np.random.default_rng(100 + seed)
    n_t, n_d = rng.integers(1, 15), rng.integers(1, 15)
    pairs = rng.random((n_t, n_d)) < rng.uniform(0.2, 1.0)
    t, d = np.nonzero(pairs)
    # coarse scores make ties frequent: the tie order (lower track, then lower detection) must agree
    s = np.round(rng.random(len(t)), 1)
    rows, cols = example.association.greedy_match(t, d, s)
    assert list(zip(rows.tolist(), cols.tolist())) == greedy_reference(t.tolist(), d.tolist(), s.tolist())
    assert len(set(rows.tolist())) == len(rows) and len(set(cols.tolist())) == len(cols)


def test_greedy_takes_the_best_overlap_first_not_the_optimal_sum(example):
    # track 0 overlaps detection 0 best; the optimal assignment would swap to maximise the sum
    t, d, s = np.array([0, 0, 1, 1]), np.array([0, 1, 0, 1]), np.array([0.9, 0.8, 0.8, 0.1])
    rows, cols = example.association.greedy_match(t, d, s)
    assert rows.tolist() == [0, 1] and cols.tolist() == [0, 1]
    empty = example.association.greedy_match(np.zeros(0, int), np.zeros(0, int), np.zeros(0))
    assert empty[0].shape == (0,) and empty[0].dtype == np.intp


def association_problem(track_boxes, det_boxes, motion_distance=None):
    n_t, n_d = len(track_boxes), len(det_boxes)
    c = Candidates.dense(n_t, n_d)
    ones = np.ones(n_t, dtype=np.int64)
    view = TrackView(np.arange(1, n_t + 1), ones, ones, ones, ones)
    return AssociationInput(frame=2, tracks=view, track_boxes=np.asarray(track_boxes, float),
                            detections=Detections(np.asarray(det_boxes, float), np.ones(n_d)),
                            candidates=c, motion_distance=motion_distance, motion_dof=4,
                            appearance_distance=None)


def test_greedy_stage_min_iou_and_motion_gate(example):
    from mifkit.stages import SequenceInfo

    seq = SequenceInfo("s", 30.0, 10, 1920, 1080)
    Stage, Params = example.association.GreedyAssociation, example.association.GreedyParams
    tracks = [[0, 0, 10, 10], [100, 100, 110, 110]]
    dets = [[100, 101, 110, 111], [0, 1, 10, 11], [300, 300, 310, 310]]  # IoU 0.82 with its track
    m = Stage(Params(), seq).associate(association_problem(tracks, dets))
    assert m.track_idx.tolist() == [0, 1] and m.det_idx.tolist() == [1, 0]
    assert len(Stage(Params(min_iou=0.9), seq).associate(association_problem(tracks, dets)).track_idx) == 0
    # pairs in Candidates.dense order: (0,0) (0,1) (0,2) (1,0) (1,1) (1,2); track 0 - det 1 is far in motion
    md = np.array([50.0, 20.0, 50.0, 1.0, 50.0, 50.0])
    gated = Stage(Params(motion_gate=0.95), seq).associate(association_problem(tracks, dets, md))
    assert gated.track_idx.tolist() == [1] and gated.det_idx.tolist() == [0]  # chi2(4) 95% = 9.49
    ungated = Stage(Params(), seq).associate(association_problem(tracks, dets, md))
    assert ungated.track_idx.tolist() == [0, 1]
    # the runner calls the association even when blocking left no candidate pair at all
    problem = association_problem(tracks, dets, np.zeros(0))
    problem.candidates = Candidates(np.zeros(0, np.intp), np.zeros(0, np.intp), len(tracks), len(dets))
    none = Stage(Params(motion_gate=0.95), seq).associate(problem)
    assert none.track_idx.shape == (0,) and none.det_idx.shape == (0,)


# --------------------------------------------------------------------------- registration, pipeline


def test_plugin_registers_its_stages_with_declared_params(example, monkeypatch):
    from mifkit.params import describe

    monkeypatch.setenv("MIFKIT_PLUGINS", "mifkit")  # built-ins only from entry points (even if installed)
    registry = build_registry([example.stages])
    radius = registry.get("blocking", "radius")
    greedy = registry.get("association", "greedy")
    assert radius.cls is example.blocking.RadiusBlocking and greedy.cls is example.association.GreedyAssociation
    assert radius.provider.plugin == "mifkit_example_plugin.stages"
    for entry in (radius, greedy):
        assert entry.cls.summary()
        params = describe(entry.cls.Params)
        assert params and all(p.doc for p in params)
    assert [p.name for p in describe(radius.cls.Params)] == ["k", "min_radius"]


def test_example_pipeline_extends_the_repo_kalman_pipeline(example, monkeypatch):
    monkeypatch.setenv("MIFKIT_PLUGINS", "mifkit")
    registry = build_registry([example.stages])
    p = resolve_pipeline(PIPELINE, registry)
    base = resolve_pipeline(ROOT / "pipelines" / "kalman.yaml", registry)
    assert p.name == "kalman_radius"
    assert p.stages["blocking"].name == "radius" and p.stages["blocking"].params.k == 1.5
    assert base.stages["blocking"].name == "none"
    for kind in ("motion", "association", "lifecycle"):  # everything else is inherited unchanged
        assert p.stages[kind].name == base.stages[kind].name
        assert p.stages[kind].params == base.stages[kind].params
    assert p.detections == base.detections
    with pytest.raises(MifkitError, match=r"blocking\.params\.k.*> 0"):
        resolve_pipeline(PIPELINE, registry, ["blocking.params.k=0"])


# --------------------------------------------------------------------------- real installation


def _build_artefacts() -> set[Path]:
    return {p for pattern in ("build", "*.egg-info", "dist") for p in EXAMPLE.glob(pattern)}


@pytest.mark.heavy
def test_install_list_run_allow_list_and_uninstall(tmp_path):
    artefacts_before = _build_artefacts()
    # Build from a copy so pip's in-tree build/ and *.egg-info never land in the repository.
    src = tmp_path / "src"
    shutil.copytree(EXAMPLE, src, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__", "tests"))
    try:  # the new venv sees this interpreter's site-packages: they must not hold the plugin already
        found = md.distribution("mifkit-example-plugin")
        pytest.fail(f"mifkit-example-plugin is already installed at {found.locate_file('')}; uninstall it")
    except md.PackageNotFoundError:
        pass
    python, site = make_venv(tmp_path / "venv")
    work = tmp_path / "work"
    work.mkdir()
    mifkit = [python, "-m", "mifkit.cli"]

    inst = run_in([python, "-m", "pip", "install", "--no-build-isolation", "--no-deps", "--no-index", "-q", src],
                  work)
    assert inst.returncode == 0, inst.stdout + inst.stderr

    # 1. listed, with its distribution and version, and its declared parameters
    listed = run_in(mifkit + ["stages"], work)
    assert listed.returncode == 0, listed.stderr
    lines = listed.stdout.splitlines()
    radius = next(i for i, line in enumerate(lines) if line.startswith("blocking/radius "))
    assert lines[radius].startswith(f"blocking/radius  [{PROVIDER}]  Candidates within k")
    assert lines[radius + 1].startswith("    k: float = 1.0  -- ")
    assert any(line.startswith(f"association/greedy  [{PROVIDER}]") for line in lines)
    assert any(line.startswith("motion/kalman  [builtin_motion (mifkit ") for line in lines)

    # 2. the plugin pipeline resolves to the plugin's stage and runs on a real sequence
    shown = run_in(mifkit + ["show", PIPELINE], work)
    assert shown.returncode == 0, shown.stderr
    assert f"# blocking: radius from {PROVIDER}" in shown.stdout
    out = tmp_path / "out"
    ran = run_in(mifkit + ["run", PIPELINE, "--data", MINI_SEQ, "--out", out, "--quiet"], work)
    assert ran.returncode == 0, ran.stderr
    assert "kalman_radius: 1 sequence(s)" in ran.stdout and "blocking" in ran.stdout
    rows = np.loadtxt(out / "MOT17-09-FRCNN-mini.txt", delimiter=",", ndmin=2)
    assert rows.shape[1] == 10 and len(rows) > 100
    assert rows[:, 0].min() >= 1 and rows[:, 0].max() <= 60 and (rows[:, 1] >= 1).all()
    assert (rows[:, 4] > 0).all() and (rows[:, 5] > 0).all() and (rows[:, 7:] == -1).all()
    assert len(np.unique(rows[:, :2], axis=0)) == len(rows)  # one row per (frame, id)
    # the blocking stage really takes part: a tiny radius forbids most matches and changes the result
    tight = run_in(mifkit + ["run", PIPELINE, "--data", MINI_SEQ, "--out", tmp_path / "tight", "--quiet",
                             "--set", "blocking.params.k=0.02"], work)
    assert tight.returncode == 0, tight.stderr
    tight_rows = np.loadtxt(tmp_path / "tight" / "MOT17-09-FRCNN-mini.txt", delimiter=",", ndmin=2)
    assert len(tight_rows) < len(rows)

    # 3. the allow-list with only the built-in distribution hides the plugin ...
    allowed = run_in(mifkit + ["stages"], work, MIFKIT_PLUGINS="mifkit")
    assert allowed.returncode == 0, allowed.stderr
    assert "radius" not in allowed.stdout and "greedy" not in allowed.stdout
    assert "mifkit-example-plugin" not in allowed.stdout and "motion/kalman" in allowed.stdout
    # ... so its pipeline is rejected: exit 2, one line naming the unknown stage and where it was asked for
    refused = run_in(mifkit + ["run", PIPELINE, "--data", MINI_SEQ, "--out", tmp_path / "refused", "--quiet"],
                     work, MIFKIT_PLUGINS="mifkit")
    assert refused.returncode == 2, refused.stdout + refused.stderr
    err_lines = refused.stderr.strip().splitlines()
    assert len(err_lines) == 1, refused.stderr
    assert "unknown blocking stage 'radius'" in err_lines[0] and "kalman_radius.yaml:" in err_lines[0]
    assert "blocking.use" in err_lines[0]
    assert not (tmp_path / "refused").exists() or not any((tmp_path / "refused").iterdir())

    # 4. uninstall leaves nothing behind
    un = run_in([python, "-m", "pip", "uninstall", "-y", "-q", "mifkit-example-plugin"], work)
    assert un.returncode == 0, un.stdout + un.stderr
    after = run_in([python, "-c", "import importlib.metadata as m; "
                                  "print(sorted(ep.name for ep in m.entry_points(group='mifkit')))"], work)
    assert after.returncode == 0, after.stderr
    assert "'builtin_motion'" in after.stdout and "'example'" not in after.stdout
    assert not list(site.glob("mifkit_example_plugin*")), sorted(p.name for p in site.iterdir())
    assert _build_artefacts() == artefacts_before  # the repository's example folder was not built in
