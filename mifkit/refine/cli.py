"""``mifkit refine {train,eval}``: registered on the top-level CLI's sub-parsers like ``mifkit reid``."""

from __future__ import annotations


def register(subparsers) -> None:
    from mifkit.model_cli import register_train_eval
    from mifkit.refine import evaluate, train

    register_train_eval(
        subparsers, "refine", help="the refine stage's box-regression head (train / evaluate)",
        description="Train and evaluate the head that regresses tracks' predicted boxes and scores them as "
                    "person or not (Algorithm 1).",
        train=train, train_help="train the head on jittered gt boxes, with held-out folds",
        evaluate=evaluate, eval_help="IoU before/after regression and person-score AUC per sequence")
