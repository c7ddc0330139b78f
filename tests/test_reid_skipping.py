"""ReID only where association is ambiguous: the ambiguity rule, NaN appearance distances in `mift`,
the tracker's partial embeddings and counters, and the image loader's one-frame prefetch."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import TUD_CAMPUS
from mifkit.association_rounds import close_rivals
from mifkit.stages import AssociationInput, Candidates, Detections, TrackView
from mifkit_plugins.association_appearance import MiftAssociation, MiftParams


def test_close_rivals_marks_only_contested_groups():
    group = np.array([0, 0, 1, 1, 2, 3, 3, 3])
    cost = np.array([0.1, 0.2, 0.1, 0.9, 0.5, 0.4, 0.45, 0.9])
    got = close_rivals(group, cost, 0.2)
    # group 0: rivals 0.1 / 0.2 -> both; group 1: clear best; group 2: alone; group 3: 0.4 / 0.45, not 0.9
    assert got.tolist() == [True, True, False, False, False, True, True, False]
    assert not close_rivals(group, cost, 0.0).any()
    assert close_rivals(np.array([4]), np.array([0.3]), 1.0).tolist() == [False]


def _problem(track_boxes, det_boxes, tsu, appearance=None):
    n_t, n_d = len(track_boxes), len(det_boxes)
    tracks = TrackView(np.arange(1, n_t + 1), np.full(n_t, 5), np.full(n_t, 6), np.asarray(tsu),
                       np.ones(n_t, dtype=np.int64))
    dets = Detections(np.asarray(det_boxes, float), np.ones(n_d))
    return AssociationInput(7, tracks, np.asarray(track_boxes, float), dets, Candidates.dense(n_t, n_d), None, 4,
                            appearance)


A = [100.0, 100.0, 150.0, 250.0]
B = [400.0, 100.0, 450.0, 250.0]
NEAR_A = [102.0, 101.0, 152.0, 251.0]


def test_needs_appearance_one_clear_candidate_is_skipped_two_close_ones_are_not():
    stage = MiftAssociation(MiftParams(embed_margin=0.3), None)
    # two tracks far apart, each with its own detection: nothing to disambiguate
    assert stage.needs_appearance(_problem([A, B], [NEAR_A, B], [1, 1])).tolist() == [False, False]
    # two tracks on nearly the same box and one detection: both are plausible at close costs
    assert stage.needs_appearance(_problem([A, NEAR_A], [A], [1, 1])).tolist() == [True]
    # one track and two detections on it: both are embedded
    assert stage.needs_appearance(_problem([A], [A, NEAR_A], [1])).tolist() == [True, True]
    # a detection whose only candidate is a lost track: appearance decides a re-identification
    assert stage.needs_appearance(_problem([A], [NEAR_A], [20])).tolist() == [True]
    # no candidate at all (a birth, if any) is embedded when the track is made, not here
    prob = _problem([A], [B], [1])
    assert stage.needs_appearance(prob).tolist() == [True]  # high-score, not settled by a tracked track
    low = AssociationInput(prob.frame, prob.tracks, prob.track_boxes, Detections(prob.detections.boxes,
                           np.array([0.1])), prob.candidates, None, 4, None)
    assert MiftAssociation(MiftParams(embed_margin=0.3, high_score=0.5), None).needs_appearance(low).tolist() \
        == [False]  # a low-score detection only meets IoU (round 2)
    assert MiftAssociation(MiftParams(), None).needs_appearance(_problem([A], [A], [1])) is None


def test_mift_matches_unembedded_pairs_by_motion_and_gates_the_embedded():
    stage = MiftAssociation(MiftParams(appearance_gate=0.25), None)
    # pair (0, 0) not embedded (NaN): matched by IoU; pair (1, 1) embedded and far in appearance: gated
    prob = _problem([A, B], [NEAR_A, B], [1, 1], np.array([np.nan, 1.0, 1.0, 0.9]))
    m = stage.associate(prob)
    assert list(zip(m.track_idx.tolist(), m.det_idx.tolist())) == [(0, 0)]


def test_tracker_embeds_only_what_mift_asks_and_counts_it(tmp_path):
    from mifkit.io.mot import ImageLoader, read_detections, read_seqinfo
    from mifkit.tracker import Tracker

    seq = read_seqinfo(TUD_CAMPUS)
    table = read_detections(TUD_CAMPUS / "det" / "det.txt", seq)
    loader = ImageLoader(seq)
    runs = {}
    for margin in (None, 0.2):
        tracker = Tracker("mift", frame_size=(seq.width, seq.height), fps=seq.frame_rate,
                          overrides=["reid.params.num_threads=1", f"association.params.embed_margin={margin}"
                                     if margin is not None else "association.params.embed_margin=null"])
        for f in range(1, 16):
            rows = table.frames == f
            tracker.update(table.boxes[rows], table.scores[rows], image=lambda f=f: loader(f))
        runs[margin] = (tracker.stats(), tracker.finish())
    loader.close()
    everything, skipping = runs[None][0], runs[0.2][0]
    assert everything["reid.crops_skipped"] == 0
    assert everything["reid.crops_computed"] == everything["reid.crops"]
    assert 0 < skipping["reid.crops_computed"] < everything["reid.crops_computed"]
    assert skipping["reid.crops_computed"] + skipping["reid.crops_skipped"] == everything["reid.crops_computed"]
    assert skipping["reid.crops"] == skipping["reid.crops_computed"]  # the stage saw only those crops
    assert len(runs[0.2][1]) > 0


def test_image_loader_prefetches_the_next_frame_and_gives_the_same_pixels():
    import cv2

    from mifkit.io.mot import ImageLoader, read_seqinfo

    seq = read_seqinfo(TUD_CAMPUS)
    loader = ImageLoader(seq)
    first = loader(1)
    assert loader._next is not None and loader._next[0] == 2  # frame 2 is being decoded
    for f in (2, 3, 7, 6):  # in order (prefetched) and out of order (decoded on the spot)
        np.testing.assert_array_equal(loader(f), cv2.imread(str(seq.image_dir / f"{f:06d}.jpg")))
    assert first.shape == (seq.height, seq.width, 3)
    loader.close()
    assert loader._pool is None
    plain = ImageLoader(seq, prefetch=False)
    plain(1)
    assert plain._next is None and plain._pool is None


def test_image_loader_reports_a_missing_prefetched_frame_when_it_is_asked_for(tmp_path):
    import shutil

    from mifkit.errors import MifkitError
    from mifkit.io.mot import ImageLoader, read_seqinfo

    seq_dir = tmp_path / "TUD-Campus"
    shutil.copytree(TUD_CAMPUS, seq_dir)
    (seq_dir / "img1" / "000002.jpg").unlink()
    loader = ImageLoader(read_seqinfo(seq_dir))
    loader(1)
    with pytest.raises(MifkitError, match="cannot read image for frame 2"):
        loader(2)
    loader.close()
