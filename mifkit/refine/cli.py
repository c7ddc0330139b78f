"""``mifkit refine {train,eval}``: registered on the top-level CLI's sub-parsers like ``mifkit reid``."""

from __future__ import annotations

import argparse


def _train(args) -> int:
    from mifkit.refine import train
    return train.run(args)


def _eval(args) -> int:
    from mifkit.refine import evaluate
    return evaluate.run(args)


def register(subparsers) -> None:
    from mifkit.refine import evaluate, train

    refine = subparsers.add_parser("refine", help="the refine stage's box-regression head (train / evaluate)",
                                   description="Train and evaluate the head that regresses tracks' predicted "
                                               "boxes and scores them as person or not (Algorithm 1).")
    sub = refine.add_subparsers(dest="refine_command", metavar="{train,eval}")
    sub.required = True
    p = sub.add_parser("train", help="train the head on jittered gt boxes, with held-out folds",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    train.add_arguments(p)
    p.set_defaults(func=_train)
    p = sub.add_parser("eval", help="IoU before/after regression and person-score AUC per sequence",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    evaluate.add_arguments(p)
    p.set_defaults(func=_eval)
