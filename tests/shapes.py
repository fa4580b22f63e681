"""Tiny test shapes for the network tests: points on an axis-aligned box and its 12 edges."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Shape:
    points: np.ndarray
    curves: list


def box_shape(n: int = 2000, seed: int = 0, size=(2.0, 1.0, 1.0), offset=(0.0, 0.0, 0.0), samples: int = 16) -> Shape:
    """Points on the surface of an axis-aligned box and its 12 edges as polylines of ``samples`` points."""
    rng = np.random.default_rng(seed)
    lo = np.asarray(offset, dtype=float)
    hi = lo + np.asarray(size, dtype=float)
    p = rng.uniform(lo, hi, (n, 3))
    axis = rng.integers(0, 3, n)
    side = rng.integers(0, 2, n)
    p[np.arange(n), axis] = np.where(side, hi[axis], lo[axis])
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    edges = [
        np.linspace(corners[i], corners[j], samples)
        for i in range(8)
        for j in range(i + 1, 8)
        if np.count_nonzero(corners[i] != corners[j]) == 1
    ]
    return Shape(p, edges)
