"""The refine stage: repair the PWL graph a grid decodes to (paper Sec. 3.3, supplement A.2).

    PWL --refine--> PWL

:func:`refine` runs the steps below to a fixed point; each step is public on its own.
"""

from .steps import (
    DEFAULTS,
    bridge,
    clean,
    close_ends,
    collapse_small_cycles,
    merge_multipaths,
    reconnect,
    refine,
    remove_spurs,
    trim_hooks,
)

__all__ = [
    "DEFAULTS",
    "refine",
    "clean",
    "trim_hooks",
    "reconnect",
    "bridge",
    "close_ends",
    "remove_spurs",
    "merge_multipaths",
    "collapse_small_cycles",
]
