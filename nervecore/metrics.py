"""The paper's metrics (Sec. 4.1): Chamfer and Hausdorff distances, arc-length resampling,
the grid metrics R_o, P_o, C_e, D_p under the training masks, and curve-instance
precision / recall / F1 (predicted curves matched one-to-one to ground-truth curves).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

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
    "CurveMatch",
    "match_curves",
    "MATCH_CD",
]

MATCH_CD = 0.005  # PI3DETR's mAP threshold on the CD of one predicted and one GT curve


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
    return dilate_faces(mask)


def dilate_faces(mask: np.ndarray) -> np.ndarray:
    """``mask`` (r, r, r) bool or'ed with its 6 face-neighbour shifts (no wrap-around)."""
    mask = np.asarray(mask, dtype=bool)
    r = mask.shape[0]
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


# ---------------------------------------------------------------------- curve instances
@dataclass(frozen=True)
class CurveMatch:
    """One-to-one matching of predicted to ground-truth curves (:func:`match_curves`).

    ``pairs`` are (predicted index, GT index) with their ``cds``; precision = matches /
    predicted curves, recall = matches / GT curves. With no predicted curves precision is 1
    if there is no GT curve either, else 0 (and likewise recall with no GT curves), so two
    empty sets score 1 and an empty prediction of a non-empty GT scores 0.
    """

    pairs: tuple
    cds: tuple
    n_pred: int
    n_gt: int
    threshold: float

    @property
    def matches(self) -> int:
        return len(self.pairs)

    @property
    def precision(self) -> float:
        return self.matches / self.n_pred if self.n_pred else float(self.n_gt == 0)

    @property
    def recall(self) -> float:
        return self.matches / self.n_gt if self.n_gt else float(self.n_pred == 0)

    @property
    def f1(self) -> float:
        p, r = self.precision, self.recall
        return 2.0 * p * r / (p + r) if p + r > 0 else 0.0


def match_curves(pred_samples: Sequence, gt_samples: Sequence, threshold: float = MATCH_CD) -> CurveMatch:
    """Match predicted curves to GT curves one-to-one where their CD is below ``threshold``.

    Each curve is given by its protocol samples (an (n, 3) array: :func:`resample` every
    0.01). A pair can match when the symmetric CD of its two sample sets (as
    :func:`chamfer_distance`) is < ``threshold``; among the one-to-one assignments of such
    pairs, the one with the most matches and, among those, the least total CD is taken
    (``scipy.optimize.linear_sum_assignment``).
    """
    if not threshold > 0:
        raise ValueError(f"threshold must be positive, got {threshold!r}")
    pred = [_points(f"predicted curve {i}", c) for i, c in enumerate(pred_samples)]
    gt = [_points(f"GT curve {j}", c) for j, c in enumerate(gt_samples)]
    n, m = len(pred), len(gt)
    if n == 0 or m == 0:
        return CurveMatch((), (), n, m, float(threshold))
    # CD >= 2 g^2 for the gap g between the two bounding boxes (every nearest distance is at
    # least g): pairs with 2 g^2 >= threshold cannot match and are not measured.
    lo_p = np.array([p.min(0) for p in pred]); hi_p = np.array([p.max(0) for p in pred])
    lo_g = np.array([g.min(0) for g in gt]); hi_g = np.array([g.max(0) for g in gt])
    gap = np.maximum(0.0, np.maximum(lo_p[:, None] - hi_g[None], lo_g[None] - hi_p[:, None]))
    cand = np.argwhere(2.0 * np.einsum("ijk,ijk->ij", gap, gap) < threshold * (1.0 + 1e-9))
    cd = np.full((n, m), np.inf)
    for i, j in cand:
        d2 = cdist(pred[i], gt[j], "sqeuclidean")
        cd[i, j] = d2.min(axis=1).mean() + d2.min(axis=0).mean()
    ok = cd < threshold
    if not ok.any():
        return CurveMatch((), (), n, m, float(threshold))
    # A non-match costs more than any set of matches: the assignment maximises the number of
    # matches first, then minimises their summed CD.
    rows, cols = np.flatnonzero(ok.any(axis=1)), np.flatnonzero(ok.any(axis=0))
    sub = cd[np.ix_(rows, cols)]
    big = threshold * (min(len(rows), len(cols)) + 1.0)
    ri, ci = linear_sum_assignment(np.where(sub < threshold, sub, big))
    keep = sub[ri, ci] < threshold
    pairs = tuple((int(rows[a]), int(cols[b])) for a, b in zip(ri[keep], ci[keep]))
    return CurveMatch(pairs, tuple(float(cd[i, j]) for i, j in pairs), n, m, float(threshold))
