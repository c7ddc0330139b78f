"""The refine stage (Algorithm 1's Regress_and_Classify): head geometry, training and evaluation on
the bundled TUD-Campus, the tracker's use of refined boxes and scores, the onnx slot, bad inputs."""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass

import numpy as np
import pytest
import torch

from helpers import ROOT, TUD_CAMPUS
from mifkit.errors import MifkitError
from mifkit.params import param
from mifkit.plugins import build_registry, hookimpl
from mifkit.refine.data import NEGATIVE, POSITIVE, AugmentConfig, JitterConfig, augment, footage, jitter, sequence_pairs
from mifkit.refine.evaluate import roc_auc
from mifkit.refine.head import RefineHeadConfig, crop_context, decode, encode
from mifkit.stages import Frame, RefineStage, SequenceInfo
from mifkit.tracker import Tracker
from mifkit_plugins.refine import OnnxRefine, OnnxRefineParams, RefinePolicyParams

# one worker builds the module's trained head (`trained`) once, not each worker that runs a test of it
pytestmark = [pytest.mark.usefixtures("torch_one_thread"), pytest.mark.xdist_group("refine")]


# ----------------------------------------------------------------------------- head geometry


def test_deltas_round_trip_and_clamp():
    boxes = np.array([[10.0, 20.0, 40.0, 100.0], [0.0, 0.0, 5.0, 9.0]])
    gt = np.array([[14.0, 18.0, 46.0, 110.0], [1.0, -2.0, 7.0, 8.0]])
    np.testing.assert_allclose(decode(boxes, encode(boxes, gt)), gt, atol=1e-4)
    huge = decode(boxes[:1], np.array([[0.0, 0.0, 100.0, -100.0]]))  # log-scale deltas clamp at e^+-1
    np.testing.assert_allclose([huge[0, 2] - huge[0, 0], huge[0, 3] - huge[0, 1]], [30 * np.e, 80 / np.e])


def test_context_crop_maps_the_box_to_the_centre_and_pads_outside():
    image = np.zeros((100, 200, 3), dtype=np.uint8)
    image[40:60, 90:100] = 255  # a white box 10 x 20 at x 90..100, y 40..60
    cfg = RefineHeadConfig(input_size=(40, 20), context=2.0)
    crop = crop_context(image, np.array([[90.0, 40.0, 100.0, 60.0], [-30.0, -40.0, -10.0, 0.0]]), cfg)
    white = crop[0, :, :, 0] > 127
    rows, cols = white.any(axis=1).nonzero()[0], white.any(axis=0).nonzero()[0]
    assert (rows.min(), rows.max(), cols.min(), cols.max()) == (10, 29, 5, 14)  # the middle half of the crop
    assert (crop[1] == 114).all()  # entirely outside the frame: grey


def test_jitter_pairs_label_visible_people_and_background():
    cfg = JitterConfig()
    pairs = sequence_pairs(TUD_CAMPUS, RefineHeadConfig(), cfg, seed=3, max_boxes=40)
    again = sequence_pairs(TUD_CAMPUS, RefineHeadConfig(), cfg, seed=3, max_boxes=40)
    assert np.array_equal(pairs.crops, again.crops) and np.array_equal(pairs.proposals, again.proposals)
    assert pairs.crops.shape[1:] == (96, 48, 3)
    from mifkit.geometry import pair_iou

    iou = pair_iou(pairs.proposals, pairs.gt)
    pos = pairs.label == POSITIVE
    assert pos.sum() > 40 and (iou[pos] >= cfg.positive_iou).all()
    background = (pairs.label == NEGATIVE) & ~pairs.regress
    assert background.sum() >= 30 and (iou[background] == 1).all()  # background pairs carry themselves as gt
    assert footage("MOT16-05-30") == footage("MOT17-05-FRCNN") != footage("TUD-Campus")
    rng = np.random.default_rng(0)
    boxes = np.tile([[100.0, 100.0, 150.0, 250.0]], (4000, 1))
    moved = jitter(boxes, JitterConfig(lost_prob=0.0), rng)
    dx = (moved[:, 0] + moved[:, 2]) / 2 - 125
    assert np.std(dx) == pytest.approx(0.10 * 50, rel=0.1)


