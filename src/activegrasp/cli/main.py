"""``activegrasp`` command line: dispatch. Each command lives in its own module of this package
(``add_arguments``, ``run`` -> result dict, ``human`` -> text), so a new command is a new file.

Conventions: ``--json`` prints one JSON object (the result summary) as the last line of stdout;
progress bars go to stderr and are quiet when stderr is not a terminal or with ``--quiet``; exit
code 0 on success, 2 on bad input (one-line message), 1 on any other failure (one line; the traceback
with ``ACTIVEGRASP_DEBUG=1``), 130 when interrupted (SIGINT; run the same command again to resume).
Library errors name parameters (``scenes_per_object``); here they are told as flags.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings

from activegrasp.errors import ActiveGraspError, InputError, ParameterError

COMMANDS = ("objects", "collect", "info", "train", "plan", "evaluate", "render", "active", "entropy", "experiment", "screen", "report")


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


def _one_line(text: object) -> str:
    lines = str(text).strip().splitlines()
    return lines[0] if lines else ""


def main(argv: list[str] | None = None) -> int:
    ap, parsers = build_parser()
    args = ap.parse_args(argv)
    mod = _module(args.command)
    debug = bool(os.environ.get("ACTIVEGRASP_DEBUG"))
    from activegrasp.pipeline.executor import install_sigint_handler

    install_sigint_handler()
    cmd = f"activegrasp {args.command}"
    # library warnings (trimesh, torch, numpy) are held back: an error is one line, and a success
    # ends with each distinct warning once
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            result = mod.run(args)
        except InputError as exc:
            print(f"{cmd}: error: {_one_line(message(exc, parsers[args.command]))}", file=sys.stderr)
            return 2
        except ActiveGraspError as exc:
            print(f"{cmd}: failed: {_one_line(exc)}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            print(f"{cmd}: interrupted; run the same command again to resume (exit 130)", file=sys.stderr)
            return 130
        except OSError as exc:  # a path that cannot be read or written: the user's to fix
            if debug:
                raise
            where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
            print(f"{cmd}: error: {where}{_one_line(exc.strerror or exc)}", file=sys.stderr)
            return 2
        except Exception as exc:  # a bug: one line, the traceback on request
            if debug:
                raise
            print(f"{cmd}: failed: internal error ({type(exc).__name__}: {_one_line(exc)}); "
                  "rerun with ACTIVEGRASP_DEBUG=1 for the traceback", file=sys.stderr)
            return 1
    for text in dict.fromkeys(f"{w.category.__name__}: {_one_line(w.message)}" for w in caught):
        print(f"{cmd}: warning: {text}", file=sys.stderr)
    from activegrasp.cli._args import dumps

    try:
        print(dumps(result) if args.json else mod.human(result))
        sys.stdout.flush()
    except BrokenPipeError:  # the reader (``| head``) left: nothing more to say, and no traceback at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0
