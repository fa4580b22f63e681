"""Compatibility: the network's backend-neutral half lives in :mod:`nervecore.network` now.

``from nervecore.model import read_weights`` (and every other public name of the old module)
keeps working for users' code; nervecore itself imports from :mod:`nervecore.network`.
"""

from .network import *  # noqa: F401,F403
from .network import __all__  # noqa: F401
