"""Ground truth for training: :class:`Targets` of a shape's curves, :class:`PreparedSample`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import List

import numpy as np

from ..grid import NerveGrid, Normalization
from .inputs import NetworkInputs

__all__ = ["Targets", "PreparedSample", "prepare_targets", "check_curves_input"]


@dataclass(frozen=True)
class Targets:
    """Ground truth for one shape: ``occupancy`` (r, r, r) and ``orientation`` (r, r, r, 3)
    as float32 0/1, ``points`` (r, r, r, 3) float32 cube-local [-1, 1] edge points (0 where
    unoccupied), ``mask_e`` (r, r, r) bool = GT occupancy (M_e = M_p during training), and
    the GT ``grid`` itself."""

    occupancy: np.ndarray
    orientation: np.ndarray
    points: np.ndarray
    mask_e: np.ndarray
    grid: NerveGrid



@dataclass(frozen=True)
class PreparedSample:
    """A training sample whose network inputs and targets are already computed."""

    inputs: NetworkInputs
    targets: Targets



def prepare_targets(curves, transform: Normalization, resolution: int) -> Targets:
    """Encode a shape's curves (input frame, like its points) with the points' normalisation."""
    from ..grid import encode

    polys = check_curves_input(curves)
    grid = encode([transform.to_grid(c) for c in polys], resolution)
    grid.transform = transform
    occ = grid.occupancy
    local = np.zeros((resolution,) * 3 + (3,), dtype=np.float32)
    if occ.any():
        local[occ] = np.clip(grid.grid_to_local(grid.occupied_points(), grid.occupied_indices()), -1.0, 1.0)
    return Targets(
        occupancy=occ.astype(np.float32),
        orientation=(grid.orientation & occ[..., None]).astype(np.float32),
        points=local,
        mask_e=occ.copy(),
        grid=grid,
    )


def check_curves_input(curves) -> List[np.ndarray]:
    """Curves as a list of finite (n, 3) float64 polylines (before normalisation)."""
    from ..grid import check_finite_polylines

    return check_finite_polylines(curves)

