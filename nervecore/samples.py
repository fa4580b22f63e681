"""A built-in example part, so demos and quick starts run with no files and no downloads.

``plate_with_hole()``: a rectangular plate with a round through-hole - 12 straight edges and
two circles, the typical mix of a real CAD part - with uniform surface samples.
"""

from __future__ import annotations

from typing import List, NamedTuple

import numpy as np

__all__ = ["Sample", "plate_with_hole"]


class Sample(NamedTuple):
    points: np.ndarray  # (N, 3) surface samples
    curves: List[np.ndarray]  # sharp feature curves, polylines (closed ones repeat their first point)
    kinds: List[str]  # "line" | "circle" per curve


def plate_with_hole(
    n_points: int = 16384,
    size=(1.6, 1.0, 0.2),
    hole_radius: float = 0.25,
    hole_center=(0.3, 0.0),
    seed: int = 0,
    spacing: float = 0.005,
) -> Sample:
    """Plate ``size`` centred at the origin with a vertical hole; curves sampled ``spacing`` apart."""
    sx, sy, sz = (s / 2.0 for s in size)
    hx, hy = hole_center
    if not (hole_radius > 0 and abs(hx) + hole_radius < sx and abs(hy) + hole_radius < sy):
        raise ValueError("the hole must lie inside the plate")
    corners = np.array([[x, y, z] for x in (-sx, sx) for y in (-sy, sy) for z in (-sz, sz)])
    curves: List[np.ndarray] = []
    kinds: List[str] = []
    for i in range(8):
        for j in range(i + 1, 8):
            if np.count_nonzero(corners[i] != corners[j]) == 1:  # box edges differ in one axis
                n = max(int(np.ceil(np.linalg.norm(corners[j] - corners[i]) / spacing)), 1) + 1
                curves.append(np.linspace(corners[i], corners[j], n))
                kinds.append("line")
    n = int(np.ceil(2 * np.pi * hole_radius / spacing)) + 1
    t = np.linspace(0.0, 2.0 * np.pi, n)
    for z in (-sz, sz):
        c = np.stack([hx + hole_radius * np.cos(t), hy + hole_radius * np.sin(t), np.full(n, z)], axis=1)
        c[-1] = c[0]
        curves.append(c)
        kinds.append("circle")
    return Sample(_surface_points(n_points, (sx, sy, sz), (hx, hy), hole_radius, seed), curves, kinds)


def _surface_points(n: int, half, hole_xy, radius: float, seed: int) -> np.ndarray:
    """Area-weighted uniform samples of the plate's faces and the hole's wall."""
    rng = np.random.default_rng(seed)
    sx, sy, sz = half
    hx, hy = hole_xy
    faces = {  # name: area
        "z": 2 * (4 * sx * sy - np.pi * radius**2),
        "x": 2 * (4 * sy * sz),
        "y": 2 * (4 * sx * sz),
        "hole": 2 * np.pi * radius * 2 * sz,
    }
    names = list(faces)
    area = np.array([faces[k] for k in names])
    counts = rng.multinomial(n, area / area.sum())
    parts = []
    for name, k in zip(names, counts):
        if name == "z":  # rejection-sample the top/bottom outside the hole
            pts = np.zeros((0, 3))
            while len(pts) < k:
                c = rng.uniform([-sx, -sy], [sx, sy], (2 * k + 8, 2))
                c = c[np.hypot(c[:, 0] - hx, c[:, 1] - hy) > radius]
                z = rng.choice([-sz, sz], len(c))
                pts = np.concatenate([pts, np.column_stack([c, z])])
            parts.append(pts[:k])
        elif name == "x":
            parts.append(np.column_stack([rng.choice([-sx, sx], k), rng.uniform(-sy, sy, k), rng.uniform(-sz, sz, k)]))
        elif name == "y":
            parts.append(np.column_stack([rng.uniform(-sx, sx, k), rng.choice([-sy, sy], k), rng.uniform(-sz, sz, k)]))
        else:
            a = rng.uniform(0, 2 * np.pi, k)
            parts.append(np.column_stack([hx + radius * np.cos(a), hy + radius * np.sin(a), rng.uniform(-sz, sz, k)]))
    pts = np.concatenate(parts)
    return pts[rng.permutation(len(pts))].astype(np.float32)
