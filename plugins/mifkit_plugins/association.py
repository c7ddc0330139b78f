"""Built-in association stages: combine per-pair distances, solve the assignment over candidates."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mifkit.assignment import solve_sparse
from mifkit.geometry import pair_iou
from mifkit.params import param
from mifkit.plugins import hookimpl
from mifkit.stages import AssociationInput, AssociationStage, Matches


@dataclass(frozen=True)
class IoUParams:
    min_iou: float = param(0.3, "pairs whose predicted box overlaps the detection less than this cannot match",
                           ge=0.0, le=1.0)


class IoUAssociation(AssociationStage):
    """SORT-style: cost 1 - IoU between predicted track boxes and detections, one optimal assignment."""

    name = "iou"
    Params = IoUParams

    def associate(self, problem: AssociationInput) -> Matches:
        c = problem.candidates
        iou = pair_iou(problem.track_boxes[c.track_idx], problem.detections.boxes[c.det_idx])
        rows, cols = solve_sparse(c.n_tracks, c.n_dets, c.track_idx, c.det_idx, 1.0 - iou,
                                  1.0 - self.params.min_iou)
        return Matches(rows, cols)


@hookimpl
def register_stages():
    return [IoUAssociation]
