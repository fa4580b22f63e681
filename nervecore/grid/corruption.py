"""Seeded corruptions of ground-truth grids, failing the way learned grids do (for tests and the
post-processing benchmark): drop 3% of the occupied cubes; add one-cube spurs into empty face
neighbours at 2% of the occupied cubes; flip 2% of the face flags between occupied neighbours;
jitter every point by an isotropic Gaussian of RMS length 0.15 l, clipped into its cube. The
result is always a valid grid."""

from __future__ import annotations

import numpy as np

from .nervegrid import NerveGrid, lower_neighbour_occupied

__all__ = ["corrupt"]


def corrupt(grid: NerveGrid, seed: int, drop: float = 0.03, spurs: float = 0.02, flips: float = 0.02,
            jitter: float = 0.15) -> NerveGrid:
    """A seeded, valid corrupted copy of a GT grid (see the module docstring): ``drop`` of
    the occupied cubes dropped, one-cube spurs at ``spurs`` of them, ``flips`` of the face
    flags between occupied neighbours flipped, points jittered by ``jitter`` l RMS."""
    rng = np.random.default_rng(seed)
    r = grid.resolution
    l = 2.0 / r
    occ = grid.occupancy.copy()
    ori = grid.orientation.copy()
    pts = grid.points.copy()
    idx = np.argwhere(occ)
    n = len(idx)
    # 1. drop cubes (and every flag touching them)
    gone = idx[rng.choice(n, size=int(round(drop * n)), replace=False)] if n else idx[:0]
    occ[tuple(gone.T)] = False
    # 2. spurs: one new cube in an empty face neighbour, joined to its cube
    steps = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    for c in idx[rng.choice(n, size=int(round(spurs * n)), replace=False)] if n else []:
        if not occ[tuple(c)]:
            continue
        for s in rng.permutation(6):
            q = c + steps[s]
            if np.all(q >= 0) and np.all(q < r) and not occ[tuple(q)]:
                occ[tuple(q)] = True
                pts[tuple(q)] = (q + rng.uniform(0.0, 1.0, 3)) * l - 1.0
                axis = int(np.flatnonzero(steps[s])[0])
                upper = q if steps[s][axis] > 0 else c
                ori[tuple(upper) + (axis,)] = True
                break
    # flags are valid only between occupied cubes
    ori &= occ[..., None] & lower_neighbour_occupied(occ)
    # 3. flip faces between occupied neighbours
    faces = np.argwhere(occ[..., None] & lower_neighbour_occupied(occ))  # (i, j, k, axis) rows
    faces = faces[np.lexsort((faces[:, 2], faces[:, 1], faces[:, 0], faces[:, 3]))]  # axis-major, as seeded before
    if len(faces):
        pick = faces[rng.choice(len(faces), size=int(round(flips * len(faces))), replace=False)]
        ori[tuple(pick.T)] ^= True
    # 4. jitter, clipped into the cube
    occ_idx = np.argwhere(occ)
    p = pts[occ] + rng.normal(0.0, jitter * l / np.sqrt(3.0), (len(occ_idx), 3))
    lo = occ_idx * l - 1.0
    pts[occ] = np.clip(p, lo + 1e-6 * l, lo + l - 1e-6 * l)
    pts[~occ] = grid.cube_centers()[~occ]
    return NerveGrid(r, occ, ori, pts, transform=grid.transform).validate()
