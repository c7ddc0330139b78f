"""The supervision adapter: sv.Detections in, sv.Detections with tracker_id out, same tracking as the Tracker."""

from __future__ import annotations

import numpy as np
import pytest

from mifkit import Tracker
from mifkit.io.mot import read_detections, read_seqinfo
from tests.helpers import MINI_SEQ

sv = pytest.importorskip("supervision")

from mifkit.integrations.supervision import SupervisionTracker  # noqa: E402


def test_same_ids_and_boxes_as_the_tracker_with_extra_fields_carried():
    seq = read_seqinfo(MINI_SEQ)
    table = read_detections(MINI_SEQ / "det" / "det.txt", seq)
    plain = Tracker("kalman", frame_size=(seq.width, seq.height))
    adapted = SupervisionTracker("kalman", frame_size=(seq.width, seq.height))
    n_tracked = 0
    for f in range(1, seq.length + 1):
        sel = table.frames == f
        dets = sv.Detections(xyxy=table.boxes[sel].copy(), confidence=table.scores[sel].copy(),
                             class_id=np.arange(int(sel.sum())))
        out = adapted.update_with_detections(dets)
        ref = plain.update(table.boxes[sel], table.scores[sel])
        np.testing.assert_array_equal(out.tracker_id, ref.ids)
        np.testing.assert_array_equal(out.xyxy, ref.boxes)
        np.testing.assert_array_equal(out.class_id, ref.det_index)  # the input rows travel with the tracks
        n_tracked += len(out)
    assert n_tracked > 100
    np.testing.assert_array_equal(adapted.finish(), plain.finish())


def test_wrong_input_type():
    tracker = SupervisionTracker("kalman", frame_size=(640, 480))
    with pytest.raises(TypeError, match="supervision.Detections"):
        tracker.update_with_detections(np.zeros((1, 4)))
