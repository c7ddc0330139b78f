"""Per-frame CLEAR events (false positives, missed gt boxes, identity switches), TrackEval's way.

`mifkit eval` reports how many FP, FN and IDSW a result has; this module says *where* they are, so
`mifkit render --events` can draw them and `mifkit report` can show identity-switch crops. The
data goes through TrackEval's own `MotChallenge2DBox` reader and preprocessing (distractor-matched
tracker boxes removed, ignored and non-pedestrian gt dropped, MOT15 rules for MOT15 sequences), set
up by `mifkit.evaluation` exactly as `mifkit eval` sets it up; the matching is CLEAR's: Hungarian
at IoU >= 0.5, preferring to continue the previous frame's gt-to-track match, an identity switch
when a gt is matched to another track than the last one it was matched to (any number of frames
back). So the totals here equal `mifkit eval`'s FP, FN and IDSW (tests check it on real results).

To map TrackEval's relabelled ids back to the file's, the raw boxes get one extra column holding
their row index before preprocessing; the preprocessing only selects rows, so the column survives
and names the original row (and id) of every box that is kept.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from mifkit.errors import MifkitError

__all__ = ["SequenceEvents", "clear_events"]

_EPS = np.finfo("float").eps
THRESHOLD = 0.5  # CLEAR's IoU threshold, as `mifkit eval` configures it


@dataclass
class SequenceEvents:
    """CLEAR events of one sequence. Boxes are x1, y1, x2, y2 pixels; frames are 1-based.

    `false_positives`: (K, 6) frame, track id, box.  `misses`: (M, 6) frame, gt id, box.
    `switches`: (S, 13) frame, gt id, old track id, new track id, new box (4), the frame the gt
    was last matched (to the old id) and the old id's box there (4 columns)."""

    name: str
    length: int
    false_positives: np.ndarray
    misses: np.ndarray
    switches: np.ndarray
    true_positives: int

    @property
    def totals(self) -> dict[str, int]:
        return {"TP": self.true_positives, "FP": len(self.false_positives), "FN": len(self.misses),
                "IDSW": len(self.switches)}


def clear_events(results_dir: Path, gt_dir: Path, *, sequences: list[str] | None = None,
                 result_files: dict[str, Path] | None = None) -> dict[str, SequenceEvents]:
    """Events of every sequence with gt under `gt_dir` (or only `sequences`).

    Result files are `results_dir/<sequence>.txt`, or given per sequence in `result_files`
    (e.g. a file named otherwise). Raises MifkitError for missing or malformed input."""
    from mifkit import evaluation as ev

    gt_dir = Path(gt_dir).absolute()
    seqs = ev._select(ev._find_sequences(gt_dir), sequences, gt_dir)
    files = {s.name: Path(result_files[s.name]) if result_files and s.name in result_files
             else ev._result_file(Path(results_dir), s) for s in seqs}
    missing = [name for name, p in files.items() if p is None or not p.is_file()]
    if missing:
        raise MifkitError(f"result file not found (expected {missing[0]}.txt)", file=results_dir)
    trackeval = ev._trackeval()
    out: dict[str, SequenceEvents] = {}
    with tempfile.TemporaryDirectory(prefix="mifkit-events-") as tmp:
        for seq in seqs:
            root = Path(tmp) / seq.name
            data_dir = root / "trackers" / ev.TRACKER_NAME / "data"
            data_dir.mkdir(parents=True)
            result = files[seq.name]
            assert result is not None  # missing files were refused above
            (data_dir / f"{seq.name}.txt").write_text(ev._normalised_results(result, seq), encoding="utf-8")
            config = ev._dataset_config(root, [seq], seq.folder.parent)
            with ev._quiet():
                try:
                    dataset = trackeval.datasets.MotChallenge2DBox(config)
                    raw = dataset.get_raw_seq_data(ev.TRACKER_NAME, seq.name)
                    _tag_rows(raw)
                    data = dataset.get_preprocessed_seq_data(raw, ev.PEDESTRIAN)
                except trackeval.utils.TrackEvalException as err:
                    failed: Exception | None = err
                else:
                    failed = None
            if failed is not None:
                raise MifkitError(f"TrackEval ({seq.benchmark}) rejected the input: {failed}", file=seq.folder)
            out[seq.name] = _match(seq.name, raw, data)
    return out


