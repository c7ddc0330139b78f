"""`mifkit.Tracker`: frame-by-frame output equals `mifkit run`, online output is final, instances are independent."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from mifkit import Tracker, Tracks
from mifkit.camera.files import find_camera_motion, read_camera_motion
from mifkit.io.mot import ImageLoader, find_sequences, format_results, read_detections, read_seqinfo
from mifkit.runner import RunOptions, sequence_score_scale, track_sequence
from mifkit.plugins import build_registry
from mifkit.config import resolve_pipeline
from tests.helpers import MINI_GMC, MINI_SEQ, ROOT, make_tud_clip

SHARED = ROOT.parent / "shared" / "data"
PIPELINES = ROOT / "pipelines"


@pytest.fixture(scope="module")
def registry():
    return build_registry()


def feed(tracker: Tracker, seq_dir: Path, gmc_dir: Path | None = None, with_images: bool = False,
         check_input: bool = True) -> list[Tracks]:
    """Every frame of a MOTChallenge folder through the public API: arrays in, Tracks out."""
    seq = read_seqinfo(seq_dir)
    table = read_detections(seq_dir / "det" / "det.txt", seq)
    warps = None
    if gmc_dir is not None and tracker.uses_camera_motion:
        warps = read_camera_motion(find_camera_motion(gmc_dir, seq.name), n_frames=seq.length)
    loader = ImageLoader(seq) if with_images else None
    out = []
    bounds = np.searchsorted(table.frames, np.arange(1, seq.length + 2))  # rows are sorted by frame
    for f in range(1, seq.length + 1):
        sel = slice(bounds[f - 1], bounds[f])
        image = loader(f) if loader is not None else None
        out.append(tracker.update(table.boxes[sel], table.scores[sel], image=image,
                                  camera_warp=None if warps is None else warps[f - 1], check_input=check_input))
    return out


def tracker_for(pipeline, seq_dir: Path, registry) -> Tracker:
    seq = read_seqinfo(seq_dir)
    return Tracker(pipeline, frame_size=(seq.width, seq.height), fps=seq.frame_rate, name=seq.name,
                   score_scale=sequence_score_scale(pipeline, seq), registry=registry)


def run_rows(pipeline, seq_dir: Path, registry, gmc_dir: Path | None) -> np.ndarray:
    """The rows `mifkit run` formats into its result file (`format_results`)."""
    return track_sequence(seq_dir, pipeline, registry, RunOptions(gmc_dir, progress=False)).rows


def assert_same_as_run(pipeline_name: str, seq_dirs: list[Path], registry, gmc_dir: Path | None,
                       with_images: bool = False) -> None:
    pipeline = resolve_pipeline(PIPELINES / f"{pipeline_name}.yaml", registry)
    for seq_dir in seq_dirs:
        tracker = tracker_for(pipeline, seq_dir, registry)
        feed(tracker, seq_dir, gmc_dir, with_images)
        ours, theirs = tracker.finish(), run_rows(pipeline, seq_dir, registry, gmc_dir)
        assert len(ours), f"{pipeline_name} on {seq_dir.name}: empty result"
        # the same float64 rows bit for bit, so the same result file byte for byte (and the
        # first sequence's file is also compared as written)
        assert ours.dtype == theirs.dtype and ours.shape == theirs.shape and ours.tobytes() == theirs.tobytes(), \
            f"{pipeline_name} on {seq_dir.name}"
        if seq_dir == seq_dirs[0]:
            assert format_results(ours) == format_results(theirs)


@pytest.mark.parametrize("name", ["kalman", "mi"])
def test_frame_by_frame_equals_run_on_the_fixture(name, registry):
    assert_same_as_run(name, [MINI_SEQ], registry, MINI_GMC)


@pytest.mark.xdist_group("tud")
def test_mift_frame_by_frame_equals_run_on_a_tud_clip(tmp_path, registry, torch_one_thread, reid_memo, ecc_memo):
    clip = make_tud_clip(tmp_path, 25)
    assert_same_as_run("mift", [clip], registry, None, with_images=True)


def shared_or_skip(path: Path) -> Path:
    if not SHARED.exists():
        pytest.skip("../shared is not beside the repo")
    assert path.exists(), f"../shared is present but {path} is missing"  # present but broken: fail
    return path


@pytest.mark.heavy
@pytest.mark.parametrize("name", ["kalman", "mi"])
def test_frame_by_frame_equals_run_on_all_mot17_train(name, registry):
    data = shared_or_skip(SHARED / "MOT17" / "train")
    seqs = find_sequences(data)
    assert len(seqs) == 21
    assert_same_as_run(name, seqs, registry, shared_or_skip(SHARED / "gmc" / "MOTChallenge"))


@pytest.mark.heavy
@pytest.mark.xdist_group("tud")
def test_mift_frame_by_frame_equals_run_on_tud(registry, torch_one_thread, reid_memo, ecc_memo):
    seqs = [shared_or_skip(SHARED / "frames" / n) for n in ("TUD-Campus", "TUD-Stadtmitte")]
    assert_same_as_run("mift", seqs, registry, None, with_images=True)


def test_online_output_is_confirmed_and_never_revised(registry):
    pipeline = resolve_pipeline(PIPELINES / "mi.yaml", registry)
    tracker = tracker_for(pipeline, MINI_SEQ, registry)
    seq = read_seqinfo(MINI_SEQ)
    table = read_detections(MINI_SEQ / "det" / "det.txt", seq)
    warps = read_camera_motion(find_camera_motion(MINI_GMC, seq.name), n_frames=seq.length)
    online: list[tuple[Tracks, Tracks]] = []  # (what update returned, a private copy of it)
    for f in range(1, seq.length + 1):
        sel = table.frames == f
        tracks = tracker.update(table.boxes[sel], table.scores[sel], camera_warp=warps[f - 1])
        copy = Tracks(tracks.frame, tracks.ids.copy(), tracks.boxes.copy(), tracks.scores.copy(),
                      tracks.det_index.copy())
        online.append((tracks, copy))
        # det_index points at the input row the box came from
        frame_scores = table.scores[sel]
        assert (tracks.det_index >= 0).all()
        np.testing.assert_array_equal(tracks.scores, frame_scores[tracks.det_index])
    rows = tracker.finish()
    assert sum(len(t) for t, _ in online) > 100
    by_key = {(int(r[0]), int(r[1])): r for r in rows}
    for tracks, copy in online:
        # the returned arrays were never changed afterwards
        np.testing.assert_array_equal(tracks.ids, copy.ids)
        np.testing.assert_array_equal(tracks.boxes, copy.boxes)
        # every online row the offline result keeps is the same row (only short tracks are dropped)
        for row in copy.rows():
            kept = by_key.get((int(row[0]), int(row[1])))
            if kept is not None:
                np.testing.assert_array_equal(kept, row)


def test_an_id_first_appears_at_its_min_hits_th_row(registry):
    """kalman.yaml writes a row per matched frame (no interpolation): online, an id appears first at
    the frame of its min_hits-th row of the offline result, never before."""
    pipeline = resolve_pipeline(PIPELINES / "kalman.yaml", registry)
    min_hits = pipeline.stages["lifecycle"].params.min_hits
    tracker = tracker_for(pipeline, MINI_SEQ, registry)
    first_online: dict[int, int] = {}
    for tracks in feed(tracker, MINI_SEQ):
        for i in tracks.ids.tolist():
            first_online.setdefault(i, tracks.frame)
    rows = tracker.finish()
    ids = np.unique(rows[:, 1]).astype(int)
    assert len(ids) > 5
    for i in ids.tolist():
        frames = np.sort(rows[rows[:, 1] == i, 0])
        assert first_online[i] == int(frames[min_hits - 1]), f"id {i}"


def test_no_id_before_confirmation_exactly(registry):
    """A person seen in every frame: the id appears at the min_hits-th frame, never before."""
    tracker = Tracker(PIPELINES / "kalman.yaml", frame_size=(640, 480), registry=registry,
                      overrides=["lifecycle.params.min_hits=4"])
    box = np.array([[100.0, 100.0, 140.0, 200.0]])
    shown = [len(tracker.update(box + [2.0 * f, 0, 2.0 * f, 0], [0.9])) for f in range(8)]
    assert shown == [0, 0, 0, 1, 1, 1, 1, 1]
    rows = tracker.finish()
    assert rows[:, 0].tolist() == list(range(1, 9))  # offline: the tentative frames are backfilled


def test_instances_are_independent_and_reset_restarts(registry):
    pipeline = resolve_pipeline(PIPELINES / "kalman.yaml", registry)
    seq = read_seqinfo(MINI_SEQ)
    table = read_detections(MINI_SEQ / "det" / "det.txt", seq)
    a, b = tracker_for(pipeline, MINI_SEQ, registry), tracker_for(pipeline, MINI_SEQ, registry)
    for f in range(1, seq.length + 1):  # interleaved, b sees every box shifted
        sel = table.frames == f
        a.update(table.boxes[sel], table.scores[sel])
        b.update(table.boxes[sel] + 3.0, table.scores[sel])
    rows_a = a.finish()
    assert rows_a[:, 1].min() == 1 and b.finish()[:, 1].min() == 1  # ids per instance
    assert format_results(rows_a) == format_results(run_rows(pipeline, MINI_SEQ, registry, None))
    a.reset()
    feed(a, MINI_SEQ)
    assert format_results(a.finish()) == format_results(rows_a)
    assert a.timings.frames == seq.length and a.timings.loop_seconds > 0


def test_pipeline_by_name_and_camera_estimated_from_images(tmp_path, registry):
    clip = make_tud_clip(tmp_path, 12)
    tracker = Tracker("kalman_ecc", frame_size=(640, 480), overrides=["camera.use=ecc"], registry=registry)
    feed(tracker, clip, with_images=True)
    assert tracker.last_camera_warp is not None and tracker.last_camera_warp.shape == (2, 3)
    assert len(tracker.finish()) > 0
    # no camera stage and no warp passed: a static camera is assumed, and counted
    still = Tracker("mi", frame_size=(640, 480), registry=registry)
    feed(still, clip)
    assert still.stats()["camera.identity_warps"] == 12


@pytest.mark.parametrize("boxes, scores, message", [
    (np.zeros((2, 5)), np.zeros(2), "boxes_xyxy: expected shape (N, 4)"),
    (np.zeros(4), np.zeros(1), "boxes_xyxy: expected shape (N, 4)"),
    (np.ones((2, 4)), np.zeros(3), "scores: expected shape (2,)"),
    (np.ones((1, 4)), np.array([np.nan]), "scores: NaN, infinite"),
    (np.array([[0.0, 0.0, np.inf, 1.0]]), np.ones(1), "boxes_xyxy: NaN, infinite"),
    (np.array([[10.0, 10.0, 5.0, 20.0]]), np.ones(1), "x2 < x1"),
    (np.array([[np.nan, 10.0, 5.0, 20.0]]), np.ones(1), "boxes_xyxy: NaN, infinite"),  # NaN width too
    (np.array([[1e155, 0.0, 1e155, 1.0]]), np.ones(1), "boxes_xyxy: NaN, infinite or absurdly large"),
    (np.array([[0.0, 0.0, 1e154, 1.0]]), np.array([1e154]), "boxes_xyxy, scores: absurdly large"),  # each finite alone
])
def test_bad_update_arguments_raise_value_error_naming_them(boxes, scores, message, registry):
    tracker = Tracker("kalman", frame_size=(640, 480), registry=registry)
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        tracker.update(boxes, scores)
    with pytest.raises(ValueError, match="camera_warp"):
        tracker.update(np.zeros((0, 4)), np.zeros(0), camera_warp=np.eye(3))
    assert tracker.frame_index == 0  # a refused frame is not counted
    with pytest.raises(ValueError, match="frame_size"):
        Tracker("kalman", frame_size=(0, 480), registry=registry)


def test_unchecked_input_tracks_valid_input_as_the_checked_path(registry):
    """`check_input=False` (what `mifkit run` passes for its validated files) skips only the checks:
    the same Tracks frame by frame and the same finished rows; a bad frame through the checked
    path still raises on the same tracker."""
    pipeline = resolve_pipeline(PIPELINES / "mi.yaml", registry)
    checked, unchecked = tracker_for(pipeline, MINI_SEQ, registry), tracker_for(pipeline, MINI_SEQ, registry)
    a = feed(checked, MINI_SEQ, MINI_GMC)
    b = feed(unchecked, MINI_SEQ, MINI_GMC, check_input=False)
    assert sum(len(t) for t in a) > 100
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.rows(), y.rows())
        np.testing.assert_array_equal(x.det_index, y.det_index)
    with pytest.raises(ValueError, match="scores: NaN"):
        unchecked.update(np.ones((1, 4)), np.array([np.nan]))
    assert checked.finish().tobytes() == unchecked.finish().tobytes()


def test_the_readme_example_runs(tmp_path):
    """The README's Python example, run as written (from its ```python block)."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    start = text.index("```python\n", text.index("## Python")) + len("```python\n")
    code = text[start:text.index("```", start)]
    assert len(code.strip().splitlines()) <= 15
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        namespace: dict = {}
        exec(compile(code, "README.md", "exec"), namespace)
    finally:
        os.chdir(cwd)
    assert len(namespace["rows"]) > 0


