"""Surface variation of a point cloud: the classical crease indicator, as an input channel.

The surface variation of the points within a ball is ``l0 / (l0 + l1 + l2)`` for the
eigenvalues ``l0 <= l1 <= l2`` of their covariance (Pauly et al. 2002): 0 on a plane, about
0.03-0.1 across a crease, at most 1/3. Within l/2 it tells a small-radius blend (flat at that
scale) from a true crease, which the network's 8-neighbour patches did not
(``benchmarks/crease_indicators.py``: spurious curves median 0.008, true ones 0.065). It
depends only on the point set, so it survives every isometry (test-time symmetric copies
reuse it) and, after the input policy's thinning, hardly on the sampling density.

Two forms of one concept: :func:`surface_variation` (a ball query per point, the plain
reference, any query points) and :func:`cloud_variation` (every point of the cloud at several
radii at once, from one pair query and sums per point; the fast path the network inputs use,
tested against the reference).
"""

from __future__ import annotations

from typing import Optional, Sequence, Tuple

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["surface_variation", "cloud_variation", "variation_at"]


def _smallest_eigenvalue(cov: np.ndarray) -> np.ndarray:
    """(m,) smallest eigenvalue of symmetric (m, 3, 3) matrices in closed form (the
    trigonometric solution of the characteristic cubic): 3x faster than ``eigvalsh`` on
    batches; within about 1e-13 of it relative to the trace, 1e-8 where two eigenvalues are
    equal (a line-like or isotropic ball: the arccos of a value next to +-1)."""
    a00, a11, a22 = cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2]
    a01, a02, a12 = cov[:, 0, 1], cov[:, 0, 2], cov[:, 1, 2]
    q = (a00 + a11 + a22) / 3.0
    off = a01 * a01 + a02 * a02 + a12 * a12
    p = np.sqrt(((a00 - q) ** 2 + (a11 - q) ** 2 + (a22 - q) ** 2 + 2.0 * off) / 6.0)
    s = np.where(p > 0, p, 1.0)
    b00, b11, b22, b01, b02, b12 = (a00 - q) / s, (a11 - q) / s, (a22 - q) / s, a01 / s, a02 / s, a12 / s
    det = b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02)
    phi = np.arccos(np.clip(det / 2.0, -1.0, 1.0)) / 3.0
    return np.where(p > 0, q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0), q)


def _variation_of_moments(n: np.ndarray, s1: np.ndarray, s2: np.ndarray) -> np.ndarray:
    """(m,) l0 / trace of the covariance from the count (m,), sum (m, 3) and sum of outer
    products (m, 3, 3) of the ball's points (relative to any fixed origin per row); 0 where the
    trace is 0 (a single point)."""
    mean = s1 / n[:, None]
    cov = s2 / n[:, None, None] - mean[:, :, None] * mean[:, None, :]
    trace = cov[:, 0, 0] + cov[:, 1, 1] + cov[:, 2, 2]
    return np.where(trace > 1e-30, np.clip(_smallest_eigenvalue(cov), 0.0, None) / np.maximum(trace, 1e-30), 0.0)


_UPPER = np.triu_indices(3)


def _raw_moments(x: np.ndarray) -> np.ndarray:
    """(n, 10) per point of ``x`` (n, 3): 1, the point, and the upper triangle of its outer
    product - summed over a ball they give the ball's count, sum and sum of outer products."""
    return np.concatenate([np.ones((len(x), 1)), x, (x[:, :, None] * x[:, None, :])[:, _UPPER[0], _UPPER[1]]], axis=1)


def _variation_of_sums(sums: np.ndarray) -> np.ndarray:
    """(m,) :func:`_variation_of_moments` of balls given as summed :func:`_raw_moments` (m, 10)."""
    s2 = np.empty((len(sums), 3, 3))
    s2[:, _UPPER[0], _UPPER[1]] = sums[:, 4:]
    s2[:, _UPPER[1], _UPPER[0]] = sums[:, 4:]
    return _variation_of_moments(sums[:, 0], sums[:, 1:4], s2)