def _tag_rows(raw: dict) -> None:
    """Append each box's row index within its frame as a fifth column (survives preprocessing)."""
    for key in ("gt_dets", "tracker_dets"):
        for t, dets in enumerate(raw[key]):
            dets = np.asarray(dets, dtype=np.float64).reshape(-1, 4)
            raw[key][t] = np.hstack([dets, np.arange(len(dets), dtype=np.float64)[:, None]])


def _tlbr(xywh: np.ndarray) -> np.ndarray:
    out = np.asarray(xywh[:, :4], dtype=np.float64).copy()
    out[:, 2:4] += out[:, 0:2]
    return out


def _match(name: str, raw: dict, data: dict) -> SequenceEvents:
    """CLEAR's per-frame matching (trackeval.metrics.CLEAR.eval_sequence), recording each event."""
    n_gt = int(data["num_gt_ids"])
    prev_tracker = np.full(n_gt, np.nan)      # last track matched to each gt (scores IDSW)
    prev_step_tracker = np.full(n_gt, np.nan)  # track matched in the previous frame (matching bonus)
    last_frame = np.zeros(n_gt, dtype=np.int64)
    last_box = np.zeros((n_gt, 4))
    id_of: dict[int, int] = {}  # TrackEval's tracker id -> the file's id
    fps, misses, switches = [], [], []
    tp = 0
    for t in range(int(data["num_timesteps"])):
        frame = t + 1
        gt_ids = np.asarray(data["gt_ids"][t], dtype=np.int64)
        tr_ids = np.asarray(data["tracker_ids"][t], dtype=np.int64)
        gt_dets = np.asarray(data["gt_dets"][t]).reshape(-1, 5)
        tr_dets = np.asarray(data["tracker_dets"][t]).reshape(-1, 5)
        gt_orig = np.asarray(raw["gt_ids"][t])[gt_dets[:, 4].astype(np.int64)]
        tr_orig = np.asarray(raw["tracker_ids"][t])[tr_dets[:, 4].astype(np.int64)]
        id_of.update(zip(tr_ids.tolist(), tr_orig.tolist()))
        gt_boxes, tr_boxes = _tlbr(gt_dets), _tlbr(tr_dets)
        if len(gt_ids) == 0 or len(tr_ids) == 0:
            if len(tr_ids):
                fps.append(np.column_stack([np.full(len(tr_ids), frame), tr_orig, tr_boxes]))
            if len(gt_ids):
                misses.append(np.column_stack([np.full(len(gt_ids), frame), gt_orig, gt_boxes]))
            continue
        similarity = np.asarray(data["similarity_scores"][t])
        score = 1000.0 * (tr_ids[None, :] == prev_step_tracker[gt_ids][:, None]) + similarity
        score[similarity < THRESHOLD - _EPS] = 0
        rows, cols = linear_sum_assignment(-score)
        keep = score[rows, cols] > 0 + _EPS
        rows, cols = rows[keep], cols[keep]
        matched_gt, matched_tr = gt_ids[rows], tr_ids[cols]
        before = prev_tracker[matched_gt]
        is_switch = ~np.isnan(before) & (matched_tr != before)
        for r, c, g, old in zip(rows[is_switch], cols[is_switch], matched_gt[is_switch], before[is_switch]):
            switches.append(np.concatenate([[frame, gt_orig[r], id_of[int(old)], tr_orig[c]], tr_boxes[c],
                                            [last_frame[g]], last_box[g]])[None, :])
        prev_tracker[matched_gt] = matched_tr
        prev_step_tracker[:] = np.nan
        prev_step_tracker[matched_gt] = matched_tr
        last_frame[matched_gt] = frame
        last_box[matched_gt] = tr_boxes[cols]
        tp += len(rows)
        unmatched_tr = np.setdiff1d(np.arange(len(tr_ids)), cols)
        unmatched_gt = np.setdiff1d(np.arange(len(gt_ids)), rows)
        if len(unmatched_tr):
            fps.append(np.column_stack([np.full(len(unmatched_tr), frame), tr_orig[unmatched_tr],
                                        tr_boxes[unmatched_tr]]))
        if len(unmatched_gt):
            misses.append(np.column_stack([np.full(len(unmatched_gt), frame), gt_orig[unmatched_gt],
                                           gt_boxes[unmatched_gt]]))

    def stack(parts: list, width: int) -> np.ndarray:
        return np.concatenate(parts).astype(np.float64) if parts else np.zeros((0, width))

    return SequenceEvents(name, int(data["num_timesteps"]), stack(fps, 6), stack(misses, 6),
                          stack(switches, 13), tp)