def test_an_image_of_another_size_than_frame_size_is_refused(registry):
    tracker = Tracker("kalman_ecc", frame_size=(640, 480), overrides=["camera.use=ecc"], registry=registry)
    box, score = np.array([[10.0, 10.0, 50.0, 120.0]]), np.array([0.9])
    tracker.update(box, score, image=np.zeros((480, 640, 3), np.uint8))
    with pytest.raises(ValueError, match="image: 64x48 pixels, but frame_size is 640x480"):
        tracker.update(box, score, image=np.zeros((48, 64, 3), np.uint8))
    with pytest.raises(ValueError, match="image: expected an"):
        tracker.update(box, score, image=np.zeros((480, 640), np.uint8))


def test_offline_false_gives_the_same_online_output_and_keeps_no_history(registry):
    """A live stream (offline=False): the same Tracks frame by frame, nothing kept per frame for
    `finish` (tracker or lifecycle), and `finish` refuses instead of returning partial rows."""
    pipeline = resolve_pipeline(PIPELINES / "mi.yaml", registry)  # interpolate_min_score set: rows' scores kept
    seq = read_seqinfo(MINI_SEQ)
    offline, live = (Tracker(pipeline, frame_size=(seq.width, seq.height), fps=seq.frame_rate, name=seq.name,
                             score_scale=sequence_score_scale(pipeline, seq), registry=registry, offline=flag)
                     for flag in (True, False))
    a, b = feed(offline, MINI_SEQ, MINI_GMC), feed(live, MINI_SEQ, MINI_GMC)
    assert sum(len(t) for t in a) > 100
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.rows(), y.rows())
        np.testing.assert_array_equal(x.det_index, y.det_index)
    assert len(offline._rows) > 0 and offline.stages["lifecycle"]._row_norm  # what finish() needs...
    assert live._rows == [] and not live.stages["lifecycle"]._row_norm       # ...is not kept online
    assert live.stages["lifecycle"]._confirmed == []
    with pytest.raises(RuntimeError, match="offline=False"):
        live.finish()
    assert len(offline.finish()) > 100
