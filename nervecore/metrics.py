"""The paper's metrics (Sec. 4.1): Chamfer and Hausdorff distances, arc-length resampling,
and the grid metrics R_o, P_o, C_e, D_p under the training masks.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from scipy.spatial import cKDTree

from .grid import NerveGrid, cube_index

__all__ = [
    "chamfer_distance",
    "hausdorff_distance",
    "curve_distances",
    "resample",
    "resample_curves",
    "surface_mask",
    "GridMetrics",
    "grid_metrics",
]


def _points(name: str, x) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must be an (N, 3) array, got shape {arr.shape}")
    if len(arr) == 0:
        raise ValueError(f"{name} is empty: distances need at least one point")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def _nearest(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distances from every point of a to b, and from every point of b to a."""
    d_ab, _ = cKDTree(b).query(a, k=1)
    d_ba, _ = cKDTree(a).query(b, k=1)
    return d_ab, d_ba


def chamfer_distance(a, b) -> float:
    """CD = mean_a min_b |a-b|^2 + mean_b min_a |b-a|^2 (squared distances, summed, as the paper)."""
    d_ab, d_ba = _nearest(_points("a", a), _points("b", b))
    return float(np.mean(d_ab**2) + np.mean(d_ba**2))


def hausdorff_distance(a, b) -> float:
    """HD = (max_a min_b |a-b| + max_b min_a |b-a|) / 2 (the mean of the two directed maxima)."""
    d_ab, d_ba = _nearest(_points("a", a), _points("b", b))
    return float((d_ab.max() + d_ba.max()) / 2.0)


def curve_distances(pred, gt) -> tuple[float, float]:
    """(CD, HD) between two point sets with one pair of KD-tree queries."""
    d_ab, d_ba = _nearest(_points("pred", pred), _points("gt", gt))
    return float(np.mean(d_ab**2) + np.mean(d_ba**2)), float((d_ab.max() + d_ba.max()) / 2.0)


def resample(polyline, spacing: float = 0.01) -> np.ndarray:
    """Points every ``spacing`` along a polyline's arc length, keeping its last point.

    A polyline of one point (or of zero length) gives that point.
    """
    p = np.asarray(polyline, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise ValueError(f"polyline must be a non-empty (n, 3) array, got shape {p.shape}")
    if not spacing > 0:
        raise ValueError(f"spacing must be positive, got {spacing!r}")
    if not np.all(np.isfinite(p)):
        raise ValueError("polyline contains NaN or inf")
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = s[-1]
    if total == 0:
        return p[:1].copy()
    n = int(np.ceil(total / spacing - 1e-12))
    targets = np.arange(n) * spacing
    idx = np.clip(np.searchsorted(s, targets, side="right") - 1, 0, len(seg) - 1)
    # Skip zero-length segments: searchsorted(side="right") already lands past repeated s values.
    frac = np.divide(targets - s[idx], seg[idx], out=np.zeros(n), where=seg[idx] > 0)
    out = p[idx] + frac[:, None] * (p[idx + 1] - p[idx])
    return np.concatenate([out, p[-1:]])


def resample_curves(curves: Sequence, spacing: float = 0.01) -> np.ndarray:
    """:func:`resample` of every curve, concatenated (the protocol's per-shape point set)."""
    parts = [resample(c, spacing) for c in curves]
    return np.concatenate(parts) if parts else np.zeros((0, 3))


# ---------------------------------------------------------------------- grid metrics
def surface_mask(points, resolution: int) -> np.ndarray:
    """M_o: cubes holding input points (grid frame), dilated by their 6 face neighbours."""
    pts = _points("points", points)
    r = int(resolution)
    mask = np.zeros((r, r, r), dtype=bool)
    mask[tuple(cube_index(pts, r).T)] = True
    out = mask.copy()
    for axis in range(3):
        for shift in (1, -1):
            rolled = np.roll(mask, shift, axis=axis)
            edge = [slice(None)] * 3
            edge[axis] = 0 if shift == 1 else r - 1  # undo the wrap-around
            rolled[tuple(edge)] = False
            out |= rolled
    return out


@dataclass(frozen=True)
class GridMetrics:
    """R_o, P_o (occupancy recall/precision on M_o), C_e (cubes with all 3 flags right, on M_e),
    D_p (mean Euclidean point error in the grid frame, on M_p = M_e)."""

    recall: float
    precision: float
    orientation_correct: float
    point_distance: float

    def as_dict(self) -> dict:
        return {"R_o": self.recall, "P_o": self.precision, "C_e": self.orientation_correct, "D_p": self.point_distance}


def grid_metrics(
    pred: NerveGrid,
    gt: NerveGrid,
    points=None,
    occupancy_mask: Optional[np.ndarray] = None,
) -> GridMetrics:
    """Compare a predicted grid with the ground truth under the paper's masks.

    M_o is ``occupancy_mask`` if given, else :func:`surface_mask` of the grid-frame input
    ``points``, else the whole grid. M_e = M_p = the GT occupied cubes that the prediction
    marks occupied too: a prediction has flags and points only there. For the paper's
    figures, where the orientation and point decoders run on every GT cube (the training
    masks), pass a prediction made with the GT occupancy as its mask
    (:func:`nervecore.evaluation.teacher_forced_grid`); then M_e is every GT cube.
    Empty denominators give NaN rather than a misleading 0 or 1.
    """
    if pred.resolution != gt.resolution:
        raise ValueError(f"resolutions differ: prediction {pred.resolution}, ground truth {gt.resolution}")
    if occupancy_mask is None:
        occupancy_mask = (
            surface_mask(points, gt.resolution) if points is not None else np.ones_like(gt.occupancy)
        )
    mo = np.asarray(occupancy_mask, dtype=bool)
    tp = np.count_nonzero(pred.occupancy & gt.occupancy & mo)
    n_gt = np.count_nonzero(gt.occupancy & mo)
    n_pred = np.count_nonzero(pred.occupancy & mo)
    recall = tp / n_gt if n_gt else float("nan")
    precision = tp / n_pred if n_pred else float("nan")
    me = gt.occupancy & pred.occupancy
    n_e = np.count_nonzero(me)
    if n_e:
        same = np.all(pred.orientation[me] == gt.orientation[me], axis=1)
        correct = float(np.mean(same))
        dist = float(np.mean(np.linalg.norm(pred.points[me] - gt.points[me], axis=1)))
    else:
        correct = dist = float("nan")
    return GridMetrics(float(recall), float(precision), correct, dist)
