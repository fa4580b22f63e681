"""PWL graph -> parametric curves (paper Sec. 3.3 "graph search", supplement A.2 "fitting").

Endpoints are the vertices of degree != 2; curves are the paths between endpoints and the
closed loops of degree-2 vertices (:meth:`nervecore.pwl.PWL.paths`). Each path is then split
where the CAD primitive changes - at sharp corners and where a line/arc fit breaks - and every
piece fitted (:func:`nervecore.fitting.fit_path`), so each output curve is one primitive and
curves meeting at a vertex share it exactly.
"""

from __future__ import annotations

from typing import List

import numpy as np

from .curves import Curve
from .fitting import FIT_DEFAULTS, fit_path
from .pwl import PWL

__all__ = ["extract_curves"]


def extract_curves(pwl: PWL, resolution: int, **options) -> List[Curve]:
    """Parametric curves of a (refined) PWL graph, in the graph's frame.

    ``options`` override :data:`nervecore.fitting.FIT_DEFAULTS` (tolerances in units of the
    cube edge ``l = 2 / resolution``). Isolated vertices give no curve. Never raises on a
    valid :class:`PWL`.
    """
    if not isinstance(pwl, PWL):
        raise TypeError(f"extract_curves expects a PWL, got {type(pwl).__name__}")
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) or resolution < 1:
        raise ValueError(f"resolution must be a positive int, got {resolution!r}")
    unknown = set(options) - set(FIT_DEFAULTS)
    if unknown:
        raise ValueError(f"unknown extract option(s): {sorted(unknown)}; known: {sorted(FIT_DEFAULTS)}")
    deg = pwl.degrees()
    out: List[Curve] = []
    for path in pwl.paths():
        closed = len(path) > 2 and path[0] == path[-1] and deg[path[0]] == 2
        pts = pwl.vertices[path]
        if len(path) > 1 and path[0] == path[-1] and not closed and len(path) <= 3:
            continue  # a self-loop or a doubled edge back to its junction: no curve
        out.extend(fit_path(pts, closed, int(resolution), **options))
    return out
