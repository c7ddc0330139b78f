"""``mifkit reid {train,eval}``.  The top-level CLI calls :func:`register` on its sub-parsers and then
``args.func(args)``; user errors raise :class:`mifkit.errors.MifkitError`."""

from __future__ import annotations


def register(subparsers) -> None:
    """Add the ``reid`` command (with ``train`` and ``eval``) to an argparse sub-parsers object."""
    from mifkit.model_cli import register_train_eval
    from mifkit.reid import evaluate, train

    register_train_eval(
        subparsers, "reid", help="person re-identification models (train / evaluate)",
        description="Train and evaluate the appearance models.",
        train=train, train_help="train the paper's occlusion-aware model",
        evaluate=evaluate, eval_help="rank-1 / mAP / visibility MAE of the paper model and OSNet")
