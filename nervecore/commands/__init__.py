"""Subcommands of the ``nervecore`` CLI; each module has ``add_parser(subparsers)`` and sets ``run``."""



def tta_option(text):
    """The value of ``--tta K|auto``: ``"auto"`` or an int in 1..48, else a UsageError (exit 2)."""
    from ..cli import UsageError

    if text == "auto":
        return text
    try:
        k = int(text)
    except (TypeError, ValueError):
        k = 0
    if not 1 <= k <= 48:
        raise UsageError(f"--tta must be 'auto' or an int in 1..48 (1 = off), got {text}")
    return k
