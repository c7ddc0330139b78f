"""Refine-head checkpoints: a plain dict (``torch.load(..., weights_only=True)``) that rebuilds the
head alone and says how it was trained::

    {"format": "mifkit-refine-head", "version": 1, "model_config": RefineHeadConfig.as_dict(),
     "state_dict": {...}, "train_args": {...}, "data": {"train_sequences", "held_out", ...},
     "history": [...], "held_out_eval": {...}}

Writes are atomic, so an interrupted run never leaves a truncated checkpoint. A ReID (or any
other) checkpoint given where a refine head is expected is refused on one line.
"""

from __future__ import annotations

import io
from importlib import resources
from pathlib import Path

import torch

from mifkit.errors import MifkitError
from mifkit.io.atomic import atomic_write_bytes
from mifkit.refine.head import RefineHead, RefineHeadConfig

FORMAT = "mifkit-refine-head"
VERSION = 1
PACKAGED_HEAD = "refine_head.pt"


def save_checkpoint(path: str | Path, model: RefineHead, *, train_args: dict | None = None,
                    data: dict | None = None, history: list | None = None,
                    held_out_eval: dict | None = None) -> Path:
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "model_config": model.config.as_dict(),
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "train_args": dict(train_args or {}),
        "data": dict(data or {}),
        "history": list(history or []),
        "held_out_eval": dict(held_out_eval or {}),
    }
    buf = io.BytesIO()
    torch.save(payload, buf)
    return atomic_write_bytes(path, buf.getvalue())


def packaged_head_path():
    return resources.files("mifkit").joinpath("weights").joinpath(PACKAGED_HEAD)


def read_checkpoint(path: str | Path | None = None) -> dict:
    """The checkpoint dict (``None``: the head shipped in ``mifkit/weights``)."""
    if path is None:
        ref = packaged_head_path()
        if not ref.is_file():
            raise MifkitError(f"the packaged refine head is missing ({PACKAGED_HEAD})", file=str(ref))
        with resources.as_file(ref) as real:
            return read_checkpoint(real)
    p = Path(path)
    if not p.is_file():
        raise MifkitError("refine checkpoint not found", file=p)
    try:
        ckpt = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a file that is not a checkpoint
        raise MifkitError(f"cannot read refine checkpoint ({exc.__class__.__name__})", file=p) from None
    kind = ckpt.get("format") if isinstance(ckpt, dict) else None
    if kind != FORMAT:
        what = f"a {kind!r} checkpoint" if isinstance(kind, str) else "not a mifkit checkpoint"
        raise MifkitError(f"expected a {FORMAT} checkpoint (from `mifkit refine train`), got {what}", file=p)
    if int(ckpt.get("version", 0)) > VERSION:
        raise MifkitError(f"checkpoint version {ckpt.get('version')} is newer than this mifkit ({VERSION})", file=p)
    return ckpt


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