def surface_variation(cloud: np.ndarray, radius: float, at: Optional[np.ndarray] = None,
                      tree: Optional[cKDTree] = None) -> Tuple[np.ndarray, np.ndarray]:
    """Surface variation of the ``cloud`` (N, 3) points within ``radius`` of each query point.

    ``at`` (m, 3) query points (default: the cloud's own, each ball then holds its centre).
    Returns ((m,) float64 variation, (m,) int64 number of points in the ball); 0 for balls of
    fewer than 2 points. The plain reference: one ball query and one eigen-decomposition per
    query point."""
    cloud = np.asarray(cloud, dtype=np.float64)
    at = cloud if at is None else np.asarray(at, dtype=np.float64)
    tree = cKDTree(cloud) if tree is None else tree
    out = np.zeros(len(at))
    counts = np.zeros(len(at), dtype=np.int64)
    for j, idx in enumerate(tree.query_ball_point(at, radius)):
        counts[j] = len(idx)
        if len(idx) >= 2:
            x = cloud[idx] - cloud[idx].mean(axis=0)
            ev = np.linalg.eigvalsh(x.T @ x)
            total = float(ev.sum())
            out[j] = max(float(ev[0]), 0.0) / total if total > 1e-30 else 0.0
    return out, counts


def cloud_variation(cloud: np.ndarray, radii: Sequence[float], return_counts: bool = False):
    """(N, len(radii)) float32 surface variation of every ``cloud`` (N, 3) point within each
    of ``radii`` (its own ball, itself included), as :func:`surface_variation` computes it;
    with ``return_counts`` also the (N, len(radii)) int64 number of points in each ball.

    Per radius one pair query (``cKDTree.query_pairs``, i < j), then the ball's raw moments of
    every point at once: count, sum of points and sum of their outer products are
    ``(I + A + A^T) @ [1, p, p p^T]`` for the sparse (COO, unsorted) matrix ``A`` of the pairs.
    Coordinates are taken from the cloud's centroid; in float64 the raw-moment covariance keeps
    about 12 digits for balls of cube size (coordinates <= 1, covariances >= 1e-6). About 4x
    faster than :func:`surface_variation` on a 17k-point cloud at l/2 and l."""
    from scipy.sparse import coo_matrix

    cloud = np.asarray(cloud, dtype=np.float64)
    n = len(cloud)
    out = np.zeros((n, len(radii)), dtype=np.float32)
    counts = np.ones((n, len(radii)), dtype=np.int64)
    if n == 0:
        return (out, counts) if return_counts else out
    x = cloud - cloud.mean(axis=0)
    moments = _raw_moments(x)
    tree = cKDTree(x)
    for c, radius in enumerate(radii):
        pairs = tree.query_pairs(float(radius), output_type="ndarray")
        a = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        sums = moments + a @ moments + a.T @ moments  # (n, 10): count, sum p, sum of p p^T (upper triangle)
        out[:, c] = _variation_of_sums(sums)
        counts[:, c] = np.rint(sums[:, 0]).astype(np.int64)
    return (out, counts) if return_counts else out


def variation_at(cloud: np.ndarray, at: np.ndarray, radii: Sequence[float], tree: Optional[cKDTree] = None):
    """((m, len(radii)) float64 surface variation, (m, len(radii)) int64 ball counts) of the
    ``cloud`` (N, 3) points within each of ``radii`` of the cloud points ``at`` (m,) indices,
    as :func:`surface_variation` with ``at=cloud[at]`` computes them (the fast path beside it:
    one sparse distance query per radius and the balls' raw moments at once, as
    :func:`cloud_variation` does for every point; for a few thousand query points of a big
    cloud)."""
    from scipy.sparse import coo_matrix

    cloud = np.asarray(cloud, dtype=np.float64)
    at = np.asarray(at, dtype=np.int64)
    m = len(at)
    out = np.zeros((m, len(radii)))
    counts = np.zeros((m, len(radii)), dtype=np.int64)
    if m == 0 or len(cloud) == 0:
        return out, counts
    centre = cloud[at].mean(axis=0)
    x = cloud - centre
    moments = _raw_moments(x)
    tree = cKDTree(cloud) if tree is None else tree
    queries = cKDTree(cloud[at])
    for c, radius in enumerate(radii):
        pairs = queries.sparse_distance_matrix(tree, float(radius), output_type="ndarray")
        a = coo_matrix((np.ones(len(pairs)), (pairs["i"], pairs["j"])), shape=(m, len(x)))
        sums = a @ moments
        counts[:, c] = np.rint(sums[:, 0]).astype(np.int64)
        out[:, c] = np.where(counts[:, c] >= 2, _variation_of_sums(sums), 0.0)
    return out, counts
