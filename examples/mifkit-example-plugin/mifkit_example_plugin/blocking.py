"""`radius` blocking: candidate pairs from the distance between box centres.

A detection can only match a track whose predicted box centre lies within `k` box heights of the
detection's centre. Scaling the radius with the track's height makes the gate perspective-aware
(near pedestrians are tall and move many pixels per frame, far ones are small and move little),
and it removes most impossible pairs before the motion and appearance distances are computed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mifkit.params import param
from mifkit.stages import BlockingStage, Candidates, Detections, Frame


@dataclass(frozen=True)
class RadiusParams:
    k: float = param(1.0, "a detection is a candidate of a track when the centre distance is below k times "
                          "the track's predicted box height", gt=0.0)
    min_radius: float = param(0.0, "lower bound of the radius in pixels, so that tiny or degenerate track "
                                   "boxes still have candidates", ge=0.0)


class RadiusBlocking(BlockingStage):
    """Candidates within k track-box heights of the track's centre (centre-to-centre distance)."""

    name = "radius"
    Params = RadiusParams

    def candidates(self, track_boxes: np.ndarray, detections: Detections, frame: Frame) -> Candidates:
        return radius_candidates(track_boxes, detections.boxes, self.params.k, self.params.min_radius)


def radius_candidates(track_boxes: np.ndarray, det_boxes: np.ndarray, k: float,
                      min_radius: float = 0.0) -> Candidates:
    """Pairs (t, d) with |centre_t - centre_d| < max(k * height_t, min_radius), sorted by (t, d)."""
    n_tracks, n_dets = track_boxes.shape[0], det_boxes.shape[0]
    if n_tracks == 0 or n_dets == 0:
        empty = np.zeros(0, dtype=np.intp)
        return Candidates(empty, empty.copy(), n_tracks, n_dets)
    tc = 0.5 * (track_boxes[:, 0:2] + track_boxes[:, 2:4])  # (T, 2)
    dc = 0.5 * (det_boxes[:, 0:2] + det_boxes[:, 2:4])  # (D, 2)
    radius = np.maximum(k * (track_boxes[:, 3] - track_boxes[:, 1]), min_radius)  # (T,)
    diff = tc[:, None, :] - dc[None, :, :]  # (T, D, 2)
    dist2 = np.einsum("tdc,tdc->td", diff, diff)
    # Compare squared distances; a non-positive radius (degenerate box, min_radius 0) admits nothing.
    inside = (dist2 < (radius * radius)[:, None]) & (radius > 0)[:, None]
    # np.nonzero walks a C-ordered matrix row by row: the pairs come out sorted by (track, det).
    t_idx, d_idx = np.nonzero(inside)
    return Candidates(t_idx.astype(np.intp, copy=False), d_idx.astype(np.intp, copy=False), n_tracks, n_dets)
