"""The ``graspbench`` command line. Each subcommand lives in its own module with an ``add_parser``
function; this module only wires them and turns bad input into a one-line error (exit 2)."""

from __future__ import annotations

import argparse
import difflib
import re
import sys
from collections.abc import Sequence

from graspbench.methods import OptionError, UnknownMethodError
from graspbench.problems import ProblemError
from graspbench.problems.model import one_line

from .commands import (
    bench,
    check_method,
    export_problems,
    listing,
    report,
    reproduce,
    run,
    sets,
    simulate,
    solve,
)
from .errors import UsageError

COMMANDS = (solve, listing, reproduce, check_method, report, run, bench, sets, simulate, export_problems)
EXIT_BAD_INPUT = 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, not argparse's usage block
        raise UsageError(message)


def version() -> str:
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    try:
        return installed("graspbench")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="graspbench", description="Benchmark and comparison suite for grasping-force optimization.")
    parser.add_argument("--version", action="version", version=f"graspbench {version()}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for module in COMMANDS:
        module.add_parser(sub)
    return parser


def _flag_hint(message: str, parser: argparse.ArgumentParser, argv: Sequence[str]) -> str:
    """For an unknown flag, the subcommand's nearest one: 'solve --methods' -> did you mean --method?"""
    found = re.match(r"unrecognized arguments: (\S+)", message)
    if not found or not found.group(1).startswith("--"):
        return ""
    flag = found.group(1).split("=", 1)[0]
    subparsers = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
    command = next((a for a in argv if not a.startswith("-")), None)
    sub = subparsers.choices.get(command) if subparsers is not None and command else None
    if sub is None:
        return ""
    flags = [o for a in sub._actions for o in a.option_strings if o.startswith("--")]
    close = difflib.get_close_matches(flag, flags, n=1, cutoff=0.6)
    return f" (did you mean {close[0]}?)" if close else ""


def _method_hint(message: str) -> str:
    """For an unknown method name, the nearest registered one (the hidden null method is no choice)."""
    found = re.match(r"unknown method '([^']*)'", message)
    if not found:
        return ""
    from graspbench.methods import all_methods

    from .timing import NULL_METHOD

    names = [name for name in all_methods() if name != NULL_METHOD]
    close = difflib.get_close_matches(found.group(1), names, n=1, cutoff=0.5)
    return f"; did you mean {close[0]!r}?" if close else ""


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        return int(args.handler(args) or 0)
    except (UsageError, ProblemError, OptionError, UnknownMethodError) as err:
        message = one_line(str(err))
        message += _flag_hint(message, parser, argv) if isinstance(err, UsageError) else ""
        message += _method_hint(message) if isinstance(err, UnknownMethodError) else ""
        print(f"graspbench: error: {message}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("graspbench: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    # ``python -m graspbench.runners.cli``: run the package's module, so that the error classes the commands
    # raise (imported from ``graspbench.runners.cli``) are the ones caught here.
    from graspbench.runners.cli import main as package_main

    sys.exit(package_main())