def test_detector_pairs_and_part_negatives_are_labelled_by_their_gt_overlap(tmp_path):
    """--detector-per-box: the sequence's own detections become pairs, a person at IoU 0.5 with a visible
    gt person (regressed onto it), not one below 0.3 with every gt box or on an occluded person."""
    import cv2

    seq = tmp_path / "S"
    (seq / "img1").mkdir(parents=True)
    (seq / "gt").mkdir()
    (seq / "det").mkdir()
    (seq / "seqinfo.ini").write_text("[Sequence]\nname=S\nimDir=img1\nframeRate=25\nseqLength=1\n"
                                     "imWidth=400\nimHeight=300\nimExt=.jpg\n")
    cv2.imwrite(str(seq / "img1" / "000001.jpg"), np.full((300, 400, 3), 90, np.uint8))
    # a visible person at x 100..140 and one 10 % visible at 250..290 (MOT16 columns: flag, class, visibility)
    (seq / "gt" / "gt.txt").write_text("1,1,100,100,40,100,1,1,1.0\n1,2,250,100,40,100,1,1,0.1\n")
    dets = [(100, 100, 40, 100),  # on the person: IoU 1
            (100, 150, 40, 50),  # its lower half: IoU 0.5, exactly the positive threshold
            (100, 170, 40, 30),  # IoU 0.3: in between, neither
            (100, 171, 40, 29),  # IoU 0.29: nothing overlaps by 0.3, not a person
            (250, 100, 40, 100),  # the occluded person
            (10, 10, 40, 100)]  # background
    (seq / "det" / "det.txt").write_text("".join(f"1,-1,{x},{y},{w},{h},0.5\n" for x, y, w, h in dets))
    cfg = JitterConfig(detector_per_box=3.0, background_per_box=0.0, min_height=10.0)
    pairs = sequence_pairs(seq, RefineHeadConfig(), cfg, seed=0, max_boxes=10)
    plain = sequence_pairs(seq, RefineHeadConfig(), JitterConfig(background_per_box=0.0, min_height=10.0), seed=0,
                           max_boxes=10)
    assert np.array_equal(pairs.proposals[~pairs.detector], plain.proposals)  # jittered pairs unchanged
    assert not plain.detector.any()
    det = pairs.detector
    assert det.sum() == 6  # 3 per sampled gt box, capped at the frame's detections
    order = np.lexsort(pairs.proposals[det].T[::-1])
    x1y1 = pairs.proposals[det][order][:, :2].tolist()
    label, regress = pairs.label[det][order].tolist(), pairs.regress[det][order].tolist()
    by_box = {tuple(b): (lab, r) for b, lab, r in zip(map(tuple, x1y1), label, regress)}
    assert by_box[(100.0, 100.0)] == (POSITIVE, True)
    assert by_box[(100.0, 150.0)] == (POSITIVE, True)
    assert by_box[(100.0, 170.0)] == (-1, True)
    assert by_box[(100.0, 171.0)] == (NEGATIVE, False)
    assert by_box[(250.0, 100.0)] == (NEGATIVE, False)
    assert by_box[(10.0, 10.0)] == (NEGATIVE, False)
    half = pairs.gt[det][order][[i for i, b in enumerate(x1y1) if b == [100.0, 150.0]][0]]
    np.testing.assert_allclose(half, [100, 100, 140, 200])  # regressed onto the whole person
    (seq / "det" / "det.txt").unlink()
    with pytest.raises(MifkitError, match="det.txt"):
        sequence_pairs(seq, RefineHeadConfig(), cfg, seed=0, max_boxes=10)
    # --part-negatives: boxes inside a person's box overlapping every gt box by < 0.3, not a person; the
    # other pairs stay those drawn without them
    from mifkit.geometry import cover_matrix, iou_matrix

    cfg = JitterConfig(part_per_box=4.0, background_per_box=0.0, min_height=10.0)
    with_parts = sequence_pairs(seq, RefineHeadConfig(), cfg, seed=0, max_boxes=10)
    known = {tuple(r) for r in plain.proposals.tolist()}
    new = np.array([tuple(r) not in known for r in with_parts.proposals.tolist()])
    assert len(with_parts) - new.sum() == len(plain) and 4 <= new.sum() <= 8  # up to 4 per gt box
    assert (with_parts.label[new] == NEGATIVE).all() and not with_parts.regress[new].any()
    people = np.array([[100.0, 100.0, 140.0, 200.0], [250.0, 100.0, 290.0, 200.0]])
    parts = with_parts.proposals[new]
    assert (cover_matrix(parts, people).max(axis=1) > 1 - 1e-9).all()
    assert (iou_matrix(parts, people).max(axis=1) < 0.3).all()


def _sharpness(crops: np.ndarray) -> np.ndarray:
    """Per crop: variance of the Laplacian of the grey image (high for sharp edges)."""
    import cv2

    return np.array([cv2.Laplacian(cv2.cvtColor(c, cv2.COLOR_BGR2GRAY), cv2.CV_64F).var() for c in crops])


def test_augment_is_off_by_default_seeded_and_degrades_what_it_is_asked_to():
    crops = sequence_pairs(TUD_CAMPUS, RefineHeadConfig(), JitterConfig(), seed=3, max_boxes=12).crops[:16]
    rng = np.random.default_rng(5)
    assert augment(crops, AugmentConfig(), rng) is crops  # off: untouched, and no draw taken
    assert rng.random() == np.random.default_rng(5).random()
    cfg = AugmentConfig(photometric=0.5, blur=0.5, lowres=0.5)
    a, b = augment(crops, cfg, np.random.default_rng(7)), augment(crops, cfg, np.random.default_rng(7))
    assert np.array_equal(a, b) and a.dtype == np.uint8 and a.shape == crops.shape
    assert not np.array_equal(a, crops)
    # the draws of crop i depend on i only: the first half of a batch augments the same alone
    assert np.array_equal(augment(crops[:8], cfg, np.random.default_rng(7)), a[:8])
    sharp = _sharpness(crops)
    for kind in ("blur", "lowres"):
        soft = _sharpness(augment(crops, AugmentConfig(**{kind: 1.0}), np.random.default_rng(1)))
        assert (soft < sharp).all(), kind
    photo = augment(crops, AugmentConfig(photometric=1.0), np.random.default_rng(1)).astype(float)
    shift = np.abs(photo.mean(axis=(1, 2, 3)) - crops.astype(float).mean(axis=(1, 2, 3)))
    assert np.median(shift) > 3  # brightness / contrast / gamma moved the mean grey level of most crops


