"""The result of a one-range fit and a fitted piece of a path.

A :class:`Fit` names its parts: ``kind`` ("line", "arc", "circle" or "bspline"), ``params``
as :class:`nervecore.curves.Curve` wants them (NumPy arrays and floats), every vertex's
``residuals`` (distance to the fit) and, for B-splines, whether it is ``closed``. Curves are
built only for accepted pieces, because building one validates its parameters (slow in the
segmentation's inner loops). A :class:`Piece` is a fit with the path vertices it was fitted
to, ordered from its start to its end (kept so that pieces can be merged at junctions).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["Fit", "Piece", "ok"]


class Fit(NamedTuple):
    """One primitive fitted to a vertex range (see the module docstring)."""

    kind: str
    params: dict
    residuals: np.ndarray
    closed: bool = False


class Piece(NamedTuple):
    """A fit and the vertices (k, 3) it was fitted to, from its start to its end."""

    fit: Fit
    points: np.ndarray


def ok(d: np.ndarray, tol: float, mx: float) -> bool:
    """RMS of the residuals ``d`` <= tol and every residual <= mx."""
    if len(d) == 0:
        return True
    return float(d.max()) <= mx and float(d @ d) <= tol * tol * len(d)
