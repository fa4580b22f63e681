"""The public one-range fits (a line, an arc, a circle, each a :class:`~nervecore.curves.Curve`
with its residuals) and the primitive choice of the segmentation (line, else arc, with the
flat-arc rule)."""

from __future__ import annotations

import math
from typing import Optional, Tuple

import numpy as np

from ..curves import Curve
from .arcs import arc_fit, flat_arc
from .circles import circle_fit
from .fit import Fit
from .lines import line_fit, line_ok
from .options import FIT_DEFAULTS

__all__ = ["fit_line", "fit_arc", "fit_circle", "prim", "chord"]


def _curve(fit: Fit) -> Curve:
    return Curve(fit.kind, fit.params)


def fit_line(pts: np.ndarray) -> Tuple[Curve, np.ndarray]:
    """The chord pts[0] -> pts[-1] and every vertex's distance to it (as a segment)."""
    f = line_fit(np.asarray(pts, dtype=np.float64))
    return _curve(f), f.residuals


def fit_arc(pts: np.ndarray) -> Tuple[Optional[Curve], np.ndarray]:
    """Least-squares circle arc from pts[0] to pts[-1] through both exactly.

    The plane contains the chord and best fits the vertices; in it the centre lies on the
    chord's bisector, at the offset k minimising the algebraic residual (closed form). When
    both ends coincide (a loop from a junction back to itself) the plane is the PCA plane and
    the result is a circle through that point. Returns (None, inf) for degenerate input.
    """
    pts = np.asarray(pts, dtype=np.float64)
    return _as_result(arc_fit(pts), len(pts))


def fit_circle(pts: np.ndarray) -> Tuple[Optional[Curve], np.ndarray]:
    """Free 3D circle through a closed loop (last point = first): PCA plane, algebraic
    (Kasa) 2D fit, mapped back; it starts at the loop's first vertex."""
    pts = np.asarray(pts, dtype=np.float64)
    return _as_result(circle_fit(pts), len(pts))


def _as_result(f: Optional[Fit], n: int) -> Tuple[Optional[Curve], np.ndarray]:
    """(Curve, residuals) of a fit, or (None, inf residuals) when it failed or is degenerate."""
    if f is not None:
        try:
            return _curve(f), f.residuals
        except ValueError:
            pass
    return None, np.full(n, np.inf)


def prim(pts: np.ndarray, tol: float, mx: float, flat_turn: float = FIT_DEFAULTS["flat_turn"]) -> Optional[Fit]:
    """The simplest primitive (line, then arc) within tolerance, or None.

    A flat arc - it turns by less than ``flat_turn`` degrees - is never returned. If it bows
    away from its chord by less than ``mx``, the largest deviation the fit tolerance calls
    noise, it cannot be told from a line at this tolerance: the line is returned. Learned
    grids bend long straight edges by about half a cube (arcs of radii far beyond the part,
    turning a few degrees); fillets and other real arcs turn much more and stay arcs. If it
    bows further, it is not a primitive (None): an arc that flat and that far from its chord
    is more than ~17 cubes long with a radius beyond ~50 cubes, a rare CAD curve; far more
    often it is a straight edge whose end vertices sit off it (the cube points of a rounded
    corner), and the arc through those ends misses the straight part by most of a cube.
    """
    if line_ok(pts, tol, mx):
        return chord(pts)
    arc = arc_fit(pts, tol, mx)
    if arc is not None and arc.kind == "arc":
        flat = flat_arc(arc.params, mx, math.radians(flat_turn))
        if flat is not None:
            return chord(pts) if flat else None
    return arc


def chord(pts: np.ndarray) -> Fit:
    """The line fit pts[0] -> pts[-1] of an accepted piece (its residuals are not needed
    any more: zeros)."""
    return Fit("line", {"start": pts[0], "end": pts[-1]}, np.zeros(len(pts)))
