"""Moved to :mod:`nervecore.network` (an interim alias while the module is split)."""

import sys

from .network import base as _base

sys.modules[__name__] = _base
