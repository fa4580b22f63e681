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


def add_cloud_reading_options(p) -> None:
    """``--no-cloud-check`` and ``--no-crease-recovery``, the switches of the two steps that read
    the point cloud (``nervecore extract`` and ``nervecore eval`` take both; see
    :func:`switched_off`)."""
    p.add_argument("--no-cloud-check", dest="cloud_check", action="store_false",
                   help="keep every fitted curve and refine the graph by its own rules (by default a curve lying "
                        "on a flat surface with no crease within 2 cube edges of it, or along a blend, is dropped with "
                        "its edges of the written PWL graph, and the refinement's joins and merges read the cloud "
                        "too: nervecore.fitting.cloud_check)")
    p.add_argument("--no-crease-recovery", dest="crease_recovery", action="store_false",
                   help="occupy only the cubes the network is sure of (by default cubes of occupancy 0.3-0.5 "
                        "whose points read as a crease are kept too: nervecore.network.recovery)")


def switched_off(enabled: bool):
    """The options of a step a switch turned off (``{"enabled": False}``), or None: its defaults."""
    return None if enabled else {"enabled": False}
