"""Crease recovery: cubes the network is unsure of, kept where the cloud shows a crease.

The network misses edges it half sees: on held-out parts the cubes of missed GT curves often
carry occupancy 0.1-0.5, below the 0.5 that makes a cube occupied (small holes, edges of thin
features). The cloud can confirm them: a point on a crease has a high surface variation
(:mod:`nervecore.network.variation`; 0.13 on a 90-degree crease within l/2, 0 on a plane)
that stays high in a wider ball, where a noisy or gently curved surface reads less at l/2 than
at l. So an M_o cube whose occupancy probability is at least ``threshold`` (but below the
model's own threshold) is added to M_e when one of its input-policy points reads a variation
of at least ``variation`` within ``radius`` l and at least ``concentration`` times that within
``wide_radius`` l (both balls of ``min_points`` points or more). Its orientation and point come
from the network's decoders as for any occupied cube; its occupancy probability is left as
predicted. A noisy cloud reads as creased everywhere (Gaussian noise of l/4 gives a median
variation of 0.13 within l/2, clean CAD samples 0.0000-0.0002), so recovery is skipped when the
median variation of the ``min_points`` nearest points of ``noise_samples`` evenly spread points
(:func:`cloud_noise`) exceeds ``max_noise``.

Chosen on the held-out synthetic split (README, "Crease recovery"): at 32768 points param CD
0.00552 -> 0.00514, median 0.00085 -> 0.00075, HD 0.148 -> 0.145.
"""

from __future__ import annotations

from typing import Dict, Optional

import numpy as np
from scipy.spatial import cKDTree

from ..input_policy import reading_cube
from ..option_maps import with_defaults
from .variation import _variation_of_moments, variation_at

__all__ = ["RECOVERY_DEFAULTS", "cloud_noise", "recovery_options", "recovered_cubes"]

#: Options of :func:`recovered_cubes` (radii in cube edges l). ``threshold`` 0.3: 0.1-0.4 all
#: gain on the split's mean (0.00503-0.00539 against 0.00552), 0.3 without more parts above
#: 0.01; ``variation`` 0.05 (0.04 alike), about what a 70-degree crease reads.
RECOVERY_DEFAULTS: Dict[str, float] = {
    "enabled": True,
    "threshold": 0.3,
    "variation": 0.05,
    "concentration": 0.8,
    "radius": 0.5,
    "wide_radius": 1.0,
    "min_points": 6,
    "max_noise": 0.01,
    "noise_samples": 1000,
}


def recovery_options(options: Optional[dict] = None) -> dict:
    """:data:`RECOVERY_DEFAULTS` overridden by ``options``; a ValueError names unknown keys."""
    return with_defaults(RECOVERY_DEFAULTS, options, "crease recovery")


def recovered_cubes(occupancy_prob: np.ndarray, points: np.ndarray, cube: np.ndarray, mask_o: np.ndarray,
                    model_threshold: float, **options) -> np.ndarray:
    """(r, r, r) bool: the M_o cubes below ``model_threshold`` that the cloud confirms.

    ``occupancy_prob`` (r, r, r) the network's occupancy; ``points`` (N, 3) the grid-frame
    input-policy cloud and ``cube`` (N,) each point's C-order flat cube index (as in
    :class:`nervecore.network.inputs.NetworkInputs`); ``mask_o`` (r, r, r) M_o."""
    o = recovery_options(options)
    occ = np.asarray(occupancy_prob, dtype=np.float64)
    r = occ.shape[0]
    out = np.zeros(occ.shape, dtype=bool)
    if not o["enabled"] or len(points) == 0:
        return out
    unsure = np.asarray(mask_o, dtype=bool) & (occ >= o["threshold"]) & (occ < model_threshold)
    if not unsure.any():
        return out
    at = np.flatnonzero(unsure.ravel()[cube])  # the points in unsure cubes
    if len(at) == 0:
        return out
    l = reading_cube(r)  # the cloud check's scale: balls of enough points at any resolution
    tree = cKDTree(points)
    v, counts = variation_at(points, at, [o["radius"] * l, o["wide_radius"] * l], tree=tree)
    known = (counts >= o["min_points"]).all(axis=1)
    creased = known & (v[:, 0] >= o["variation"]) & (v[:, 0] >= o["concentration"] * v[:, 1])
    if not creased.any() or cloud_noise(points, int(o["noise_samples"]), int(o["min_points"]), tree=tree) > o["max_noise"]:
        return out
    out.ravel()[cube[at[creased]]] = True
    return out


def cloud_noise(points: np.ndarray, samples: int = 1000, k: int = 6, tree: Optional[cKDTree] = None) -> float:
    """The median surface variation of the ``k`` nearest points (itself included) of up to
    ``samples`` evenly spread points of the (N, 3) cloud: about 0 for clean samples of a CAD
    surface, whose points lie mostly on smooth faces, and 0.04 or more for Gaussian noise of
    0.1 l and up (0.08 at l/4). The smallest neighbourhood that defines a plane, so a thin sheet,
    whose balls of l/2 hold both faces, still reads as clean (5 of the split's 7 sheets and
    perforated plates under l/2 thick: 0.0000)."""
    pts = np.asarray(points, dtype=np.float64)
    n = len(pts)
    if n < k:
        return 0.0
    at = np.unique(np.linspace(0, n - 1, min(samples, n)).astype(np.int64))
    tree = cKDTree(pts) if tree is None else tree
    _, nn = tree.query(pts[at], k)
    x = pts[nn] - pts[nn].mean(axis=1, keepdims=True)  # each neighbourhood about its own mean
    v = _variation_of_moments(np.full(len(x), float(k)), np.zeros((len(x), 3)), np.einsum("mki,mkj->mij", x, x))
    return float(np.median(v))
