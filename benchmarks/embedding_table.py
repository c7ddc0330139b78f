"""ReID features remembered per crop, for benchmarks that track the same sequences many times.

OSNet's feature of a detection depends only on the frame and the box (the extractor gives the same
bytes for a crop alone or in a batch), so a grid of pipeline settings needs each crop embedded once:
`install_embedding_table()` wraps the ReID stages' `embed` with a table keyed by (sequence, frame,
box) for the rest of the process. Only crops not seen before reach the model.
"""
from __future__ import annotations

import numpy as np

import mifkit_plugins.reid as reid
from mifkit.stages import Detections, Embeddings


def install_embedding_table() -> None:
    table: dict[tuple, tuple] = {}
    compute = reid._ExtractorReID.embed

    def embed(self, frame, detections):
        keys = [(frame.sequence.name, frame.index, b.tobytes()) for b in np.ascontiguousarray(detections.boxes)]
        todo = [i for i, k in enumerate(keys) if k not in table]
        if todo:
            e = compute(self, frame, Detections(detections.boxes[todo], detections.scores[todo]))
            for j, i in enumerate(todo):
                table[keys[i]] = (e.features[j].copy(), None if e.visibility is None else e.visibility[j].copy())
            self.crops -= len(todo)  # compute counted them; counted below with the rest
        self.crops += len(keys)
        rows = [table[k] for k in keys]
        feats = np.stack([r[0] for r in rows]) if rows else np.zeros((0, 512), np.float32)
        vis = None if not rows or rows[0][1] is None else np.stack([r[1] for r in rows])
        return Embeddings(feats, vis)

    reid._ExtractorReID.embed = embed
