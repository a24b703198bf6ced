"""``activegrasp`` command line: dispatch. Each command lives in its own module of this package
(``add_arguments``, ``run`` -> result dict, ``human`` -> text), so a new command is a new file.

Conventions: ``--json`` prints one JSON object (the result summary) as the last line of stdout;
progress bars go to stderr and are quiet when stderr is not a terminal or with ``--quiet``; exit
code 0 on success, 2 on bad input (one-line message), 1 on any other failure, 130 when interrupted.
Library errors name parameters (``scenes_per_object``); here they are told as flags.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from activegrasp.errors import ActiveGraspError, InputError, ParameterError

COMMANDS = ("objects", "collect", "info", "train", "plan", "evaluate", "render", "active", "entropy", "experiment", "report")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def _module(name: str):
    return importlib.import_module(f"activegrasp.cli.{name}")


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, argparse.ArgumentParser]]:
    ap = _Parser(prog="activegrasp", description="Multi-fingered active grasp learning in MuJoCo simulation.")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)
    parsers = {}
    for name in COMMANDS:
        mod = _module(name)
        parsers[name] = sub.add_parser(name, help=mod.HELP)
        mod.add_arguments(parsers[name])
    return ap, parsers


def flag_for(parser: argparse.ArgumentParser, param: str) -> str:
    """The command-line flag of a library parameter (``scenes_per_object`` -> ``--scenes-per-object``)."""
    for action in parser._actions:
        if action.dest == param and action.option_strings:
            return max(action.option_strings, key=len)
    return param


def message(exc: InputError, parser: argparse.ArgumentParser) -> str:
    if isinstance(exc, ParameterError):
        return f"{flag_for(parser, exc.param)} {exc.problem}"
    return str(exc)


def main(argv: list[str] | None = None) -> int:
    ap, parsers = build_parser()
    args = ap.parse_args(argv)
    mod = _module(args.command)
    try:
        result = mod.run(args)
    except InputError as exc:
        print(f"activegrasp {args.command}: error: {message(exc, parsers[args.command])}", file=sys.stderr)
        return 2
    except ActiveGraspError as exc:
        print(f"activegrasp {args.command}: failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"activegrasp {args.command}: interrupted; run the same command again to resume", file=sys.stderr)
        return 130
    from activegrasp.cli._args import dumps

    try:
        print(dumps(result) if args.json else mod.human(result))
        sys.stdout.flush()
    except BrokenPipeError:  # the reader (``| head``) left: nothing more to say, and no traceback at exit
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0
