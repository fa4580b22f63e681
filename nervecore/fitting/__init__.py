"""The fitting stage: a refined PWL graph -> parametric curves (paper Sec. 3.3).

    PWL --extract_curves--> [Curve]

- :func:`extract_curves` (``extraction``): paths, junction meeting points (``meeting_points``),
  segmentation of each path (``segmentation``, on the memoised chain tests of ``chain``),
  merging of pieces through junctions, line corners from whole lines (``line_corners``);
  options as :class:`FitOptions` (``options``);
- one fit per concept, each a named :class:`Fit` (``fit``): the line (``lines``), the arc
  (``arcs``), the circle (``circles``), B-splines (``bspline``), and as curves the public
  :func:`fit_line`, :func:`fit_arc`, :func:`fit_circle` (``primitives``), :func:`fit_bspline`;
  sharp corners (``corners``). Where a fast kernel exists, ``version=`` picks it;
- :func:`drop_flat_curves` (``cloud_check``): fitted curves checked against the point cloud,
  those on a flat surface with no crease near them or along a blend dropped (:func:`flat_or_blend`,
  :func:`flat_curve_flags`), and their edges taken from the PWL graph (:func:`drop_curve_edges`).
"""

from .bspline import fit_bspline, spline_stays_near
from .cloud_check import (CHECK_DEFAULTS, crease_readings, drop_curve_edges, drop_flat_curves, flat_curve_flags,
                          flat_or_blend)
from .corners import corner_indices
from .extraction import extract_curves
from .fit import Fit, Piece
from .meeting_points import junction_points
from .options import FIT_DEFAULTS, FitOptions
from .primitives import fit_arc, fit_circle, fit_line
from .segmentation import fit_path, path_pieces, piece_curve

__all__ = [
    "CHECK_DEFAULTS",
    "FIT_DEFAULTS",
    "Fit",
    "FitOptions",
    "Piece",
    "corner_indices",
    "crease_readings",
    "drop_curve_edges",
    "drop_flat_curves",
    "flat_curve_flags",
    "flat_or_blend",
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
