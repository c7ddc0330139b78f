"""Detector-agnostic thresholds: score scales on ACF-like (0..120) and probability (0..1) scores."""

from __future__ import annotations

import numpy as np
import pytest

from mifkit import Tracker
from mifkit.errors import MifkitError
from mifkit.io.mot import format_results, read_detections, read_seqinfo
from mifkit.scores import AutoScale, RankScale, make_score_scale, scale_for_detector
from tests.helpers import MINI_SEQ, ROOT


def acf_like(n: int, seed: int = 0) -> np.ndarray:
    """Boosting sums like ACF's: mostly small, a long tail up to about 120."""
    rng = np.random.default_rng(seed)
    return np.clip(rng.gamma(1.5, 25.0, n), 0.0, 120.0)


def test_probability_scores_are_used_as_given_and_auto_stays_there():
    scores = np.random.default_rng(1).uniform(0, 1, 500)
    auto = AutoScale()
    for chunk in np.array_split(scores, 50):
        assert auto.normalize(chunk) is chunk
    assert auto.stats() == {"rank_calibrated": 0}
    assert make_score_scale("probability").normalize(scores) is scores


def test_acf_like_scores_are_ranked_so_thresholds_keep_a_share_not_every_box():
    scores = acf_like(4000)
    auto = AutoScale()
    norm = np.concatenate([auto.normalize(c) for c in np.array_split(scores, 100)])
    assert auto.stats() == {"rank_calibrated": 1}
    # as probability thresholds, 0.1 and 0.6 would keep ~every ACF box; ranked, they keep shares
    assert (scores >= 0.1).mean() > 0.99 and (scores >= 0.6).mean() > 0.95
    assert 0.85 < (norm >= 0.1).mean() < 0.95
    assert 0.35 < (norm >= 0.6).mean() < 0.50
    assert ((norm > 0) & (norm <= 1)).all()


def test_rank_scale_ignores_how_the_detector_scales_its_scores():
    scores = acf_like(1000, seed=3)
    a, b = RankScale(), RankScale()
    for chunk in np.array_split(scores, 40):
        np.testing.assert_array_equal(a.normalize(chunk), b.normalize(np.sqrt(chunk) * 7.0 - 3.0))


def test_rank_scale_stops_learning_at_its_bound():
    rank = RankScale(max_samples=100)
    rank.normalize(np.arange(80.0))
    rank.normalize(np.arange(80.0, 160.0))
    assert len(rank.seen) == 100 and rank.seen[-1] == 99.0
    assert rank.normalize(np.array([1e9]))[0] == 1.0


def test_dpm_anchors_reproduce_the_mot17_thresholds_exactly():
    dpm = make_score_scale("dpm")
    np.testing.assert_array_equal(dpm.normalize(np.array([-0.5, 0.0, 0.3])), [0.1, 0.5, 0.6])
    assert dpm.normalize(np.array([-10.0]))[0] == 0.0 and dpm.normalize(np.array([10.0]))[0] == 1.0
    assert scale_for_detector("auto", "DPM") == "dpm"
    assert scale_for_detector("auto", "FRCNN") == "probability"
    assert scale_for_detector("auto", None) == "auto"
    assert scale_for_detector("rank", "DPM") == "rank"  # a declared scale wins


def test_custom_anchors_and_their_validation(tmp_path, cli):
    anchors = make_score_scale("anchors", [[0, 0], [100, 1]])
    np.testing.assert_allclose(anchors.normalize(np.array([25.0, 50.0, 200.0])), [0.25, 0.5, 1.0])
    with pytest.raises(MifkitError, match="needs detections.score_anchors"):
        make_score_scale("anchors")
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"extends: {ROOT / 'pipelines' / 'kalman.yaml'}\n"
                   "detections:\n  score_scale: anchors\n  score_anchors: [[5, 0], [1, 1]]\n")
    code, _, err = cli("show", bad)
    assert code == 2 and "increase in raw score" in err and "bad.yaml:4" in err


def test_tracking_with_acf_like_scores_does_not_depend_on_their_scale():
    """The same boxes with ACF-like scores and with a monotone rescaling of them track identically."""
    seq = read_seqinfo(MINI_SEQ)
    table = read_detections(MINI_SEQ / "det" / "det.txt", seq)
    acf = acf_like(len(table), seed=5)
    outs = []
    for scores in (acf, np.log1p(acf) * 30.0 + 2.0):
        tracker = Tracker("kalman", frame_size=(seq.width, seq.height))
        for f in range(1, seq.length + 1):
            sel = table.frames == f
            tracker.update(table.boxes[sel], scores[sel])
        assert tracker.stats()["detections.rank_calibrated"] == 1
        outs.append(tracker.finish())
    assert len(outs[0]) > 0
    np.testing.assert_array_equal(outs[0][:, :6], outs[1][:, :6])  # same tracks; the raw score column differs
    # and the threshold is applied: kalman's min_score 0.5 keeps about half of the boxes
    every = Tracker("kalman", frame_size=(seq.width, seq.height), score_scale="probability")
    for f in range(1, seq.length + 1):
        sel = table.frames == f
        every.update(table.boxes[sel], acf[sel])
    assert format_results(every.finish()) != format_results(outs[0])