def test_roc_auc_counts_pairs_with_ties_as_half():
    labels = np.array([1, 1, 0, 0, -1])
    assert roc_auc(np.array([0.9, 0.8, 0.1, 0.2, 0.5]), labels) == 1.0
    assert roc_auc(np.array([0.1, 0.2, 0.9, 0.8, 0.5]), labels) == 0.0
    # positives 0.5, 0.3 vs negatives 0.5, 0.1: (0.5 > 0.1) + (0.3 > 0.1) + tie 0.5 = 2.5 of 4 pairs
    assert roc_auc(np.array([0.5, 0.3, 0.5, 0.1, 0.0]), labels) == 0.625
    assert np.isnan(roc_auc(np.array([0.5, 0.3]), np.array([1, 1])))


# ----------------------------------------------------------------------------- train / eval on TUD-Campus


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    from mifkit.cli import main

    out = tmp_path_factory.mktemp("refine")
    args = ["refine", "train", "--data", str(TUD_CAMPUS), "--out", str(out), "--steps", "12", "--max-boxes", "40",
            "--batch-size", "16"]
    torch.set_num_threads(1)
    assert main(args) == 0
    first = (out / "refine_head.pt").read_bytes()
    assert main(args[:5] + [str(out / "again")] + args[6:]) == 0
    return out, first


def test_training_is_seeded_and_the_checkpoint_carries_its_config(trained):
    out, first = trained
    from mifkit.refine.checkpoint import load_head

    a, ckpt = load_head(out / "refine_head.pt")
    b, _ = load_head(out / "again" / "refine_head.pt")
    assert all(torch.equal(a.state_dict()[k], b.state_dict()[k]) for k in a.state_dict())
    assert ckpt["train_args"]["steps"] == 12 and ckpt["data"]["train_sequences"] == ["TUD-Campus"]
    assert RefineHeadConfig.from_dict(ckpt["model_config"]) == RefineHeadConfig()
    report = json.loads((out / "train.json").read_text())
    assert report["folds"][0]["checkpoint"] == "refine_head.pt"
    assert not list(out.glob("*.part*"))


def test_eval_marks_sequences_the_head_was_trained_on(trained, cli, tmp_path):
    out, _ = trained
    code, stdout, err = cli("refine", "eval", "--checkpoint", out / "refine_head.pt", "--data", TUD_CAMPUS,
                            "--max-boxes", "30", "--json", tmp_path / "eval.json")
    assert code == 0, err
    assert "TUD-Campus" in stdout and "no (trained on)" in stdout and "held-out rows only" in err
    row = json.loads((tmp_path / "eval.json").read_text())["sequences"]["TUD-Campus"]
    assert row["held_out"] is False and 0 < row["iou_before"] < 1 and 0 <= row["auc"] <= 1
    assert "detector" not in row and "det AUC" not in stdout  # trained without detector pairs
    code, stdout, err = cli("refine", "eval", "--checkpoint", out / "refine_head.pt", "--data", TUD_CAMPUS,
                            "--max-boxes", "30", "--detector-per-box", "1", "--json", tmp_path / "det.json")
    assert code == 0, err
    det_row = json.loads((tmp_path / "det.json").read_text())["sequences"]["TUD-Campus"]
    assert {k: det_row[k] for k in row if k != "held_out"} == {k: row[k] for k in row if k != "held_out"}
    assert det_row["detector"]["pairs"] == 30 and 0 < det_row["detector"]["iou_before"] < 1
    assert "det AUC" in stdout
    code, _, err = cli("refine", "eval", "--checkpoint", out / "refine_head.pt", "--data", TUD_CAMPUS,
                       "--detector-per-box", "-1")
    assert code == 2 and "--detector-per-box" in err and len(err.strip().splitlines()) == 1


