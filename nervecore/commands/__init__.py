"""Subcommands of the ``nervecore`` CLI; each module has ``add_parser(subparsers)`` and sets ``run``."""


def tta_option(text):
    """The value of ``--tta K|auto``: ``"auto"`` or an int in 1..48, else a UsageError (exit 2);
    the range is :func:`nervecore.network.resolve_tta`'s."""
    from ..cli import UsageError
    from ..network import resolve_tta

    value = text if text == "auto" else (int(text) if str(text).lstrip("-").isdigit() else None)
    try:
        resolve_tta(value, 0)
    except ValueError:
        raise UsageError(f"--tta must be 'auto' or an int in 1..48 (1 = off), got {text}") from None
    return value
