"""`mifkit` command line. Exit 0 on success, 2 on a user error (one line, no traceback)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from mifkit import __version__
from mifkit.errors import MifkitError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's own usage errors are user errors too: exit 2
        raise MifkitError(message, key=self.prog)


def _registry():
    from mifkit.plugins import build_registry

    return build_registry()


def cmd_stages(args) -> int:
    from mifkit.params import describe

    registry = _registry()
    for entry in registry.entries():
        if args.kind and entry.kind != args.kind:
            continue
        print(f"{entry.kind}/{entry.name}  [{entry.provider}]  {entry.cls.summary()}")
        for info in describe(entry.cls.Params):
            print(f"    {info.name}: {info.type_name} = {json.dumps(info.default)}  -- {info.doc}")
    return 0


def cmd_show(args) -> int:
    from mifkit.config import resolve_pipeline

    pipeline = resolve_pipeline(args.pipeline, _registry(), args.set)
    print(f"# resolved from {args.pipeline}" + (f" with --set {' '.join(args.set)}" if args.set else ""))
    for kind, spec in pipeline.stages.items():
        print(f"# {kind}: {spec.name} from {spec.provider}")
    sys.stdout.write(pipeline.to_yaml())
    return 0


def cmd_run(args) -> int:
    from mifkit.config import resolve_pipeline
    from mifkit.runner import RunOptions, run, timing_table

    registry = _registry()
    pipeline = resolve_pipeline(args.pipeline, registry, args.set)
    if args.camera_motion is not None and not Path(args.camera_motion).is_dir():
        raise MifkitError("camera-motion folder not found", file=args.camera_motion, key="--camera-motion")
    options = RunOptions(camera_motion_dir=Path(args.camera_motion) if args.camera_motion else None,
                         progress=not args.quiet)
    results = run(pipeline, registry, Path(args.data), Path(args.out), options, jobs=args.jobs, overrides=args.set)
    print(f"{pipeline.name}: {len(results)} sequence(s) -> {args.out}")
    print(timing_table(results))
    stats: dict[str, float] = {}
    for r in results:
        for k, v in r.stats.items():
            stats[k] = stats.get(k, 0) + v
    for k in sorted(stats):
        print(f"{k}: {stats[k]}")
    return 0


def cmd_eval(args) -> int:
    from mifkit.evaluation import evaluate, format_table, write_json

    results = evaluate(Path(args.results), Path(args.gt), jobs=args.jobs)
    print(format_table(results))
    if args.json:
        write_json(results, Path(args.json))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mifkit", description=__doc__)
    parser.add_argument("--version", action="version", version=f"mifkit {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("run", help="track every sequence of a folder with a pipeline")
    p.add_argument("pipeline", help="pipeline YAML")
    p.add_argument("--data", required=True, help="one MOTChallenge sequence folder or a folder of them")
    p.add_argument("--out", required=True, help="folder for <sequence>.txt result files")
    p.add_argument("--camera-motion", help="folder of per-frame camera-motion files (GMC-<seq>.txt); "
                                           "read when present, written as a cache when computed")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a pipeline key, e.g. motion.params.alpha=1.3 (repeatable)")
    p.add_argument("--jobs", type=int, default=1, help="sequences tracked in parallel")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("eval", help="score result files with TrackEval (HOTA, CLEAR, Identity)")
    p.add_argument("results", help="folder of <sequence>.txt result files")
    p.add_argument("--gt", required=True, help="sequence folder or folder of sequences with gt/gt.txt")
    p.add_argument("--json", help="write the figures to this JSON file")
    p.add_argument("--jobs", type=int, default=1)
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("stages", help="list every registered stage with its parameters")
    p.add_argument("--kind", help="only this kind")
    p.set_defaults(func=cmd_stages)

    p = sub.add_parser("show", help="print the fully resolved pipeline")
    p.add_argument("pipeline")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.set_defaults(func=cmd_show)

    _optional_commands(sub)
    return parser


def _optional_commands(sub) -> None:
    """Commands that live in their own modules register themselves here."""
    for module_name in ("mifkit.ablate", "mifkit.reid.cli"):
        try:
            module = __import__(module_name, fromlist=["register"])
        except ModuleNotFoundError as err:
            if err.name and module_name.startswith(err.name):
                continue
            raise
        module.register(sub)


def main(argv: list[str] | None = None) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        return int(args.func(args) or 0)
    except MifkitError as err:
        print(f"mifkit: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mifkit: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
