"""The 48 signed axis permutations: exact symmetries of the cube [-1, 1]^3 and of NerVE grids.

A signed permutation ``P`` (3x3, one +-1 per row and column) maps the grid onto itself cube
for cube: cube ``c`` goes to ``T(c)`` with ``T(c)[b] = c[a]`` or ``r - 1 - c[a]`` where
``P[b, a] = +1`` or ``-1``. A face flag maps exactly too: the flag of axis ``a`` of cube ``c``
(the face shared with ``c - e_a``) becomes the flag of axis ``b`` of ``T(c)`` when the sign is
+1, and of the neighbour ``T(c) + e_b`` when it is -1 (the face is then that cube's lower face).
So ``encode(P curves) == apply_to_grid(encode(curves), P)``, which makes these 48 maps the
training augmentation and the test-time averaging (``Model.predict(points, tta=K)``).
"""

from __future__ import annotations

import itertools
from typing import List

import numpy as np

__all__ = ["signed_permutations", "apply_to_cubes", "apply_to_grid_arrays", "invert"]


def signed_permutations() -> List[np.ndarray]:
    """The 48 signed permutation matrices (3, 3) float64, identity first, in a fixed order:
    the 6 axis permutations (``itertools.permutations`` order) times the 8 sign patterns."""
    out = []
    for signs in itertools.product((1.0, -1.0), repeat=3):
        for perm in itertools.permutations(range(3)):
            m = np.zeros((3, 3))
            for b, a in enumerate(perm):
                m[b, a] = signs[b]
            out.append(m)
    # order: sign pattern outer, permutation inner; put a varied set first for small K
    return _tta_order(out)


def _tta_order(mats: List[np.ndarray]) -> List[np.ndarray]:
    """Identity, the three single flips, the flip of all axes, then the rest: small K spread
    the copies over flips first (the cheapest way to break the network's axis biases)."""
    key = lambda m: (0 if np.array_equal(m, np.eye(3)) else 1 if np.allclose(np.abs(m), np.eye(3)) else 2)  # noqa: E731
    return sorted(mats, key=key)


def invert(matrix: np.ndarray) -> np.ndarray:
    """The inverse of a signed permutation (its transpose)."""
    return np.asarray(matrix, dtype=np.float64).T.copy()


def _axis_map(matrix: np.ndarray):
    """For each output axis b: the input axis a and the sign of ``P[b, a]``."""
    m = np.asarray(matrix)
    src = np.argmax(np.abs(m), axis=1)
    sign = np.sign(m[np.arange(3), src])
    return src, sign


def apply_to_cubes(arr: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """A per-cube array (r, r, r, ...) moved to the cubes ``T(c)`` (values unchanged)."""
    src, sign = _axis_map(matrix)
    out = np.transpose(arr, tuple(src) + tuple(range(3, arr.ndim)))
    for b in range(3):
        if sign[b] < 0:
            out = np.flip(out, axis=b)
    return np.ascontiguousarray(out)


def apply_to_grid_arrays(occupancy: np.ndarray, orientation: np.ndarray, local: np.ndarray,
                         matrix: np.ndarray):
    """The grid arrays of the transformed grid.

    ``occupancy`` (r, r, r) (bool or probabilities), ``orientation`` (r, r, r, 3) face flags or
    probabilities (flag a = the face to the lower neighbour along a), ``local`` (r, r, r, 3)
    cube-local points in [-1, 1]. Returns the three arrays after ``P``; an orientation value that
    would leave the grid (a flag on the upper boundary after a flip) cannot exist in a valid grid
    and is dropped.
    """
    src, sign = _axis_map(matrix)
    occ = apply_to_cubes(occupancy, matrix)
    loc = apply_to_cubes(local, matrix)
    loc = loc[..., src] * sign  # cube-local coordinates rotate with the grid
    ori_moved = apply_to_cubes(orientation, matrix)[..., src]  # ori_moved[T(c), b] = ori[c, a]
    ori = np.zeros_like(ori_moved)
    for b in range(3):
        if sign[b] > 0:
            ori[..., b] = ori_moved[..., b]
        else:  # the face below c along a is above T(c) along b: the lower face of T(c) + e_b
            sl_dst = [slice(None)] * 3
            sl_src = [slice(None)] * 3
            sl_dst[b] = slice(1, None)
            sl_src[b] = slice(None, -1)
            ori[tuple(sl_dst) + (b,)] = ori_moved[tuple(sl_src) + (b,)]
    return occ, ori, loc
