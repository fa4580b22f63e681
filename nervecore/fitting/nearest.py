"""The point of a fitted line or arc nearest to a point (junction snapping and its tests)."""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from .kernels import cross_floats, dot3, floats3

__all__ = ["closest_on_fit"]


def closest_on_fit(fit, p: np.ndarray) -> Optional[np.ndarray]:
    """The point of a line or arc fit nearest to p (None for other kinds). Python floats:
    a part has hundreds of these 3-vector problems."""
    kind, q = fit.kind, fit.params
    px, py, pz = floats3(p)
    if kind == "line":
        ax, ay, az = floats3(q["start"])
        bx, by, bz = floats3(q["end"])
        dx, dy, dz = bx - ax, by - ay, bz - az
        den = dx * dx + dy * dy + dz * dz
        t = 0.0 if den == 0 else min(1.0, max(0.0, ((px - ax) * dx + (py - ay) * dy + (pz - az) * dz) / den))
        return np.array([ax + t * dx, ay + t * dy, az + t * dz])
    if kind == "arc":
        c = floats3(q["center"])
        n = floats3(q["normal"])
        x = floats3(q["x_axis"])
        r = float(q["radius"])
        y = cross_floats(n, x)
        w = (px - c[0], py - c[1], pz - c[2])
        t1 = float(q["angles"][1])
        sgn, span = (1.0 if t1 >= 0 else -1.0), abs(t1)
        phi = (sgn * math.atan2(dot3(w, y), dot3(w, x))) % (2 * math.pi)  # along the arc's direction
        if phi <= span:
            th = sgn * phi
        else:  # beyond the arc: its nearer end
            th = t1 if phi - span < 2 * math.pi - phi else 0.0
        ct, st = r * math.cos(th), r * math.sin(th)
        return np.array([c[i] + ct * x[i] + st * y[i] for i in range(3)])
    return None
