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

__all__ = ["main", "UsageError"]

# Subcommand modules, in the order ``--help`` lists them. A module that fails to import
# (an optional dependency missing) is skipped so the rest of the CLI still works.
_COMMANDS = ("demo", "dataset", "train", "extract", "eval")


class UsageError(Exception):
    """A problem with the user's input, reported without a traceback."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nervecore",
        description="Sharp feature curves of CAD point clouds with NerVE.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMANDS:
        try:
            module = importlib.import_module(f"nervecore.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"nervecore.commands.{name}":
                continue  # not written yet
            raise
        module.add_parser(sub)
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
