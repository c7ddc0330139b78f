"""Model checkpoints of mifkit's own trained models (ReID paper model, refine head): one reader and
one writer, so every kind gets the same atomic write, format check and located errors."""

from __future__ import annotations

import io
from importlib import resources
from pathlib import Path
from typing import Any

from mifkit.errors import MifkitError
from mifkit.io.atomic import atomic_write_bytes


def write_checkpoint(path: str | Path, model: Any, *, fmt: str, version: int, **fields: Any) -> Path:
    """`model`'s config and weights (CPU copies) with its `format`, `version` and the caller's
    `fields` (training arguments, data, history...), saved with torch, atomically."""
    import torch

    payload = {"format": fmt, "version": version, "model_config": model.config.as_dict(),
               "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}, **fields}
    buf = io.BytesIO()
    torch.save(payload, buf)
    return atomic_write_bytes(path, buf.getvalue())


def packaged_weights(name: str):
    """A weights file shipped in `mifkit/weights` (a resource: may live inside a wheel)."""
    return resources.files("mifkit").joinpath("weights").joinpath(name)


def read_checkpoint_file(path: str | Path | None, *, fmt: str, version: int, packaged: str,
                         what: str, made_by: str) -> dict:
    """The checkpoint dict at `path` (None: the packaged `packaged` file), checked to be of format
    `fmt` and no newer than `version`; every problem is a MifkitError naming the file."""
    if path is None:
        ref = packaged_weights(packaged)
        if not ref.is_file():
            raise MifkitError(f"the packaged {what} is missing ({packaged})", file=str(ref))
        with resources.as_file(ref) as real:
            return read_checkpoint_file(real, fmt=fmt, version=version, packaged=packaged, what=what,
                                        made_by=made_by)
    import torch

    p = Path(path)
    if not p.is_file():
        raise MifkitError(f"{what} not found", file=p)
    try:
        ckpt = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a file that is not a checkpoint
        raise MifkitError(f"cannot read {what} ({exc.__class__.__name__})", file=p) from None
    kind = ckpt.get("format") if isinstance(ckpt, dict) else None
    if kind != fmt:
        got = f"a {kind!r} checkpoint" if isinstance(kind, str) else "not a mifkit checkpoint"
        raise MifkitError(f"expected a {fmt} checkpoint (from `{made_by}`), got {got}", file=p)
    if int(ckpt.get("version", 0)) > version:
        raise MifkitError(f"checkpoint version {ckpt.get('version')} is newer than this mifkit ({version})", file=p)
    return ckpt