def test_augment_flags_reach_training_and_the_checkpoint(cli, tmp_path):
    from mifkit.refine.checkpoint import load_head

    base = ["refine", "train", "--data", TUD_CAMPUS, "--steps", "3", "--max-boxes", "12", "--batch-size", "8"]
    assert cli(*base, "--out", tmp_path / "plain")[0] == 0
    code, _, err = cli(*base, "--out", tmp_path / "aug", "--blur", "1", "--photometric", "0.5")
    assert code == 0, err
    plain, pck = load_head(tmp_path / "plain" / "refine_head.pt")
    aug, ack = load_head(tmp_path / "aug" / "refine_head.pt")
    assert pck["train_args"]["augment"] == AugmentConfig().as_dict()
    assert ack["train_args"]["augment"]["blur"] == 1.0 and ack["train_args"]["augment"]["photometric"] == 0.5
    assert ack["train_args"]["augment"]["lowres"] == 0.0
    # same seed, same batches: only the degraded crops differ, and they change the weights
    assert not torch.equal(plain.out.weight, aug.out.weight)
    code, out, err = cli(*base, "--out", tmp_path / "bad", "--blur", "1.5")
    assert code == 2 and "--blur" in err and len(err.strip().splitlines()) == 1
    assert pck["train_args"]["jitter"]["detector_per_box"] == 0.0
    code, _, err = cli(*base, "--out", tmp_path / "det", "--detector-per-box", "0.5")
    assert code == 0, err
    det, dck = load_head(tmp_path / "det" / "refine_head.pt")
    assert dck["train_args"]["jitter"]["detector_per_box"] == 0.5 and not torch.equal(plain.out.weight, det.out.weight)
    code, out, err = cli(*base, "--out", tmp_path / "bad", "--detector-per-box", "nan")
    assert code == 2 and "--detector-per-box" in err and len(err.strip().splitlines()) == 1
    code, out, err = cli(*base, "--out", tmp_path / "bad", "--part-negatives", "-1")
    assert code == 2 and "--part-negatives" in err and len(err.strip().splitlines()) == 1


def test_fit_shrink_is_least_squares_clipped_to_zero_one():
    from mifkit.refine.train import fit_shrink

    rng = np.random.default_rng(0)
    t = rng.normal(size=(500, 4))
    pred = np.column_stack([2 * t[:, 0], t[:, 1] / 2, -t[:, 2], np.zeros(500)])
    np.testing.assert_allclose(fit_shrink(pred, t), [0.5, 1.0, 0.0, 1.0])  # 2 -> clipped, -1 -> 0, none -> 1
    noisy = t + rng.normal(size=t.shape)  # an unbiased but noisy prediction: shrink by var(t) / var(pred)
    np.testing.assert_allclose(fit_shrink(noisy, t), 0.5, atol=0.06)


def _campus_copies(root, names):
    """Sequences that are TUD-Campus under other names (other footage, by name), for fold tests."""
    for n in names:
        d = root / n
        d.mkdir(parents=True)
        (d / "img1").symlink_to(TUD_CAMPUS / "img1")
        (d / "gt").symlink_to(TUD_CAMPUS / "gt")
        text = (TUD_CAMPUS / "seqinfo.ini").read_text()
        (d / "seqinfo.ini").write_text(text.replace("name=TUD-Campus", f"name={n}"))
    return root


def test_calibrate_shrinks_each_heads_deltas_by_factors_fitted_apart(cli, tmp_path):
    from mifkit.refine.checkpoint import load_head
    from mifkit.refine.train import raw_deltas

    data = _campus_copies(tmp_path / "data", ["A-Campus", "B-Campus", "C-Campus"])
    out = tmp_path / "out"
    base = ["refine", "train", "--data", data, "--steps", "3", "--max-boxes", "12", "--batch-size", "8"]
    code, stdout, err = cli(*base, "--out", out, "--folds", "A-Campus;B-Campus", "--final", "--calibrate")
    assert code == 0, err
    report = json.loads((out / "train.json").read_text())
    assert report["train_args"]["calibrate"] is True
    # fold 1 (A held out) is calibrated on fold 2 (B) by an inner head trained on C only
    assert report["folds"][0]["calibration"]["sequences"] == ["B-Campus"]
    assert report["folds"][1]["calibration"]["sequences"] == ["A-Campus"]
    assert report["folds"][2]["calibration"]["source"] == "fold heads on their held-out folds"
    pairs = sequence_pairs(data / "A-Campus", RefineHeadConfig(), JitterConfig(), seed=1, max_boxes=10)
    for name in ("fold1", "fold2", "refine_head"):
        head, ckpt = load_head(out / f"{name}.pt")
        raw, raw_ckpt = load_head(out / f"{name}_raw.pt")
        shrink = np.array(ckpt["data"]["calibration"]["shrink"])
        assert shrink.shape == (4,) and ((shrink >= 0) & (shrink <= 1)).all()
        assert "calibration" not in raw_ckpt["data"]
        np.testing.assert_allclose(raw_deltas(head, pairs), raw_deltas(raw, pairs) * shrink, rtol=1e-4, atol=1e-5)
        assert torch.equal(head.out.weight[4], raw.out.weight[4])  # the person logit is untouched
    code, _, err = cli(*base, "--out", tmp_path / "bad", "--calibrate")
    assert code == 2 and "--calibrate" in err and len(err.strip().splitlines()) == 1


