"""The fitting stage: a refined PWL graph -> parametric curves (paper Sec. 3.3).

    PWL --extract_curves--> [Curve]

- :func:`extract_curves` (``extraction``): paths, junction meeting points (``meeting_points``),
  segmentation and fits of each path, merging of pieces through junctions;
- :func:`fit_path` and the one-piece fits :func:`fit_line`, :func:`fit_arc`,
  :func:`fit_circle`, :func:`fit_bspline` (``segmentation``, on the kernels of ``primitives``
  and the memoised chain tests of ``chain``).
"""

from .extraction import extract_curves
from .meeting_points import junction_points
from .segmentation import (
    FIT_DEFAULTS,
    corner_indices,
    fit_arc,
    fit_bspline,
    fit_circle,
    fit_line,
    fit_path,
    path_pieces,
    piece_curve,
    spline_stays_near,
)

__all__ = [
    "FIT_DEFAULTS",
    "corner_indices",
    "extract_curves",
    "fit_arc",
    "fit_bspline",
    "fit_circle",
    "fit_line",
    "fit_path",
    "junction_points",
    "path_pieces",
    "piece_curve",
    "spline_stays_near",
]
