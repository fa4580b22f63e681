"""Dense network outputs (:class:`NetworkOutputs`) and their conversion to a :class:`NerveGrid`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..grid import NerveGrid, lower_neighbour_occupied
from .inputs import NetworkInputs

__all__ = ["NetworkOutputs", "outputs_to_grid", "check_mask"]


@dataclass(frozen=True)
class NetworkOutputs:
    """Dense network outputs: ``occupancy_prob`` (r, r, r), 0 outside M_o;
    ``orientation_prob`` (r, r, r, 3) and ``points`` (r, r, r, 3) cube-local, clipped to
    [-1, 1], both 0 outside M_e; ``mask_e`` (r, r, r) bool the cubes they were decoded for.
    A face on the grid's lower boundary is decoded against a zero neighbour feature."""

    occupancy_prob: np.ndarray
    orientation_prob: np.ndarray
    points: np.ndarray
    mask_e: np.ndarray



def outputs_to_grid(outputs: NetworkOutputs, inputs: NetworkInputs, threshold: float,
                    occupied: Optional[np.ndarray] = None) -> NerveGrid:
    """Dense network outputs -> a valid :class:`NerveGrid` (grid frame, carrying the transform).

    Occupancy = prob >= threshold inside M_o, or the (r, r, r) ``occupied`` mask inside M_o
    when given (e.g. the M_e of a prediction with crease recovery: cubes below the threshold
    whose orientation and point were decoded); a face flag needs prob >= threshold and both
    of its cubes occupied; points of occupied cubes are mapped from cube-local coordinates
    (unoccupied cubes hold zeros).
    """
    r = inputs.resolution
    occ_p = np.asarray(outputs.occupancy_prob, dtype=np.float64).reshape(r, r, r)
    ori_p = np.asarray(outputs.orientation_prob, dtype=np.float64).reshape(r, r, r, 3)
    local = np.asarray(outputs.points, dtype=np.float64).reshape(r, r, r, 3)
    occ_p = np.where(inputs.mask_o, occ_p, 0.0)
    occ = occ_p >= threshold if occupied is None else check_mask(occupied, r, "occupied") & inputs.mask_o
    ori = (ori_p >= threshold) & occ[..., None] & lower_neighbour_occupied(occ)
    grid = NerveGrid.empty(r)
    grid.occupancy = occ
    grid.orientation = ori
    pts = np.zeros((r, r, r, 3))
    if occ.any():
        pts[occ] = grid.local_to_grid(np.clip(local[occ], -1.0, 1.0), np.argwhere(occ))
    grid.points = pts
    grid.occupancy_prob = occ_p
    grid.orientation_prob = ori_p
    grid.transform = inputs.transform
    return grid



def check_mask(mask, resolution: int, name: str = "mask") -> np.ndarray:
    """A cube mask as (r, r, r) bool (a flat (r^3,) one is reshaped), or a ValueError naming it."""
    r = int(resolution)
    m = np.asarray(mask)
    if m.shape not in ((r, r, r), (r**3,)):
        raise ValueError(f"{name} must have shape {(r, r, r)}, got {m.shape}")
    return m.astype(bool).reshape(r, r, r)
