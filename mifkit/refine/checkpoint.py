"""Refine-head checkpoints: a plain dict (``torch.load(..., weights_only=True)``) that rebuilds the
head alone and says how it was trained::

    {"format": "mifkit-refine-head", "version": 1, "model_config": RefineHeadConfig.as_dict(),
     "state_dict": {...}, "train_args": {...}, "data": {"train_sequences", "held_out", ...},
     "history": [...], "held_out_eval": {...}}

Writes are atomic, so an interrupted run never leaves a truncated checkpoint. A ReID (or any
other) checkpoint given where a refine head is expected is refused on one line.
"""

from __future__ import annotations

from pathlib import Path

from mifkit.checkpoints import packaged_weights, read_checkpoint_file, write_checkpoint
from mifkit.errors import MifkitError
from mifkit.refine.head import RefineHead, RefineHeadConfig

FORMAT = "mifkit-refine-head"
VERSION = 1
PACKAGED_HEAD = "refine_head.pt"


def save_checkpoint(path: str | Path, model: RefineHead, *, train_args: dict | None = None,
                    data: dict | None = None, history: list | None = None,
                    held_out_eval: dict | None = None) -> Path:
    return write_checkpoint(path, model, fmt=FORMAT, version=VERSION, train_args=dict(train_args or {}),
                            data=dict(data or {}), history=list(history or []),
                            held_out_eval=dict(held_out_eval or {}))


def packaged_head_path():
    return packaged_weights(PACKAGED_HEAD)


def read_checkpoint(path: str | Path | None = None) -> dict:
    """The checkpoint dict (``None``: the head shipped in ``mifkit/weights``)."""
    return read_checkpoint_file(path, fmt=FORMAT, version=VERSION, packaged=PACKAGED_HEAD,
                                what="refine checkpoint", made_by="mifkit refine train")


def load_head(path: str | Path | None = None) -> tuple[RefineHead, dict]:
    """Rebuild the head from a checkpoint alone (strict load, eval mode): ``(model, checkpoint)``."""
    ckpt = read_checkpoint(path)
    try:
        model = RefineHead(RefineHeadConfig.from_dict(ckpt["model_config"]))
        model.load_state_dict(ckpt["state_dict"], strict=True)
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise MifkitError(f"refine checkpoint does not match its own model config "
                          f"({exc.__class__.__name__})", file=str(path or PACKAGED_HEAD)) from None
    return model.eval(), ckpt
