"""Option dictionaries with defaults: one check of the keys for every stage that takes them."""

from __future__ import annotations

from typing import Mapping, Optional

__all__ = ["with_defaults"]


def with_defaults(defaults: Mapping[str, object], options: Optional[Mapping[str, object]], what: str) -> dict:
    """``defaults`` overridden by ``options``; a one-line ValueError naming ``what`` and the
    unknown keys (with the known ones) when ``options`` holds keys ``defaults`` lacks."""
    options = dict(options or {})
    unknown = sorted(set(options) - set(defaults))
    if unknown:
        raise ValueError(f"{what}: unknown option(s) {', '.join(unknown)}; known: {', '.join(sorted(defaults))}")
    return {**defaults, **options}