def test_shipped_head_improves_held_out_boxes():
    """The shipped checkpoint's training record (mifkit/weights/refine_head.json): on the held-out folds the
    regression raised the mean IoU with gt, and the person score separates people from the rest."""
    from mifkit.refine.checkpoint import load_head

    model, ckpt = load_head()
    assert sum(p.numel() for p in model.parameters()) < 1_000_000
    report = json.loads((ROOT / "mifkit" / "weights" / "refine_head.json").read_text())
    held = [r for fold in report["folds"] for r in fold["held_out_eval"].values()]
    assert len(held) == 10  # TUD x2, ADL-Rundle-6, the seven MOT16 clips: each in one held-out fold
    before, after = np.mean([r["iou_before"] for r in held]), np.mean([r["iou_after"] for r in held])
    assert after > before + 0.01 and all(r["auc"] > 0.8 for r in held)
    assert ckpt["data"]["train_sequences"] == report["folds"][-1]["train_sequences"]


# ----------------------------------------------------------------------------- the tracker's use of refine


@dataclass(frozen=True)
class ScriptedParams(RefinePolicyParams):
    score: float = param(0.9, "person score given to every track")
    shift: float = param(2.0, "x shift of every refined box")
    schedule: list[float] | None = param(None, "person score of the i-th call (all tracks alike); null = score")


class ScriptedRefine(RefineStage[ScriptedParams]):
    """Test stage: every track's box shifted right by `shift`, scored `score`."""

    name = "scripted_test"
    Params = ScriptedParams
    needs_images = False
    calls: list[np.ndarray] = []

    def refine(self, frame, track_boxes):
        ScriptedRefine.calls.append(track_boxes.copy())
        p = self.params
        score = p.score if p.schedule is None else p.schedule[len(ScriptedRefine.calls) - 1]
        return track_boxes + [p.shift, 0, p.shift, 0], np.full(len(track_boxes), score)


class _Plugin:
    @hookimpl
    def register_stages(self):
        return [ScriptedRefine]


BOX = np.array([[100.0, 100.0, 140.0, 200.0]])


def track(overrides, frames):
    registry = build_registry([_Plugin()])
    tracker = Tracker(ROOT / "pipelines" / "kalman.yaml", frame_size=(640, 480), overrides=overrides,
                      registry=registry)
    ScriptedRefine.calls = []
    out = [tracker.update(boxes, np.full(len(boxes), 0.9)) for boxes in frames]
    return tracker, out


def test_refined_box_carries_a_missed_track_and_is_its_new_position():
    frames = [BOX] * 3 + [np.zeros((0, 4))] * 3
    _, plain = track([], frames)
    assert [len(t) for t in plain] == [0, 0, 1, 0, 0, 0]
    tracker, out = track(["refine.use=scripted_test"], frames)
    assert [len(t) for t in out] == [0, 0, 1, 1, 1, 1]
    assert (out[4].det_index == -1).all()
    assert len(ScriptedRefine.calls) == 3  # confirmed in frame 3, regressed from frame 4 on
    # the Kalman state took the regressed boxes (2 px right per frame) as measurements: it moves
    # right, by less than the 4 px of the measurements alone (the filter weighs them)
    assert 1.0 < out[5].boxes[0, 0] - out[3].boxes[0, 0] < 4.0
    _, only_assoc = track(["refine.use=scripted_test", "refine.params.update_unmatched=false"], frames)
    assert [len(t) for t in only_assoc] == [0, 0, 1, 0, 0, 0]
    _, bounded = track(["refine.use=scripted_test", "refine.params.max_carry=2"], frames)
    assert [len(t) for t in bounded] == [0, 0, 1, 1, 1, 0]  # carried twice, then it keeps its prediction
    # a detection resets the count: carried in frames 4-5, matched in 6, carried again in 7-8
    again = [BOX] * 3 + [np.zeros((0, 4))] * 2 + [BOX + [4.0, 0, 4.0, 0]] + [np.zeros((0, 4))] * 3
    _, reset = track(["refine.use=scripted_test", "refine.params.max_carry=2"], again)
    assert [len(t) for t in reset] == [0, 0, 1, 1, 1, 1, 1, 1, 0]
    # no carry while the refined box overlaps a person another track matched: B, 30 px right of A, is
    # detected, A is not; A's refined box (2-4 px right) overlaps B's detection by IoU 0.18-0.21
    near = BOX + [30.0, 0, 30.0, 0]
    beside = [np.vstack([BOX, near])] * 3 + [near] * 2
    _, hidden = track(["refine.use=scripted_test", "refine.params.carry_max_iou=0.15"], beside)
    assert [len(t) for t in hidden] == [0, 0, 2, 1, 1]
    _, shown = track(["refine.use=scripted_test", "refine.params.carry_max_iou=0.25"], beside)
    assert [len(t) for t in shown] == [0, 0, 2, 2, 2]


def test_regress_detections_replaces_every_detection_by_its_refined_box():
    """Tracktor's reading of public detections: the stage regresses the frame's detections first, so a
    confirmed track reports the refined box (+2 px) from its birth on; the stage sees them once a frame."""
    frames = [BOX] * 3
    _, plain = track(["refine.use=scripted_test"], frames)
    np.testing.assert_allclose(plain[2].boxes, BOX)
    ScriptedRefine.calls = []
    _, moved = track(["refine.use=scripted_test", "refine.params.regress_detections=true"], frames)
    np.testing.assert_allclose(moved[2].boxes, BOX + [2.0, 0, 2.0, 0])
    # one call a frame, on the detection alone: the track is not confirmed yet, so not regressed
    assert [len(c) for c in ScriptedRefine.calls] == [1, 1, 1]
    # with a birth rule on, the births reuse the scores of that call: no second call per frame
    track(["refine.use=scripted_test", "refine.params.regress_detections=true", "refine.params.vouch_score=0.5"],
          frames)
    assert [len(c) for c in ScriptedRefine.calls] == [1, 1, 1]


