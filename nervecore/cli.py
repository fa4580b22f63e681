"""The ``nervecore`` command line: a thin dispatcher over subcommand modules.

Each module in :mod:`nervecore.commands` listed in ``_COMMANDS`` provides
``add_parser(subparsers)`` (which registers its arguments) and ``run(args) -> int``.
Errors a user can fix (bad files, bad options) are raised as ``ValueError``,
``FileNotFoundError`` or :class:`UsageError` and printed as one line with exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Optional, Sequence

__all__ = ["main", "UsageError", "say", "warn", "detail"]

# Subcommand modules, in the order ``--help`` lists them. A module that fails to import
# (an optional dependency missing) is skipped so the rest of the CLI still works.
_COMMANDS = ("demo", "dataset", "train", "extract", "eval")


class UsageError(Exception):
    """A problem with the user's input, reported without a traceback."""


def _verbosity(args) -> int:
    """-1 with -q, 1 with -v, else 0."""
    return -1 if getattr(args, "quiet", False) else (1 if getattr(args, "verbose", False) else 0)


def say(args, message: str) -> None:
    """Progress for the user, on stderr; silenced by ``-q``."""
    if _verbosity(args) >= 0:
        print(message, file=sys.stderr, flush=True)


def warn(args, message: str) -> None:
    """A warning on stderr (``nervecore CMD: warning: ...``); silenced by ``-q``."""
    if _verbosity(args) >= 0:
        print(f"nervecore {getattr(args, 'command', '')}: warning: {message}", file=sys.stderr, flush=True)


def detail(args, message: str) -> None:
    """Timings and other detail, on stderr, only with ``-v``."""
    if _verbosity(args) > 0:
        print(message, file=sys.stderr, flush=True)


def _add_verbosity(parser: argparse.ArgumentParser) -> None:
    """-q/--quiet and -v/--verbose on every (sub)command, keeping a command's own --quiet."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                _add_verbosity(child)
    have = parser._option_string_actions
    if "--quiet" in have and "-q" not in have:
        have["-q"] = have["--quiet"]
        have["--quiet"].option_strings.insert(0, "-q")
    elif "-q" not in have:
        parser.add_argument("-q", "--quiet", action="store_true", help="no progress or warnings on stderr")
    if "-v" not in have and "--verbose" not in have:
        parser.add_argument("-v", "--verbose", action="store_true", help="also print timings on stderr")


def _version() -> str:
    from . import __version__

    return f"nervecore {__version__}"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nervecore",
        description="Sharp feature curves of CAD point clouds with NerVE.",
    )
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMANDS:
        try:
            module = importlib.import_module(f"nervecore.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"nervecore.commands.{name}":
                continue  # not written yet
            raise
        module.add_parser(sub)
    for child in sub.choices.values():
        _add_verbosity(child)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    try:
        return int(args.run(args) or 0)
    except (UsageError, ValueError, FileNotFoundError, ImportError) as exc:
        print(f"nervecore {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"nervecore {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
