"""``mifkit reid {train,eval}``.  The top-level CLI calls :func:`register` on its sub-parsers and then
``args.func(args)``; user errors raise :class:`mifkit.errors.MifkitError`."""

from __future__ import annotations

import argparse


def _train(args) -> int:
    from mifkit.reid import train
    return train.run(args)


def _eval(args) -> int:
    from mifkit.reid import evaluate
    return evaluate.run(args)


def register(subparsers) -> None:
    """Add the ``reid`` command (with ``train`` and ``eval``) to an argparse sub-parsers object."""
    from mifkit.reid import evaluate, train

    reid = subparsers.add_parser("reid", help="person re-identification models (train / evaluate)",
                                 description="Train and evaluate the appearance models.")
    sub = reid.add_subparsers(dest="reid_command", metavar="{train,eval}")
    sub.required = True
    p = sub.add_parser("train", help="train the paper's occlusion-aware model",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    train.add_arguments(p)
    p.set_defaults(func=_train)
    p = sub.add_parser("eval", help="rank-1 / mAP / visibility MAE of the paper model and OSNet",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    evaluate.add_arguments(p)
    p.set_defaults(func=_eval)


def main(argv=None) -> int:
    """Stand-alone entry (``python -m mifkit.reid.cli reid train ...``) until the top-level CLI exists."""
    import sys

    from mifkit.errors import MifkitError

    parser = argparse.ArgumentParser(prog="mifkit")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except MifkitError as err:
        print(f"mifkit: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