def test_low_person_score_ends_an_unmatched_track_but_not_a_matched_one():
    frames = [BOX] * 4 + [np.zeros((0, 4))]
    tracker, out = track(["refine.use=scripted_test", "refine.params.score=0.1"], frames)
    assert len(out[3]) == 1  # scored 0.1 but matched: kept
    assert len(tracker._store) == 0  # frame 5: unmatched and scored below 0.5: ended
    keep, _ = track(["refine.use=scripted_test", "refine.params.score=0.1", "refine.params.min_person_score=0.05"],
                    frames)
    assert len(keep._store) == 1


def test_a_detection_on_a_refined_track_starts_no_new_track():
    dup = BOX + [8.0, 0, 8.0, 0]  # overlaps the refined box (+2) by IoU 0.74; the track takes BOX + 2
    frames = [BOX] * 3 + [np.vstack([BOX + [2.0, 0, 2.0, 0], dup])]
    plain, _ = track([], frames)
    assert len(plain._store) == 2
    refined, _ = track(["refine.use=scripted_test"], frames)
    assert len(refined._store) == 1
    loose, _ = track(["refine.use=scripted_test", "refine.params.birth_iou=0.8"], frames)
    assert len(loose._store) == 2


def test_untrusted_refined_box_falls_back_to_the_prediction():
    """trust_score and min_refine_iou: a box failing either is dropped (no birth suppression, no carry)."""
    dup = BOX + [8.0, 0, 8.0, 0]
    frames = [BOX] * 3 + [np.vstack([BOX + [2.0, 0, 2.0, 0], dup])]
    base = ["refine.use=scripted_test", "refine.params.score=0.6"]
    assert len(track(base, frames)[0]._store) == 1  # trust_score null = min_person_score 0.5: trusted
    assert len(track(base + ["refine.params.trust_score=0.8"], frames)[0]._store) == 2
    # the +2 px shift of a 40 px wide box: IoU(refined, predicted) = 38 / 42 = 0.905
    assert len(track(base + ["refine.params.min_refine_iou=0.85"], frames)[0]._store) == 1
    assert len(track(base + ["refine.params.min_refine_iou=0.95"], frames)[0]._store) == 2
    missed = [BOX] * 3 + [np.zeros((0, 4))] * 3
    _, carried = track(["refine.use=scripted_test", "refine.params.trust_score=0.95"], missed)
    assert [len(t) for t in carried] == [0, 0, 1, 0, 0, 0]  # 0.9 < 0.95: not carried
    # a low score that is not trusted still ends the track (trust and end rules are separate)
    low, _ = track(["refine.use=scripted_test", "refine.params.score=0.1"], missed[:4])
    assert len(low._store) == 0


def test_box_weight_moves_a_track_part_of_the_way_to_its_refined_box():
    missed = [BOX] * 3 + [np.zeros((0, 4))] * 3
    _, full = track(["refine.use=scripted_test"], missed)
    _, half = track(["refine.use=scripted_test", "refine.params.box_weight=0.5"], missed)
    _, none = track(["refine.use=scripted_test", "refine.params.box_weight=0"], missed)
    step = [t[5].boxes[0, 0] - t[3].boxes[0, 0] for t in (full, half, none)]
    assert step[0] > step[1] > step[2] >= 0.0
    # the measurements are 2 px and 1 px right of the prediction: the filter's response is linear in them
    assert step[1] == pytest.approx(step[2] + (step[0] - step[2]) / 2, abs=1e-6)


def test_kill_frames_ends_a_track_after_consecutive_low_scores():
    low = ["refine.use=scripted_test", "refine.params.score=0.1", "refine.params.update_unmatched=false"]
    missed = [BOX] * 3 + [np.zeros((0, 4))] * 3
    assert len(track(low, missed[:4])[0]._store) == 0  # kill_frames 1: the first low unmatched regression
    assert len(track(low + ["refine.params.kill_frames=3"], missed[:4])[0]._store) == 1
    # regressed while lost (max_lost 2): low in frames 4, 5, 6 -> ended in frame 6, not before
    slow = low + ["refine.params.kill_frames=3", "refine.params.max_lost=2"]
    assert len(track(slow, missed[:5])[0]._store) == 1
    assert len(track(slow, missed)[0]._store) == 0
    # matched frames count towards the run (the detection keeps the track alive, not the count)
    seen = [BOX] * 5 + [np.zeros((0, 4))]
    assert len(track(low + ["refine.params.kill_frames=3"], seen)[0]._store) == 0  # runs 1, 2 matched, 3 not
    assert len(track(low + ["refine.params.kill_frames=4"], seen)[0]._store) == 1
    # a high score breaks the run: scores 0.1, 0.9, 0.1, 0.9 never give two low ones in a row
    lost = [BOX] * 3 + [np.zeros((0, 4))] * 4
    alternate = low + ["refine.params.kill_frames=2", "refine.params.max_lost=3"]
    assert len(track(alternate + ["refine.params.schedule=[0.1,0.9,0.1,0.9]"], lost)[0]._store) == 1
    assert len(track(alternate + ["refine.params.schedule=[0.9,0.1,0.1,0.9]"], lost[:6])[0]._store) == 0


