"""Helpers shared by tests and scripts: the short TUD clip and running a pipeline on a fixture."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
MINI_SEQ = DATA / "seq" / "MOT17-09-FRCNN-mini"
MINI_GMC = DATA / "regression" / "gmc"  # frames 1-60 of the shared GMC-MOT17-09.txt
TUD_CAMPUS = ROOT / "examples" / "data" / "TUD-Campus"
TUD_CLIP_FRAMES = 40


def _cut_rows(src: Path, dst: Path, n_frames: int) -> None:
    """Rows of a MOTChallenge text file whose frame (first column) is <= n_frames, byte for byte."""
    keep = [line for line in src.read_text(encoding="utf-8").splitlines(keepends=True)
            if line.strip() and int(float(line.split(",", 1)[0])) <= n_frames]
    dst.write_text("".join(keep), encoding="utf-8")


def make_tud_clip(parent: Path, n_frames: int = TUD_CLIP_FRAMES) -> Path:
    """The first `n_frames` of the bundled TUD-Campus as a sequence folder under `parent`.

    Images are linked (copied where links are not possible), det/gt rows cut to the frames and
    seqLength set, so the clip is the sequence as it was up to that frame: no committed copy needed."""
    seq = Path(parent) / "TUD-Campus"
    (seq / "img1").mkdir(parents=True)
    (seq / "det").mkdir()
    (seq / "gt").mkdir()
    for i in range(1, n_frames + 1):
        src = TUD_CAMPUS / "img1" / f"{i:06d}.jpg"
        try:
            os.symlink(src, seq / "img1" / src.name)
        except OSError:
            shutil.copyfile(src, seq / "img1" / src.name)
    _cut_rows(TUD_CAMPUS / "det" / "det.txt", seq / "det" / "det.txt", n_frames)
    _cut_rows(TUD_CAMPUS / "gt" / "gt.txt", seq / "gt" / "gt.txt", n_frames)
    ini = (TUD_CAMPUS / "seqinfo.ini").read_text(encoding="utf-8")
    lines = [f"seqLength={n_frames}" if line.startswith("seqLength=") else line for line in ini.splitlines()]
    (seq / "seqinfo.ini").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return seq


# ------------------------------------------------------------------ regression values of tracker output

REGRESSION_FILE = ROOT / "tests" / "regression_values.json"
FIXTURES = ("mini", "tud")  # mini: tests/data/seq MOT17-09 cut with its GMC lines; tud: make_tud_clip
SCORE_KEYS = ("HOTA", "IDF1")


def shipped_pipelines() -> list[Path]:
    return sorted((ROOT / "pipelines").glob("*.yaml"))


def regression_cases() -> dict[str, dict]:
    """Every (shipped pipeline, fixture) pair that can run there, with the CLI arguments it runs with.

    The mini fixture has no images: pipelines with a stage that needs images are left out there.
    On the TUD clip (images, no camera-motion file) a motion stage that uses camera motion gets it
    from the `ecc` camera stage when the pipeline has none, as pipelines/ablations/table1_images.yaml does."""
    from mifkit.config import resolve_pipeline
    from mifkit.plugins import build_registry
    from mifkit.stages import KINDS

    registry = build_registry()
    cases = {}
    for path in shipped_pipelines():
        pipeline = resolve_pipeline(path, registry, [])
        classes = {kind: registry.get(kind, pipeline.stages[kind].name).cls for kind in KINDS}
        needs_images = any(cls.needs_images and cls.active for cls in classes.values())
        uses_camera = getattr(classes["motion"], "uses_camera_motion", False)
        rel = path.relative_to(ROOT).as_posix()
        if not needs_images:
            cases[f"{path.stem}/mini"] = {"pipeline": rel, "fixture": "mini",
                                          "args": ["--camera-motion", MINI_GMC.relative_to(ROOT).as_posix()]}
        extra = ["--set", "camera.use=ecc"] if uses_camera and not classes["camera"].active else []
        cases[f"{path.stem}/tud"] = {"pipeline": rel, "fixture": "tud", "args": extra}
    return cases


def fixture_data(fixture: str, workdir: Path) -> Path:
    """The sequence folder of a fixture (the TUD clip is made under `workdir` once)."""
    if fixture == "mini":
        return MINI_SEQ
    clip = Path(workdir) / "tud-clip" / "TUD-Campus"
    if not clip.exists():
        make_tud_clip(clip.parent)
    return clip


def run_case(case: dict, workdir: Path, out: Path) -> dict:
    """Run one case through the CLI (the public surface), then score it; returns its recorded values."""
    import contextlib
    import hashlib
    import io

    from mifkit.cli import main
    from mifkit.evaluation import evaluate

    data = fixture_data(case["fixture"], workdir)
    args = ["run", str(ROOT / case["pipeline"]), "--data", str(data), "--out", str(out), "--quiet"]
    args += [str(ROOT / a) if a.startswith("tests/") else a for a in case["args"]]
    with contextlib.redirect_stdout(io.StringIO()):
        code = main(args)
    if code != 0:
        raise RuntimeError(f"mifkit {' '.join(args)} exited {code}")
    result = out / f"{data.name}.txt"
    payload = result.read_bytes()
    scores = evaluate(out, data)[data.name]
    values = {"sha256": hashlib.sha256(payload).hexdigest(), "rows": payload.count(b"\n")}
    values.update({k: round(float(scores[k]), 6) for k in SCORE_KEYS})
    return values


# ------------------------------------------------------------------ committed and shared data

BAD = DATA / "bad"
SHARED_DATA = ROOT.parent / "shared" / "data"


def needs_shared(path: Path) -> Path:
    """Skip only when ../shared is not beside the repo at all (a fresh clone); where it is, the data
    must be there and readable, so a broken copy fails instead of skipping silently."""
    import pytest

    if not SHARED_DATA.parent.exists():
        pytest.skip(f"../shared not beside the repo (needed: {path})")
    if not path.exists():
        pytest.fail(f"../shared exists but {path} is missing")
    if not os.access(path, os.R_OK | (os.X_OK if path.is_dir() else 0)):
        pytest.fail(f"../shared exists but {path} is not readable")
    return path


def small_mifnet_checkpoint(path: Path, seed: int) -> Path:
    """A tiny MIFNet (with the visibility head) saved as a checkpoint, its BatchNorm running
    statistics moved away from their initial values so that eval mode is not an identity."""
    import torch

    from mifkit.reid.checkpoint import save_checkpoint
    from mifkit.reid.mifnet import MIFNet, MIFNetConfig

    torch.manual_seed(seed)
    model = MIFNet(MIFNetConfig(num_classes=3, widths=(8, 16, 16, 32), input_size=(64, 32), vis_channels=4,
                                vis_hidden=8))
    model.train()
    model(torch.randn(6, 3, 64, 32))
    return save_checkpoint(path, model.eval())


def reid_frame_and_boxes():
    """(BGR frame, (N, 4) boxes) of the ReID extraction fixture: a half-size MOT frame and its people."""
    import cv2
    import numpy as np

    folder = Path(__file__).parent / "data" / "reid"
    return cv2.imread(str(folder / "frame_000001_half.jpg")), \
        np.loadtxt(folder / "frame_boxes.txt", delimiter=",").reshape(-1, 4)


def embed_in_forked_child(extractor, frame, boxes, expected, refuse=None) -> tuple[int, bytes]:
    """(exit status, answer) of a forked child that embeds `boxes` with `extractor`: b"ok" if it gets
    `expected` bit for bit. `refuse(extractor)` may name, before embedding, a state in which the child
    would hang (it is then the answer)."""
    import os

    import numpy as np

    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:
        try:
            problem = refuse(extractor) if refuse is not None else None
            if problem is not None:
                os.write(write, problem)
            else:
                child, _ = extractor.embed(frame, boxes)
                os.write(write, b"ok" if np.array_equal(child, expected) else b"features differ")
        finally:
            os._exit(0)
    os.close(write)
    _, status = os.waitpid(pid, 0)
    answer = os.read(read, 16)
    os.close(read)
    return status, answer
