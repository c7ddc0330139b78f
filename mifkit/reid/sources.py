"""Default data locations and the assembly of training / evaluation sample sets from CLI-style options."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from mifkit.errors import MifkitError
from mifkit.reid.data import SampleSet, load_market, load_mot_sequence, market_identities, split_identities

#: Root of the shared data folder: ``../shared/data`` beside the repository (override with ``MIFKIT_DATA``).
DEFAULT_DATA_ROOT = os.environ.get("MIFKIT_DATA", str(Path(__file__).resolve().parents[3] / "shared" / "data"))
#: Training sequences; ``@k`` keeps every k-th frame (the long TUD sequences are thinned by --mot-stride, the few
#: MOT17 frames, the only real visibility labels, are all kept).
DEFAULT_MOT_TRAIN = ("frames/TUD-Campus", "frames/TUD-Stadtmitte", "frames/MOT17-04-FRCNN@1", "frames/MOT17-05-FRCNN@1",
                     "frames/MOT17-09-FRCNN@1", "frames/MOT17-11-FRCNN@1")
DEFAULT_MOT_EVAL = ("frames/MOT17-02-FRCNN", "frames/MOT17-10-FRCNN", "frames/MOT17-13-FRCNN")


def resolve(path: str, root: str | None = None) -> Path:
    p = Path(path)
    if not p.is_absolute() and not p.exists():
        p = Path(root or DEFAULT_DATA_ROOT) / p
    return p


@dataclass
class Split:
    train_pids: list[str]
    eval_pids: list[str]
    seed: int
    num_eval: int

    def as_dict(self) -> dict:
        return {"split_seed": self.seed, "eval_ids": self.num_eval, "eval_pids": list(self.eval_pids),
                "num_train_market_ids": len(self.train_pids)}


def market_split(market_root: str | Path, num_eval: int, seed: int) -> Split:
    train, held = split_identities(market_identities(market_root), num_eval, seed)
    return Split(train, held, seed, num_eval)


def split_stride(spec: str, default: int) -> tuple[str, int]:
    """``path@k`` -> (path, k); a plain path gets ``default``."""
    path, sep, k = str(spec).rpartition("@")
    if sep and k.isdigit() and int(k) >= 1:
        return path, int(k)
    return str(spec), default


def load_mot_many(seqs, stride: int, root: str | None = None) -> SampleSet:
    out = SampleSet()
    seen = set()
    for spec in seqs:
        s, k = split_stride(spec, stride)
        p = resolve(s, root)
        if not p.is_dir():
            raise MifkitError("MOT sequence folder not found", file=p)
        if p.name in seen:
            raise MifkitError("MOT sequence given twice", file=p)
        seen.add(p.name)
        out.extend(load_mot_sequence(p, frame_stride=k))
    return out


def check_disjoint(train_seqs, eval_seqs) -> None:
    a = {Path(split_stride(s, 1)[0]).name for s in train_seqs}
    b = {Path(split_stride(s, 1)[0]).name for s in eval_seqs}
    both = sorted(a & b)
    if both:
        raise MifkitError(f"MOT sequences used for training and evaluation: {', '.join(both)}", key="mot")


def load_market_split(market_root: str | Path, split: Split, part: str) -> SampleSet:
    pids = split.train_pids if part == "train" else split.eval_pids
    return load_market(market_root, pids)
