"""Ground truth for training: :class:`Targets` of a shape's curves, :class:`PreparedSample`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import List

import numpy as np

from ..grid import NerveGrid, Normalization
from .inputs import NetworkInputs, lower_neighbours
from .outputs import check_mask

__all__ = ["Targets", "PreparedSample", "TrainingCubes", "training_cubes", "prepare_targets", "check_curves_input"]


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



@dataclass(frozen=True)
class TrainingCubes:
    """Which cubes each decoder is trained on, and their ground truth, for one shape: occupancy
    on M_o (``flat_o``, ``gt_occ`` (n_o,)); orientation and point on M_e = M_p, the GT occupied
    cubes (teacher forcing: ``flat_e``, their ``lower_e`` neighbours (n_e, 3) as in
    :func:`~nervecore.network.lower_neighbours`, ``gt_ori`` (n_e, 3), ``gt_pnt`` (n_e, 3))."""

    flat_o: np.ndarray
    gt_occ: np.ndarray
    flat_e: np.ndarray
    lower_e: np.ndarray
    gt_ori: np.ndarray
    gt_pnt: np.ndarray


def training_cubes(inputs: NetworkInputs, targets: Targets) -> TrainingCubes:
    """The masks of the paper's losses, the same for every backend (see :class:`TrainingCubes`)."""
    r = inputs.resolution
    flat_o = np.flatnonzero(inputs.mask_o)
    flat_e = np.flatnonzero(check_mask(targets.mask_e, r, "targets.mask_e"))
    return TrainingCubes(
        flat_o=flat_o,
        gt_occ=targets.occupancy.reshape(-1)[flat_o],
        flat_e=flat_e,
        lower_e=lower_neighbours(flat_e, r),
        gt_ori=targets.orientation.reshape(-1, 3)[flat_e],
        gt_pnt=targets.points.reshape(-1, 3)[flat_e],
    )
