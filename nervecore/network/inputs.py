"""What every backend receives for one cloud: :class:`NetworkInputs` (per-neighbour features,
pooling indices, M_o), computed here once in NumPy so every framework sees the same arrays."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy.spatial import cKDTree

from ..grid import Normalization, cube_index, normalization_for
from ..input_policy import voxel_representatives
from ..metrics import dilate_faces
from ..threads import knn_workers
from .config import CREASE_RADII, CREASE_SCALE, ModelConfig
from .variation import cloud_variation

__all__ = ["NetworkInputs", "check_points", "prepare_inputs", "lower_neighbours", "crease_channels"]


@dataclass(frozen=True)
class NetworkInputs:
    """Everything a backend needs for one point cloud, in the grid frame.

    ``features`` (N, k, F) float32 per-neighbour inputs (see :class:`ModelConfig`);
    ``cube`` (N,) int64 C-order flat cube index of each point (for mean pooling);
    ``inverse_count`` (r^3,) float32: 1 / points in the cube, 0 for empty cubes, so
    mean pooling is a scatter-add times this; ``mask_o`` (r, r, r) bool, M_o;
    ``points`` (N, 3) float64 grid-frame points; ``transform`` the input -> grid map;
    ``variation`` (N, 2) float32 surface variation of each point within l/2 and l (times
    ``CREASE_SCALE``) when the config has ``crease_features``, else None (kept so symmetric copies reuse it).
    """

    resolution: int
    features: np.ndarray
    cube: np.ndarray
    inverse_count: np.ndarray
    mask_o: np.ndarray
    points: np.ndarray
    transform: Normalization
    variation: Optional[np.ndarray] = None

    @property
    def num_points(self) -> int:
        return len(self.points)



def check_points(points, name: str = "points") -> np.ndarray:
    """A finite, non-empty (N, 3) float64 array, or a ValueError saying what is wrong."""
    try:
        arr = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} cannot be read as numbers ({exc})") from None
    if arr.ndim != 2 or arr.shape[-1] != 3:
        raise ValueError(f"{name} must be an (N, 3) array of xyz coordinates, got shape {arr.shape}")
    if len(arr) == 0:
        raise ValueError(f"{name} is empty: the network needs at least one point")
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        raise ValueError(f"{name} contains NaN or inf in {int(bad.sum())} of {len(arr)} rows (first: row {int(np.argmax(bad))})")
    return arr


def prepare_inputs(points, config: ModelConfig, transform: Optional[Normalization] = None) -> NetworkInputs:
    """Normalise a raw cloud (bbox centre, longest side to [-extent, extent]) and build the inputs.

    The normalised cloud first goes through the input policy (one point per voxel of
    ``config.input_voxel`` cube edges, :func:`nervecore.input_policy.voxel_representatives`),
    so density, duplicates and size do not change what the network sees; ``points`` of the
    result are the kept points. kNN uses a KD-tree over the cloud and includes each point itself
    (its row is zero in the (neighbour - point) channels); clouds with fewer than k points repeat
    neighbours, which the max over neighbours ignores. ``transform`` overrides the normalisation.
    """
    return _prepare(points, config, transform)[0]


def _prepare(points, config: ModelConfig, transform: Optional[Normalization] = None) -> tuple:
    """:func:`prepare_inputs` and the (N, k) neighbour indices it used."""
    pts = check_points(points)
    if transform is None:
        transform = normalization_for(pts, extent=config.extent)
    g = transform.to_grid(pts)
    if np.abs(g).max() > 1.0:
        raise ValueError("points leave the grid [-1, 1]^3 under the given transform")
    r = config.resolution
    if config.input_voxel > 0:
        g = g[voxel_representatives(g, config.input_voxel * 2.0 / r)]
    nn = _neighbour_indices(g, config.k)
    return _inputs_from_neighbours(g, nn, config, transform), nn


def crease_channels(g: np.ndarray, config: ModelConfig) -> Optional[np.ndarray]:
    """(N, 2) float32 surface variation of grid-frame points ``g`` (N, 3) within
    :data:`CREASE_RADII` cube edges times :data:`CREASE_SCALE`, or None when
    ``config.crease_features`` is off."""
    if not config.crease_features:
        return None
    cube = 2.0 / config.resolution
    return CREASE_SCALE * cloud_variation(g, [f * cube for f in CREASE_RADII])


# Points per block of the kNN queries and of the feature construction: big clouds are processed
# block by block, so the temporaries stay small (the (N, k) indices and (N, k, F) features are
# the only per-neighbour arrays ever held whole).
_BLOCK = 65536


def _neighbour_indices(g: np.ndarray, k: int) -> np.ndarray:
    """(N, k) int64 indices of each point's k nearest points (itself included; repeated when N < k).

    Queried in the tree's own (spatially sorted) order, block by block: the same neighbours as a
    query in input order, about half the CPU on a shuffled big cloud (cache locality), and no
    (N, k) distance array. The tree is scipy's sliding-midpoint one without compaction (a third
    less CPU than its default median tree on a million points; the same nearest neighbours, up to
    which of several equidistant points comes first). ``workers`` from
    :func:`nervecore.threads.knn_workers`.
    """
    n = len(g)
    k_eff = min(k, n)
    tree = cKDTree(g, balanced_tree=False, compact_nodes=False)
    workers = knn_workers(n)
    nn = np.empty((n, k_eff), dtype=np.int64)
    order = tree.indices  # the points in leaf order
    for b0 in range(0, n, _BLOCK):
        rows = order[b0 : b0 + _BLOCK]
        _, found = tree.query(g[rows], k=k_eff, workers=workers)
        nn[rows] = np.asarray(found, dtype=np.int64).reshape(len(rows), k_eff)
    if k_eff < k:
        nn = np.concatenate([nn, np.repeat(nn[:, :1], k - k_eff, axis=1)], axis=1)
    return nn


def _inputs_from_neighbours(g: np.ndarray, nn: np.ndarray, config: ModelConfig, transform: Normalization,
                            mask_o: Optional[np.ndarray] = None, variation: Optional[np.ndarray] = None) -> NetworkInputs:
    """The network inputs of grid-frame points ``g`` (N, 3) with neighbour indices ``nn`` (N, k);
    ``mask_o`` None = M_o of ``g``; ``variation`` the :func:`crease_channels` of ``g`` (computed
    here when the config wants them and none are given). (Neighbour indices and variations
    survive isometries, so symmetric copies of a cloud reuse them: see :meth:`Model.predict`.)
    Built block by block of points, in float32: (neighbour - point) * r, then (neighbour -
    centre of the point's cube) * r, then the neighbour's crease channels."""
    r = config.resolution
    n, k = nn.shape
    both = config.input_features == "both"
    if not config.crease_features:
        variation = None
    elif variation is None:
        variation = crease_channels(g, config)
    g32 = g.astype(np.float32)
    idx = cube_index(g, r)
    flat = (idx[:, 0] * r + idx[:, 1]) * r + idx[:, 2]
    centres = ((idx + 0.5) * (2.0 / r) - 1.0).astype(np.float32) if both else None
    del idx
    scale = np.float32(r)
    source = np.concatenate([g32, g32], axis=1) if both else g32  # what each neighbour contributes
    coords = source.shape[1]
    if variation is not None:
        source = np.concatenate([source, np.asarray(variation, dtype=np.float32)], axis=1)
    features = np.empty((n, k, source.shape[1]), dtype=np.float32)
    for b0 in range(0, n, _BLOCK):
        b1 = min(n, b0 + _BLOCK)
        out = features[b0:b1]
        np.take(source, nn[b0:b1], axis=0, out=out)  # (B, k, F) neighbour coordinates (and channels)
        xyz = out[..., :coords]
        xyz -= np.concatenate([g32[b0:b1], centres[b0:b1]], axis=1)[:, None, :] if both else g32[b0:b1, None, :]
        xyz *= scale
    counts = np.bincount(flat, minlength=r**3).astype(np.float32)
    inv = np.divide(1.0, counts, out=np.zeros_like(counts), where=counts > 0)
    return NetworkInputs(
        resolution=r,
        features=features,
        cube=flat,
        inverse_count=inv,
        mask_o=dilate_faces((counts > 0).reshape(r, r, r)) if mask_o is None else np.asarray(mask_o, dtype=bool),
        points=g,
        transform=transform,
        variation=variation,
    )



def lower_neighbours(flat: np.ndarray, resolution: int) -> np.ndarray:
    """(n, 3) flat indices of each cube's lower neighbour along axes i, j, k; ``r^3`` (one past
    the grid: a zero feature row) where the cube lies on the lower boundary of that axis.

    The orientation decoder reads ``concat(feature[cube], feature[lower neighbour])``.
    """
    r = int(resolution)
    flat = np.asarray(flat, dtype=np.int64)
    coord = np.stack(np.unravel_index(flat, (r, r, r)), axis=1)
    strides = np.array([r * r, r, 1], dtype=np.int64)
    return np.where(coord > 0, flat[:, None] - strides, r**3)

