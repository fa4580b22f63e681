"""The refine stage: repair the PWL graph a grid decodes to (paper Sec. 3.3, supplement A.2).

    PWL --refine--> PWL

:func:`refine` (``driver``) cleans the graph into a :class:`SimpleGraph` (``graph``: cached
degrees, neighbours, dangling ends and path summary) and runs the repair steps on it to a
fixed point with :class:`RefineOptions` (``options``): clean-up and small cycles
(``cleanup``), gaps at dangling ends (``gaps``), spurs and multi-paths (``prune``), then whole components the repairs removed are put back
(``restore``). Each step
is public on its own, on any :class:`~nervecore.grid.PWL`.
"""

from .cleanup import clean, collapse_small_cycles
from .driver import refine, refine_graph
from .gaps import bridge, close_ends, reconnect, trim_hooks
from .graph import SimpleGraph
from .options import DEFAULTS, RESOLUTION_DEFAULTS, RefineOptions, defaults_for
from .prune import merge_multipaths, remove_spurs
from .restore import restore_lost_components

__all__ = [
    "DEFAULTS",
    "RESOLUTION_DEFAULTS",
    "RefineOptions",
    "defaults_for",
    "SimpleGraph",
    "refine",
    "refine_graph",
    "clean",
    "trim_hooks",
    "reconnect",
    "bridge",
    "close_ends",
    "remove_spurs",
    "merge_multipaths",
    "collapse_small_cycles",
    "restore_lost_components",
]