def test_the_head_score_of_unmatched_detections_vouches_for_or_vetoes_births():
    """Regress_and_Classify{D_t}: vouch_score lets a detection below the birth score start a track,
    veto_score keeps a sure one from starting one; a matched detection is never asked."""
    registry = build_registry([_Plugin()])
    refine = ["refine.use=scripted_test", "refine.params.trust_score=1"]  # no track box is trusted

    def tracker(overrides):
        return Tracker(ROOT / "pipelines" / "kalman.yaml", frame_size=(640, 480), registry=registry,
                       overrides=["lifecycle.params.min_birth_score=0.6", "detections.min_score=0.1", *overrides])

    def births(overrides, det_score):
        t = tracker(overrides)
        ScriptedRefine.calls = []
        out = [t.update(BOX, np.array([det_score])) for _ in range(4)]
        return [len(t) for t in out], [len(c) for c in ScriptedRefine.calls]

    def tracks_after(overrides, frames):
        """Tracks alive after `frames`, each (boxes, detector scores)."""
        t = tracker([*refine, "refine.params.vouch_score=0.8", *overrides])
        for boxes, scores in frames:
            t.update(boxes, np.array(scores))
        return len(t._store)

    assert births([], 0.3)[0] == [0, 0, 0, 0]  # 0.3 < min_birth_score: never born
    assert births(refine, 0.3) == ([0, 0, 0, 0], [])  # no birth rule: detections are not scored
    counts, calls = births(refine + ["refine.params.vouch_score=0.8"], 0.3)
    assert counts == [0, 0, 1, 1]  # vouched in frame 1, then matched (confirmed by frame 3)
    assert calls == [1, 1]  # frame 1 the free detection; frame 4 the confirmed track; frames 2-3 nothing free
    assert births(refine + ["refine.params.vouch_score=0.95"], 0.3)[0] == [0, 0, 0, 0]  # 0.9 < 0.95
    assert births(refine + ["refine.params.vouch_score=0.9"], 0.3)[0] == [0, 0, 1, 1]  # at the score: vouched
    assert births(refine, 0.9)[0] == [0, 0, 1, 1]
    assert births(refine + ["refine.params.veto_score=0.95"], 0.9)[0] == [0, 0, 0, 0]  # 0.9 < 0.95: vetoed
    assert births(refine + ["refine.params.veto_score=0.5"], 0.9)[0] == [0, 0, 1, 1]
    assert births(refine + ["refine.params.veto_score=0.9"], 0.9)[0] == [0, 0, 1, 1]  # at the score: not vetoed
    # a weak second box on a tracked person (IoU 0.5 with the track) is not vouched for: no duplicate
    second = BOX + [0.0, 33.3, 0.0, 33.3]  # IoU(BOX, second) = 66.7 / 133.3 = 0.5
    tracked = [(BOX, [0.9])] * 3 + [(np.vstack([BOX, second]), [0.9, 0.3])]
    assert tracks_after([], tracked) == 1
    assert tracks_after(["refine.params.vouch_max_iou=1"], tracked) == 2
    # ... nor one beside a stronger box of the same frame (no track yet: both would be born)
    assert tracks_after([], [(np.vstack([BOX, second]), [0.9, 0.3])]) == 1
    assert tracks_after([], [(np.vstack([BOX, BOX + [300.0, 0, 300.0, 0]]), [0.9, 0.3])]) == 2
    # IoU 3000 / 5000 = 0.6 with the stronger box is not above vouch_max_iou 0.6
    assert tracks_after(["refine.params.vouch_max_iou=0.6"], [(np.vstack([BOX, BOX + [10.0, 0, 10.0, 0]]),
                                                               [0.9, 0.3])]) == 2
    # a part of a person (legs: a small box inside theirs, IoU 0.2) passes the IoU test but not the part test
    legs = np.array([[110.0, 160.0, 130.0, 200.0]])
    both = [(np.vstack([BOX, legs]), [0.9, 0.3])]
    assert tracks_after([], both) == 2
    assert tracks_after(["refine.params.vouch_max_cover=0.9"], both) == 1
    half = np.array([[120.0, 160.0, 160.0, 200.0]])  # half its area inside BOX (IoU 0.17)
    assert tracks_after(["refine.params.vouch_max_cover=0.5"], [(np.vstack([BOX, half]), [0.9, 0.3])]) == 2
    assert tracks_after(["refine.params.vouch_max_cover=0.49"], [(np.vstack([BOX, half]), [0.9, 0.3])]) == 1
    # ... inside a track's box too, with no stronger detection in that frame (the IoU 0.2 is too low for
    # the legs to match the track, so they are free)
    aside = [(BOX, [0.9])] * 3 + [(legs, [0.3])]
    assert tracks_after([], aside) == 2
    assert tracks_after(["refine.params.vouch_max_cover=0.9"], aside) == 1


