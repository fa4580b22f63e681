"""Check fitted curves against the cloud: drop a curve that lies on a flat surface with no
crease anywhere near it.

The network's worst spurious curves lie on smooth faces: across flat faces, on the seams of
cylinders, beside small blends, 2 l or more from any true edge. The cloud itself says so: the
surface variation of its points (:mod:`nervecore.network.variation`, ``l0 / (l0 + l1 + l2)``
within l/2) is about 0 there, where a true crease reads 0.0067 at 20 degrees (the label
rule's angle) and 0.13 at 90. A curve is dropped when both

* the variation where it lies (each sample every l/2 takes its nearest cloud point's
  variation; the median along the curve) is below ``flat``, and
* the largest variation of the cloud within ``reach`` l of it (the median along the curve) is
  below ``near``: no crease nearby, so it is not a true curve the network drew a cube off.

Readings from balls of fewer than ``min_points`` points (sparse clouds) count as unknown; a
curve with fewer than half of its readings known is unknown, and an unknown curve is kept. Measured on the held-out synthetic split (``benchmarks/crease_indicators.py``,
README): spurious curves (>= 2 l from the GT) read a median 0.03 within 2 l, true ones 0.13.
"""

from __future__ import annotations

from typing import Dict, List, Tuple

import numpy as np
from scipy.spatial import cKDTree

from ..curves import Curve
from ..input_policy import DEFAULT_VOXEL, voxel_representatives
from ..metrics import resample

__all__ = ["CHECK_DEFAULTS", "crease_readings", "drop_flat_curves"]

#: Options of :func:`drop_flat_curves` (lengths in cube edges l). ``near``: what a crease at
#: the label rule's 20 degrees reads at l/2 (0.0067; 25 degrees 0.009, 30 degrees 0.012), so no
#: edge the data calls sharp counts as "no crease". Chosen on the held-out synthetic split
#: (``benchmarks/crease_indicators.py``, README "Checking curves against the cloud"): 0.01 gained
#: more there (param CD -6.1 % at 32768 points against -2.7 %) but reaches the shallow true
#: creases of a dev part at 8192 points. ``flat``: 0.016, a quarter of what true curves read
#: where they lie (median 0.065); 0.008 drops the same curves.
CHECK_DEFAULTS: Dict[str, float] = {
    "enabled": True,
    "flat": 0.016,
    "near": 0.0067,
    "reach": 2.0,
    "radius": 0.5,
    "min_points": 6,
    "voxel": DEFAULT_VOXEL,
}


def _options(options: dict) -> dict:
    unknown = sorted(set(options) - set(CHECK_DEFAULTS))
    if unknown:
        raise ValueError(f"cloud check: unknown option(s) {', '.join(unknown)}; known: {', '.join(sorted(CHECK_DEFAULTS))}")
    return {**CHECK_DEFAULTS, **options}


def crease_readings(curves: List[Curve], cloud: np.ndarray, resolution: int, **options) -> np.ndarray:
    """(len(curves), 2) float64: per grid-frame curve, the median variation where it lies and
    (for curves flatter than ``flat``; pass ``flat=inf`` for all) the median of the largest
    variation within ``reach`` l, NaN where unknown, on the grid-frame ``cloud`` (N, 3) thinned
    by the input policy."""
    from ..network.variation import cloud_variation

    o = _options(options)
    l = 2.0 / resolution
    out = np.full((len(curves), 2), np.nan)
    if len(cloud) == 0 or not curves:
        return out
    v, counts = cloud_variation(cloud, [o["radius"] * l], return_counts=True)
    v = np.where(counts[:, 0] >= o["min_points"], v[:, 0].astype(np.float64), np.nan)
    tree = cKDTree(cloud)
    for i, c in enumerate(curves):
        s = resample(c.sample(max(2, int(np.ceil(c.length / (0.25 * l))) + 1)), 0.5 * l)
        here = v[tree.query(s)[1]]
        out[i, 0] = _median_if_known(here)
        if not out[i, 0] < o["flat"]:
            continue  # only a flat curve needs the second reading
        near = np.array([np.nanmax(v[j]) if len(j) and np.isfinite(v[j]).any() else np.nan
                         for j in tree.query_ball_point(s, o["reach"] * l)])
        out[i, 1] = _median_if_known(near)
    return out


def _median_if_known(values: np.ndarray) -> float:
    """The median of the known (finite) readings along a curve, NaN unless at least half of its
    samples are known: in a sparse cloud the few full balls are not the curve's surface."""
    known = np.isfinite(values)
    return float(np.median(values[known])) if known.sum() * 2 >= len(values) and known.any() else np.nan


def drop_flat_curves(curves: List[Curve], points: np.ndarray, transform, resolution: int,
                     **options) -> Tuple[List[Curve], int]:
    """(kept curves, number dropped): grid-frame ``curves`` checked against the raw cloud
    ``points`` (N, 3, the input frame; ``transform`` its grid normalisation) as the module
    docstring says. ``enabled=False`` keeps every curve."""
    o = _options(options)
    if not o["enabled"] or not curves:
        return list(curves), 0
    g = transform.to_grid(np.asarray(points, dtype=np.float64))
    g = g[np.abs(g).max(axis=1) <= 1.0]
    if o["voxel"] > 0 and len(g):
        g = g[voxel_representatives(g, o["voxel"] * 2.0 / resolution)]
    readings = crease_readings(curves, g, resolution, **options)
    drop = (readings[:, 0] < o["flat"]) & (readings[:, 1] < o["near"])  # NaN compares False: kept
    return [c for c, d in zip(curves, drop) if not d], int(drop.sum())
