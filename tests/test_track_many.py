"""`mifkit track` over several sources: one task per video, the same bytes on every executor."""

from __future__ import annotations

from pathlib import Path

import cv2
import pytest

from tests.helpers import TUD_CAMPUS

CLIPS = {"walk_a": 0, "walk_b": 20, "walk_c": 40}  # name -> first TUD-Campus frame (0-based) of the clip
N_FRAMES = 14


def make_clips(folder: Path) -> tuple[Path, Path]:
    """Three short mp4 clips cut from the bundled TUD-Campus and their MOT detections, renumbered."""
    videos, dets = folder / "videos", folder / "dets"
    videos.mkdir(parents=True)
    dets.mkdir()
    files = sorted((TUD_CAMPUS / "img1").glob("*.jpg"))
    rows = [line.split(",") for line in (TUD_CAMPUS / "det" / "det.txt").read_text().splitlines() if line.strip()]
    for name, start in CLIPS.items():
        first = cv2.imread(str(files[start]))
        writer = cv2.VideoWriter(str(videos / f"{name}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 25,
                                 (first.shape[1], first.shape[0]))
        for f in files[start:start + N_FRAMES]:
            writer.write(cv2.imread(str(f)))
        writer.release()
        kept = [[str(int(r[0]) - start)] + r[1:] for r in rows if start < int(r[0]) <= start + N_FRAMES]
        (dets / f"{name}.txt").write_text("".join(",".join(r) + "\n" for r in kept))
    return videos, dets


def outputs(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def track(cli, sources, dets: Path, out: Path, *extra) -> tuple[int, str, str]:
    return cli("track", *sources, "--detections", dets, "--pipeline", "mi",
               "--set", "lifecycle.params.min_length=1", "--out", out, "--quiet", *extra)


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    return make_clips(tmp_path_factory.mktemp("clips"))


def test_several_sources_jobs_and_one_by_one_are_byte_identical(cli, clips, tmp_path):
    videos, dets = clips
    sources = [videos / f"{name}.mp4" for name in CLIPS]
    code, stdout, stderr = track(cli, sources, dets, tmp_path / "one")
    assert code == 0, stderr
    assert "mi: 3 source(s)" in stdout
    one = outputs(tmp_path / "one")
    assert sorted(one) == sorted(f"{n}{s}" for n in CLIPS for s in (".txt", ".jsonl"))
    assert all(len(one[f"{n}.txt"]) > 200 for n in CLIPS)
    assert one["walk_a.txt"] != one["walk_b.txt"]  # different footage, different tracks
    # --jobs 2 (a process pool), and a folder of videos, give the same bytes
    assert track(cli, sources, dets, tmp_path / "two", "--jobs", "2")[0] == 0
    assert outputs(tmp_path / "two") == one
    assert track(cli, [videos], dets, tmp_path / "folder")[0] == 0
    assert outputs(tmp_path / "folder") == one
    # each source tracked on its own (the single-source path, its file given directly) agrees too
    for name in CLIPS:
        code, _, stderr = cli("track", videos / f"{name}.mp4", "--detections", dets / f"{name}.txt",
                              "--pipeline", "mi", "--set", "lifecycle.params.min_length=1",
                              "--out", tmp_path / "single", "--quiet")
        assert code == 0, stderr
    assert outputs(tmp_path / "single") == one


def test_a_glob_of_videos_and_a_name_template(cli, clips, tmp_path):
    videos, dets = clips
    code, _, stderr = cli("track", str(videos / "walk_*.mp4"), "--detections", str(dets / "{name}.txt"),
                          "--pipeline", "mi", "--set", "lifecycle.params.min_length=1", "--out", tmp_path / "g",
                          "--quiet")
    assert code == 0, stderr
    assert track(cli, [videos], dets, tmp_path / "f")[0] == 0
    assert outputs(tmp_path / "g") == outputs(tmp_path / "f")


def test_duplicate_names_and_bad_detections_exit_2_with_one_line(cli, clips, tmp_path):
    videos, dets = clips
    other = tmp_path / "other"
    other.mkdir()
    (other / "walk_a.mp4").write_bytes((videos / "walk_a.mp4").read_bytes())
    code, _, err = track(cli, [videos / "walk_a.mp4", other / "walk_a.mp4"], dets, tmp_path / "o")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "two sources are named 'walk_a'" in err
    # one detection file for several sources
    code, _, err = track(cli, [videos], dets / "walk_a.txt", tmp_path / "o")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "must be a folder" in err
    # a source without its detection file
    (dets / "walk_b.txt").rename(tmp_path / "walk_b.txt")
    try:
        code, _, err = track(cli, [videos], dets, tmp_path / "o")
    finally:
        (tmp_path / "walk_b.txt").rename(dets / "walk_b.txt")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "walk_b" in err
    # a camera among several sources
    code, _, err = track(cli, [videos / "walk_a.mp4", "0"], dets, tmp_path / "o")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "on its own" in err
    assert not (tmp_path / "o").exists()  # nothing written on refusal


@pytest.mark.xdist_group("ray")
def test_ray_executor_is_byte_identical_to_local(cli, clips, tmp_path, ray_cluster):
    videos, dets = clips
    assert track(cli, [videos], dets, tmp_path / "local")[0] == 0
    code, stdout, stderr = track(cli, [videos], dets, tmp_path / "ray", "--executor", "ray")
    assert code == 0, stderr
    assert outputs(tmp_path / "ray") == outputs(tmp_path / "local")
    assert len(outputs(tmp_path / "ray")) == 2 * len(CLIPS)
