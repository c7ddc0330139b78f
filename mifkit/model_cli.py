"""The `train` / `eval` command pair of a model package (`mifkit reid`, `mifkit refine`): the package
gives a `train` and an `evaluate` module, each with `add_arguments(parser)` and `run(args) -> int`."""

from __future__ import annotations

import argparse
from types import ModuleType


def register_train_eval(subparsers, name: str, *, help: str, description: str, train: ModuleType,
                        train_help: str, evaluate: ModuleType, eval_help: str) -> None:
    group = subparsers.add_parser(name, help=help, description=description)
    commands = group.add_subparsers(dest=f"{name}_command", metavar="{train,eval}")
    commands.required = True
    for command, module, text in (("train", train, train_help), ("eval", evaluate, eval_help)):
        parser = commands.add_parser(command, help=text, formatter_class=argparse.ArgumentDefaultsHelpFormatter)
        module.add_arguments(parser)
        parser.set_defaults(func=module.run)
