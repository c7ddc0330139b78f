"""Paper-model checkpoints: a state dict plus everything needed to rebuild the model and trace its training.

A checkpoint is a plain dict (loadable with ``torch.load(..., weights_only=True)``)::

    {"format": "mifkit-mifnet", "version": 1,
     "model_config": MIFNetConfig.as_dict(),      # rebuilds the network, input size included
     "state_dict": {...},
     "train_args": {...},                          # the training flags as given
     "data": {"split_seed", "eval_ids", "eval_pids", "train_classes", ...},
     "epoch": int, "history": [...], "extra": {...}}

Writes are atomic (temporary file + rename), so an interrupted run never leaves a truncated checkpoint.
"""

from __future__ import annotations

from pathlib import Path

from mifkit.checkpoints import packaged_weights, read_checkpoint_file, write_checkpoint
from mifkit.errors import MifkitError
from mifkit.reid.mifnet import MIFNet, MIFNetConfig

FORMAT = "mifkit-mifnet"
VERSION = 1
PACKAGED_MIFNET = "mifnet_market.pt"


def save_checkpoint(path: str | Path, model: MIFNet, *, train_args: dict | None = None, data: dict | None = None,
                    epoch: int | None = None, history: list | None = None, extra: dict | None = None,
                    optimizer_state: dict | None = None) -> Path:
    extras = {} if optimizer_state is None else {"optimizer_state": optimizer_state}
    return write_checkpoint(path, model, fmt=FORMAT, version=VERSION, train_args=dict(train_args or {}),
                            data=dict(data or {}), epoch=epoch, history=list(history or []),
                            extra=dict(extra or {}), **extras)


def packaged_mifnet_path():
    return packaged_weights(PACKAGED_MIFNET)


def read_checkpoint(path: str | Path | None = None) -> dict:
    """Read a checkpoint dict (``None``: the one shipped in ``mifkit/weights``)."""
    return read_checkpoint_file(path, fmt=FORMAT, version=VERSION, packaged=PACKAGED_MIFNET,
                                what="paper-model checkpoint", made_by="mifkit reid train")


def load_mifnet(path: str | Path | None = None) -> tuple[MIFNet, dict]:
    """Rebuild the paper model from a checkpoint alone (strict load, eval mode); returns ``(model, checkpoint)``."""
    ckpt = read_checkpoint(path)
    model = MIFNet(MIFNetConfig.from_dict(ckpt["model_config"]))
    try:
        model.load_state_dict(ckpt["state_dict"], strict=True)
    except RuntimeError as exc:
        raise MifkitError(f"checkpoint does not match its own model config: {exc}", file=str(path)) from exc
    return model.eval(), ckpt
