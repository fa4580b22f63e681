"""The ``nervecore`` command line: a thin dispatcher over subcommand modules.

Each module in :mod:`nervecore.commands` listed in ``_COMMANDS`` provides
``add_parser(subparsers)`` (which registers its arguments) and ``run(args) -> int``.
Errors a user can fix (bad files, bad options, an unwritable location) are raised as
``ValueError``, ``FileNotFoundError``, ``OSError`` or :class:`UsageError` and printed as one line
with exit code 2; anything else is a bug: one line saying so and where its traceback was written,
exit code 70.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import Optional, Sequence

__all__ = ["main", "UsageError", "say", "warn", "detail", "user_error", "bug_report", "EXIT_BUG"]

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


class _Parser(argparse.ArgumentParser):
    """argparse with the contract's one-line usage errors (exit code 2)."""

    def error(self, message: str):  # noqa: D401 - argparse's hook
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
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


#: Exit codes of every command (``../shared/notes/cli-contract.md``).
EXIT_OK, EXIT_SOME_FAILED, EXIT_USAGE, EXIT_BUG = 0, 1, 2, 70


def user_error(exc: BaseException) -> Optional[str]:
    """The one-line message of an error the user can fix (bad input or usage, a file that cannot
    be written, no memory), or None for anything else - a bug."""
    if isinstance(exc, (UsageError, ValueError, FileNotFoundError, FileExistsError, ImportError)):
        return str(exc)
    if isinstance(exc, MemoryError):
        return f"not enough memory ({exc or 'MemoryError'}); try a smaller input"
    if isinstance(exc, OSError):
        where = f"{exc.filename}: " if exc.filename and str(exc.filename) not in str(exc.strerror or "") else ""
        text = exc.strerror or str(exc)
        return text if where and text.startswith(str(exc.filename)) else f"{where}{text}"
    return None


def bug_report(command: str, exc: BaseException) -> str:
    """Write the traceback of an internal error to a file in the temp folder; the one-line
    message to print (exit code 70)."""
    import tempfile
    import time
    import traceback

    text = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    try:
        fd, path = tempfile.mkstemp(prefix=f"nervecore-bug-{time.strftime('%Y%m%d-%H%M%S')}-", suffix=".txt")
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(f"nervecore {_version()} {command}: {' '.join(sys.argv)}\n\n{text}")
        where = f"full report in {path}"
    except OSError:
        where = "no report could be written"
    return (f"nervecore {command}: internal error (a bug, please report it): "
            f"{type(exc).__name__}: {str(exc)[:200]}; {where}")


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run one command; returns its exit code (0 done, 1 some inputs of a batch failed, 2 bad
    input or usage, 70 an internal error with its traceback written to a report file)."""
    from .atomic import cleanup_on_sigterm

    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return EXIT_USAGE
    try:
        with cleanup_on_sigterm():
            return int(args.run(args) or 0)
    except KeyboardInterrupt:
        print(f"nervecore {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - classified: user errors exit 2, anything else is a bug (70)
        message = user_error(exc)
        if message is None:
            print(bug_report(args.command, exc), file=sys.stderr)
            return EXIT_BUG
        print(f"nervecore {args.command}: error: {message.splitlines()[0] if message else type(exc).__name__}",
              file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