def test_a_refine_stage_scoring_detections_with_a_wrong_shape_is_one_error():
    class Short(ScriptedRefine):
        name = "short_test"

        def refine(self, frame, track_boxes):
            boxes, person = super().refine(frame, track_boxes)
            return boxes, person[:0]

    class Plugin:
        @hookimpl
        def register_stages(self):
            return [Short]

    tracker = Tracker(ROOT / "pipelines" / "kalman.yaml", frame_size=(640, 480), registry=build_registry([Plugin()]),
                      overrides=["refine.use=short_test", "refine.params.veto_score=0.5"])
    with pytest.raises(MifkitError, match=r"refine stage 'short_test' returned boxes \(1, 4\) and scores \(0,\) "
                                          r"for 1 detections"):
        tracker.update(BOX, np.array([0.9]))


def test_refine_none_is_the_default_and_listed_last():
    from mifkit.config import resolve_pipeline

    p = resolve_pipeline(ROOT / "pipelines" / "mift.yaml", build_registry(), [])
    assert p.stages["refine"].name == "none"
    assert list(p.to_dict())[-1] == "refine"


# ----------------------------------------------------------------------------- onnx slot


class ProposalModel(torch.nn.Module):
    """A stand-in two-stage detector: boxes + (1, 0, 1, 0), score = mean brightness of the image."""

    def __init__(self, bad: bool = False) -> None:
        super().__init__()
        self.bad = bad

    def forward(self, image, boxes):
        out = boxes + torch.tensor([1.0, 0.0, 1.0, 0.0])
        score = image.mean() * torch.ones_like(boxes[:, 0])
        return (out[:, :3] if self.bad else out), score


def export(path, bad=False):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(ProposalModel(bad), (torch.zeros(1, 3, 60, 80), torch.zeros(3, 4)), str(path), dynamo=False,
                          input_names=["image", "boxes"], output_names=["refined", "scores"], opset_version=17,
                          dynamic_axes={"image": {2: "h", 3: "w"}, "boxes": {0: "n"}, "refined": {0: "n"},
                                        "scores": {0: "n"}})
    return path


def frame_with(image):
    seq = SequenceInfo("clip", 25.0, 10, image.shape[1], image.shape[0])
    return Frame(1, seq, lambda i: image), seq


def test_onnx_refine_runs_the_model_on_track_boxes(tmp_path):
    model = export(tmp_path / "ok.onnx")
    image = np.full((120, 160, 3), 51, dtype=np.uint8)
    frame, seq = frame_with(image)
    boxes = np.array([[10.0, 10.0, 30.0, 50.0], [50.0, 20.0, 70.0, 80.0]])
    out, scores = OnnxRefine(OnnxRefineParams(model=str(model)), seq).refine(frame, boxes)
    np.testing.assert_allclose(out, boxes + [1, 0, 1, 0], atol=1e-5)
    np.testing.assert_allclose(scores, 0.2, atol=1e-4)  # float32 mean
    half, _ = OnnxRefine(OnnxRefineParams(model=str(model), input_size=[60, 80]), seq).refine(frame, boxes)
    np.testing.assert_allclose(half, boxes + [2, 0, 2, 0], atol=1e-4)  # +1 px at half size is +2 px here


# ----------------------------------------------------------------------------- bad inputs: exit 2, one line


def one_line_error(cli, *args):
    code, _, err = cli(*args)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    return err


def test_bad_inputs_exit_2_on_one_line(cli, tmp_path):
    from helpers import MINI_SEQ

    err = one_line_error(cli, "refine", "eval", "--checkpoint", ROOT / "mifkit" / "weights" / "mifnet_market.pt",
                         "--data", TUD_CAMPUS)
    assert "mifkit-refine-head" in err and "'mifkit-mifnet'" in err
    err = one_line_error(cli, "run", ROOT / "pipelines" / "mift_refine.yaml", "--data", MINI_SEQ, "--out", tmp_path / "o")
    assert "needs images" in err
    bad = export(tmp_path / "bad.onnx", bad=True)
    err = one_line_error(cli, "run", ROOT / "pipelines" / "kalman.yaml", "--set", "refine.use=onnx", "--set",
                         f"refine.params.model={bad}", "--data", TUD_CAMPUS, "--out", tmp_path / "o2")
    assert "bad.onnx" in err and ", 3) and (" in err
    err = one_line_error(cli, "run", ROOT / "pipelines" / "kalman.yaml", "--set", "refine.use=head", "--set",
                         f"refine.params.weights={ROOT / 'mifkit' / 'weights' / 'mifnet_market.pt'}",
                         "--data", TUD_CAMPUS, "--out", tmp_path / "o3")
    assert "mifnet" in err
