"""Subcommands of the ``nervecore`` CLI; each module has ``add_parser(subparsers)`` and sets ``run``."""
