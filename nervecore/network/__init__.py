"""The NerVE network's backend-neutral half (being split by concept: see docs/layout.md)."""

from .base import *  # noqa: F401,F403
from .base import __all__  # noqa: F401
