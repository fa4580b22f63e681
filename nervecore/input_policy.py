"""The network's input policy: one point per voxel of ``l / 4``, the same in training and use.

A cloud's sampling density should not change what the network sees: with k nearest neighbours
a point's patch shrinks as the cloud gets denser (2.8x from 4096 to 32768 points), exact and
near duplicates add neighbours that carry no information, and a five-million-point scan is a
different input from the 32768-point clouds the network was trained on. So every cloud is
first thinned on a voxel grid aligned with the NerVE grid (voxel edge ``voxel * l``, default
``l / 4``, so voxels nest inside cubes and the cubes holding points - the mask M_o - do not
change): each occupied voxel keeps the one input point nearest to the voxel's centre.
Sparser clouds pass through untouched; denser ones, duplicated ones and huge ones all come out
at about one point per voxel. Keeping an input point (not the mean) keeps points on the surface
where a voxel straddles an edge; the centre (not the mean of the voxel's points) keeps the choice
stable under rounding: two points of a voxel are never at equal distance by construction.
"""

from __future__ import annotations

import numpy as np

__all__ = ["voxel_representatives", "voxel_representatives_naive", "DEFAULT_VOXEL", "READING_RESOLUTION",
           "reading_cube"]

#: Voxel edge in cube edges l (``ModelConfig.input_voxel``); 0 turns thinning off.
DEFAULT_VOXEL = 0.25


#: The cloud readings (the cloud check, the crease recovery) measure their lengths "in l" in
#: cubes of a grid this fine, or of the model's grid where it is coarser: a 32768-point cloud
#: fills balls of half a 32^3 cube (about 15 points) but not of half a 64^3 one (about 4), so a
#: 64^3 model reads the cloud at the scale the 32^3 one does (held-out split, first 110 parts,
#: 64^3 file, cloud check alone: param CD 0.00716 with its own cubes, 0.00625 at this scale;
#: ``benchmarks/refine_sweep.py``).
READING_RESOLUTION = 32


def reading_cube(resolution: int) -> float:
    """The edge l (grid frame) that the readings of a ``resolution``^3 model measure in."""
    return 2.0 / min(int(resolution), READING_RESOLUTION)


def _voxel_cells(points: np.ndarray, size: float) -> np.ndarray:
    """(N, 3) int64 voxel of each grid-frame point (voxels of edge ``size`` counted from -1)."""
    return np.floor((points + 1.0) / size).astype(np.int64)


def _voxel_keys(cells: np.ndarray) -> np.ndarray:
    """(N,) int64 key of each voxel (N, 3), unique per voxel."""
    cells = cells - cells.min(axis=0)
    span = cells.max(axis=0) + 1
    return (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]


def voxel_representatives(points: np.ndarray, size: float) -> np.ndarray:
    """Sorted indices (M,) of one point per occupied voxel of edge ``size``: the point nearest
    to the voxel's centre (ties, e.g. exact duplicates: the lowest index). ``points`` (N, 3) in
    the grid frame, voxels of edge ``size`` counted from -1 (so they nest in the NerVE cubes).
    """
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) == 0 or not size > 0:
        return np.arange(len(pts))
    cells = _voxel_cells(pts, float(size))
    uniq, inverse = np.unique(_voxel_keys(cells), return_inverse=True)
    if len(uniq) == len(pts):
        return np.arange(len(pts))
    inverse = inverse.reshape(-1)
    d = ((pts + 1.0 - (cells + 0.5) * size) ** 2).sum(axis=1)
    order = np.lexsort((np.arange(len(pts)), d, inverse))
    first = np.ones(len(order), dtype=bool)
    first[1:] = inverse[order[1:]] != inverse[order[:-1]]
    return np.sort(order[first])


def voxel_representatives_naive(points: np.ndarray, size: float) -> np.ndarray:
    """Reference for :func:`voxel_representatives`: a dictionary of voxels, one loop."""
    pts = np.asarray(points, dtype=np.float64)
    groups: dict = {}
    for i, p in enumerate(pts):
        groups.setdefault(tuple(np.floor((p + 1.0) / size).astype(np.int64)), []).append(i)
    out = []
    for cell, members in groups.items():
        centre = (np.asarray(cell) + 0.5) * size - 1.0
        d = [float(((pts[i] - centre) ** 2).sum()) for i in members]
        out.append(members[int(np.argmin(d))])
    return np.sort(np.array(out, dtype=np.int64))
