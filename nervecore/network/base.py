"""The NerVE network's backend-neutral half: config, registry, network inputs, weights, outputs.

Paper Sec. 3.2 and supplement A.1. A backend (``backends/nervecore_torch``,
``backends/nervecore_jax``) implements only the layers: it receives ready NumPy arrays
(:class:`NetworkInputs`, :class:`Targets`) computed here, and returns dense NumPy arrays
(:class:`NetworkOutputs`), so every framework sees the same kNN, pooling indices and masks
and differs only in the arithmetic.

Contract for a backend class (a subclass of :class:`Model`)::

    _set_weights(weights)        # named float32 arrays in the layout of weight_shapes(config)
    _get_weights() -> dict       # the same names and shapes
    _forward(inputs, mask_e)     # -> NetworkOutputs; mask_e None = predicted occupancy (inference)
    _train_step(inputs, targets) # one Adam step (batch 1) -> dict of float losses
    _train_batch(batch, count, world_size)  # one Adam step on several samples (optional; see fit)
    _get_optimizer_state() / _set_optimizer_state(state)   # Adam moments, same names (optional)

Weight layout (shared by every backend, see :func:`weight_shapes`): dense layers compute
``y = x @ W + b`` with ``W`` of shape (in, out); 3x3x3 convolutions are cross-correlations
with ``W`` of shape (3, 3, 3, in, out) indexed (di, dj, dk) along the grid axes (i, j, k)
and zero padding 1. Initial weights are drawn here with NumPy, so ``create_model(b, seed=s)``
gives the same network for every backend ``b``.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import json
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, Iterable, List, Optional

import numpy as np
from scipy.spatial import cKDTree

from ..grid import NerveGrid, cube_index, lower_neighbour_occupied
from ..input_policy import DEFAULT_VOXEL, voxel_representatives
from ..metrics import dilate_faces
from ..threads import knn_workers
from ..grid import Normalization, normalization_for

__all__ = [
    "ModelConfig",
    "Model",
    "NetworkInputs",
    "Targets",
    "NetworkOutputs",
    "PreparedSample",
    "available_backends",
    "create_model",
    "load_model",
    "default_weights_path",
    "prepare_inputs",
    "prepare_targets",
    "init_weights",
    "weight_shapes",
    "read_weights",
    "check_weights_file",
    "write_weights",
    "lower_neighbours",
    "outputs_to_grid",
    "check_points",
    "check_tta",
]

WEIGHTS_FORMAT = "nervecore.weights"
WEIGHTS_VERSION = 1
#: Upper bounds of the integer options of :class:`ModelConfig` (memory grows as resolution^3 x width).
CONFIG_LIMITS = {"resolution": 256, "width": 1024, "k": 64, "point_layers": 32, "conv_layers": 32,
                 "decoder_layers": 32}
#: A weights file may declare at most this many bytes of arrays (checked before decompressing).
MAX_WEIGHTS_BYTES = 1 << 30
_META = {"__format__": "U", "__version__": "iu", "__config__": "U", "__extra__": "U"}
_COUNTERS = ("seed", "epochs_trained", "steps_trained", "epoch_step")
ENTRY_POINT_GROUP = "nervecore.backends"

# name -> (module:attribute of the Model subclass, pip extra, framework module it needs).
# Entry points in the group ``nervecore.backends`` override / extend this map.
_BUILTIN_BACKENDS: Dict[str, tuple] = {
    "torch": ("nervecore_torch:TorchModel", "torch", "torch"),
    "jax": ("nervecore_jax:JaxModel", "jax", "jax"),
    "numpy": ("nervecore.numpy_backend:NumpyModel", "", "numpy"),  # prediction only, no framework
}

# The packaged default weights live here, one file per resolution (default-r32.npz ships with the package).
_WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "weights"


# ---------------------------------------------------------------------- config
@dataclass(frozen=True)
class ModelConfig:
    """Architecture and training hyper-parameters; ``width=128`` is the paper's configuration.

    ``input_features``: ``"both"`` feeds each neighbour as (neighbour - point) * r and
    (neighbour - centre of the point's cube) * r (6 channels; the authors' point network uses
    the second form, and without it a shared encoder cannot place the edge point inside its
    cube); ``"point"`` feeds only (neighbour - point) * r (3 channels, the paper's text).
    ``separate_encoders`` gives each decoder its own encoder, as the authors' three networks.
    ``input_voxel``: the input policy (:mod:`nervecore.input_policy`): every cloud, in training
    and use, is thinned to one point per voxel of ``input_voxel`` cube edges (0 = off).
    """

    resolution: int = 32
    width: int = 32
    k: int = 8
    point_layers: int = 4
    conv_layers: int = 3
    decoder_layers: int = 5
    negative_slope: float = 0.01
    input_features: str = "both"
    separate_encoders: bool = False
    learning_rate: float = 5e-4
    threshold: float = 0.5
    extent: float = 0.9
    input_voxel: float = DEFAULT_VOXEL

    def __post_init__(self) -> None:
        for name in ("resolution", "width", "k", "point_layers", "conv_layers", "decoder_layers"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"model config: {name} must be a positive int, got {v!r}")
            if v > CONFIG_LIMITS[name]:
                raise ValueError(f"model config: {name} {v} is over the supported {CONFIG_LIMITS[name]}")
            object.__setattr__(self, name, int(v))
        if self.decoder_layers < 1:
            raise ValueError("model config: decoder_layers must be >= 1")
        if self.input_features not in ("both", "point"):
            raise ValueError(f"model config: input_features must be 'both' or 'point', got {self.input_features!r}")
        for name, lo, hi in (("threshold", 0.0, 1.0), ("extent", 0.0, 1.0)):
            v = float(getattr(self, name))
            if not lo < v <= hi:
                raise ValueError(f"model config: {name} must lie in ({lo}, {hi}], got {v!r}")
            object.__setattr__(self, name, v)
        v = float(self.input_voxel)
        if not (math.isfinite(v) and 0.0 <= v <= 1.0):
            raise ValueError(f"model config: input_voxel must lie in [0, 1] cube edges, got {self.input_voxel!r}")
        object.__setattr__(self, "input_voxel", v)
        for name in ("negative_slope", "learning_rate"):
            v = float(getattr(self, name))
            if not math.isfinite(v) or v < 0 or (name == "learning_rate" and v == 0):
                raise ValueError(f"model config: {name} must be finite and {'positive' if name == 'learning_rate' else '>= 0'}, got {v!r}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "separate_encoders", bool(self.separate_encoders))

    @property
    def in_features(self) -> int:
        return 6 if self.input_features == "both" else 3

    @property
    def num_encoders(self) -> int:
        return 3 if self.separate_encoders else 1

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"model config: unknown option(s) {', '.join(unknown)}; known: {', '.join(sorted(names))}")
        return cls(**d)


# ---------------------------------------------------------------------- weights
def weight_shapes(config: ModelConfig) -> Dict[str, tuple]:
    """Names and shapes of every parameter, in a fixed order (the shared weight layout).

    ``encoder{e}.point{i}`` (dense, per neighbour), ``encoder{e}.conv{i}`` (3x3x3 conv),
    ``occupancy{i}``, ``orientation{i}``, ``point{i}`` (decoders); each with ``.weight`` and
    ``.bias``. Encoder ``e`` feeds decoders occupancy/orientation/point for e = 0/1/2 when
    separate, else encoder 0 feeds all three.
    """
    c = config.width
    shapes: Dict[str, tuple] = {}
    for e in range(config.num_encoders):
        fan = config.in_features
        for i in range(config.point_layers):
            shapes[f"encoder{e}.point{i}.weight"] = (fan, c)
            shapes[f"encoder{e}.point{i}.bias"] = (c,)
            fan = c
        for i in range(config.conv_layers):
            shapes[f"encoder{e}.conv{i}.weight"] = (3, 3, 3, c, c)
            shapes[f"encoder{e}.conv{i}.bias"] = (c,)
    for name, fan_in, out in (("occupancy", c, 1), ("orientation", 2 * c, 1), ("point", c, 3)):
        fan = fan_in
        for i in range(config.decoder_layers):
            last = i == config.decoder_layers - 1
            width = out if last else c
            shapes[f"{name}{i}.weight"] = (fan, width)
            shapes[f"{name}{i}.bias"] = (width,)
            fan = width
    return shapes


def init_weights(config: ModelConfig, seed: int = 0) -> Dict[str, np.ndarray]:
    """Initial weights, the same for every backend: uniform He init for layers followed by a
    LeakyReLU, gain 1 for the decoders' last layers (no activation), zero biases."""
    rng = np.random.default_rng(seed)
    leaky_gain = math.sqrt(2.0 / (1.0 + config.negative_slope**2))
    last = {f"{d}{config.decoder_layers - 1}.weight" for d in ("occupancy", "orientation", "point")}
    out = {}
    for name, shape in weight_shapes(config).items():
        if name.endswith(".bias"):
            out[name] = np.zeros(shape, dtype=np.float32)
        else:
            fan_in = int(np.prod(shape[:-1]))
            bound = (1.0 if name in last else leaky_gain) * math.sqrt(3.0 / fan_in)
            out[name] = rng.uniform(-bound, bound, size=shape).astype(np.float32)
    return out


def _check_weights(weights: Dict[str, np.ndarray], config: ModelConfig, source: str) -> Dict[str, np.ndarray]:
    shapes = weight_shapes(config)
    missing = [n for n in shapes if n not in weights]
    extra = [n for n in weights if n not in shapes]
    if missing or extra:
        parts = []
        if missing:
            parts.append(f"missing {', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''}")
        if extra:
            parts.append(f"unexpected {', '.join(extra[:5])}{' ...' if len(extra) > 5 else ''}")
        raise ValueError(f"{source}: weights do not match the config ({'; '.join(parts)})")
    out = {}
    for name, shape in shapes.items():
        w = np.asarray(weights[name])
        if w.shape != shape:
            raise ValueError(f"{source}: weight {name} has shape {w.shape}, the config needs {shape}")
        if not np.all(np.isfinite(w)):
            raise ValueError(f"{source}: weight {name} contains NaN or inf")
        out[name] = w.astype(np.float32)
    return out


def write_weights(
    path: str | os.PathLike,
    config: ModelConfig,
    weights: Dict[str, np.ndarray],
    optimizer: Optional[Dict[str, np.ndarray]] = None,
    extra: Optional[dict] = None,
) -> Path:
    """Write one .npz at exactly ``path``: the named float32 weights, the config as JSON.

    Keys: ``__format__``, ``__version__``, ``__config__`` (JSON), ``__extra__`` (JSON, e.g. the
    epoch of a checkpoint), every weight by its name, and optionally the Adam state as
    ``adam.step`` plus ``adam.m.<name>`` / ``adam.v.<name>``. Atomic: never half-written.
    """
    from ..io import atomic_write

    path = Path(path)
    weights = _check_weights(weights, config, "write_weights")
    data: Dict[str, np.ndarray] = {
        "__format__": np.array(WEIGHTS_FORMAT),
        "__version__": np.array(WEIGHTS_VERSION),
        "__config__": np.array(json.dumps(config.to_dict(), sort_keys=True)),
        "__extra__": np.array(json.dumps(extra or {}, sort_keys=True)),
    }
    data.update(weights)
    if optimizer:
        for key, value in optimizer.items():
            data[f"adam.{key}"] = np.asarray(value, dtype=np.float32)
    with atomic_write(path, "wb") as fh:
        np.savez(fh, **data)
    return path


def check_weights_file(path: str | os.PathLike) -> Dict[str, tuple]:
    """Validate a weights file from its zip directory and array headers alone, before any array
    is decompressed: ``{name: (shape, dtype)}``. ``ValueError`` naming the file when it is not an
    .npz, declares more than :data:`MAX_WEIGHTS_BYTES`, lacks the format key, has metadata that are
    not scalars of the right type, or arrays that are not floating-point numbers."""
    from ..safe_npz import inspect_npz

    headers = inspect_npz(path, MAX_WEIGHTS_BYTES)
    if "__format__" not in headers or "__config__" not in headers:
        raise ValueError(f"{path} is not a nervecore weights file (no __format__ / __config__)")
    for name, (shape, dtype) in headers.items():
        if name in _META:
            if shape != () or dtype.kind not in _META[name] or dtype.itemsize > 4 << 20:
                raise ValueError(f"{path}: {name} must be a scalar {'string' if _META[name] == 'U' else 'int'}, "
                                 f"got dtype {dtype} shape {shape}")
        elif dtype.kind != "f":
            raise ValueError(f"{path}: array {name} has dtype {dtype}, expected floating-point numbers")
    return headers


def _json_object(path: Path, name: str, text: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: {name} is not valid JSON ({exc})") from None
    if not isinstance(value, dict):
        raise ValueError(f"{path}: {name} must be a JSON object, got a {type(value).__name__}")
    return value


def read_weights(path: str | os.PathLike) -> tuple:
    """Read a file written by :func:`write_weights` -> (config, weights, optimizer or None, extra).

    Everything is validated first (:func:`check_weights_file`, then the config and counters);
    any problem - truncation, flipped bits, a foreign file, out-of-range options - is one
    ``ValueError`` naming the file.
    """
    from ..safe_npz import load_npz

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no weights file at {path}")
    try:
        check_weights_file(path)
        d = load_npz(path, max_bytes=MAX_WEIGHTS_BYTES)
    except ValueError as exc:
        msg = str(exc)
        if "not a nervecore weights file" in msg:
            raise
        raise ValueError(f"cannot read weights file {path}: {msg.removeprefix(f'{path}: ')}") from None
    if str(d["__format__"]) != WEIGHTS_FORMAT:
        raise ValueError(f"{path} is not a nervecore weights file")
    version = int(d["__version__"]) if "__version__" in d else 0
    if version > WEIGHTS_VERSION:
        raise ValueError(f"{path}: weights format version {version} is newer than this nervecore ({WEIGHTS_VERSION})")
    raw_config = _json_object(path, "the config", str(d["__config__"]))
    if "input_voxel" not in raw_config:
        raw_config["input_voxel"] = 0.0  # written before the input policy: trained on every point
    extra = _json_object(path, "the extra data", str(d["__extra__"])) if "__extra__" in d else {}
    for key in _COUNTERS:
        v = extra.get(key, 0)
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ValueError(f"{path}: {key} must be a non-negative int, got {v!r}")
    try:
        config = ModelConfig.from_dict(raw_config)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"cannot read weights file {path}: {exc}") from None
    weights = {n: d[n] for n in d if not n.startswith("__") and not n.startswith("adam.")}
    opt = {n[5:]: d[n] for n in d if n.startswith("adam.")}
    return config, _check_weights(weights, config, str(path)), (opt or None), extra


# ---------------------------------------------------------------------- network inputs
@dataclass(frozen=True)
class NetworkInputs:
    """Everything a backend needs for one point cloud, in the grid frame.

    ``features`` (N, k, F) float32 per-neighbour inputs (see :class:`ModelConfig`);
    ``cube`` (N,) int64 C-order flat cube index of each point (for mean pooling);
    ``inverse_count`` (r^3,) float32: 1 / points in the cube, 0 for empty cubes, so
    mean pooling is a scatter-add times this; ``mask_o`` (r, r, r) bool, M_o;
    ``points`` (N, 3) float64 grid-frame points; ``transform`` the input -> grid map.
    """

    resolution: int
    features: np.ndarray
    cube: np.ndarray
    inverse_count: np.ndarray
    mask_o: np.ndarray
    points: np.ndarray
    transform: Normalization

    @property
    def num_points(self) -> int:
        return len(self.points)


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
class NetworkOutputs:
    """Dense network outputs: ``occupancy_prob`` (r, r, r), 0 outside M_o;
    ``orientation_prob`` (r, r, r, 3) and ``points`` (r, r, r, 3) cube-local, clipped to
    [-1, 1], both 0 outside M_e; ``mask_e`` (r, r, r) bool the cubes they were decoded for.
    A face on the grid's lower boundary is decoded against a zero neighbour feature."""

    occupancy_prob: np.ndarray
    orientation_prob: np.ndarray
    points: np.ndarray
    mask_e: np.ndarray


@dataclass(frozen=True)
class PreparedSample:
    """A training sample whose network inputs and targets are already computed."""

    inputs: NetworkInputs
    targets: Targets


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
                            mask_o: Optional[np.ndarray] = None) -> NetworkInputs:
    """The network inputs of grid-frame points ``g`` (N, 3) with neighbour indices ``nn`` (N, k);
    ``mask_o`` None = M_o of ``g``. (Neighbour indices survive isometries, so symmetric copies of
    a cloud reuse them: see :meth:`Model.predict`.) Built block by block of points, in float32:
    (neighbour - point) * r, then (neighbour - centre of the point's cube) * r."""
    r = config.resolution
    n, k = nn.shape
    both = config.input_features == "both"
    g32 = g.astype(np.float32)
    idx = cube_index(g, r)
    flat = (idx[:, 0] * r + idx[:, 1]) * r + idx[:, 2]
    centres = ((idx + 0.5) * (2.0 / r) - 1.0).astype(np.float32) if both else None
    del idx
    scale = np.float32(r)
    source = np.concatenate([g32, g32], axis=1) if both else g32  # what each neighbour contributes
    features = np.empty((n, k, source.shape[1]), dtype=np.float32)
    for b0 in range(0, n, _BLOCK):
        b1 = min(n, b0 + _BLOCK)
        out = features[b0:b1]
        np.take(source, nn[b0:b1], axis=0, out=out)  # (B, k, F) neighbour coordinates
        out -= np.concatenate([g32[b0:b1], centres[b0:b1]], axis=1)[:, None, :] if both else g32[b0:b1, None, :]
        out *= scale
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
    )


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


def outputs_to_grid(outputs: NetworkOutputs, inputs: NetworkInputs, threshold: float) -> NerveGrid:
    """Dense network outputs -> a valid :class:`NerveGrid` (grid frame, carrying the transform).

    Occupancy = prob >= threshold inside M_o; a face flag needs prob >= threshold and both
    of its cubes occupied; points of occupied cubes are mapped from cube-local coordinates
    (unoccupied cubes hold zeros).
    """
    r = inputs.resolution
    occ_p = np.asarray(outputs.occupancy_prob, dtype=np.float64).reshape(r, r, r)
    ori_p = np.asarray(outputs.orientation_prob, dtype=np.float64).reshape(r, r, r, 3)
    local = np.asarray(outputs.points, dtype=np.float64).reshape(r, r, r, 3)
    occ_p = np.where(inputs.mask_o, occ_p, 0.0)
    occ = occ_p >= threshold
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


# ---------------------------------------------------------------------- the model
MAX_TTA = 48  # the signed axis permutations (nervecore.symmetry)


def check_tta(tta) -> int:
    """The number of test-time symmetry copies as an int in 1..48, or a ValueError."""
    if isinstance(tta, bool) or not isinstance(tta, (int, np.integer)) or not 1 <= tta <= MAX_TTA:
        raise ValueError(f"tta must be an int from 1 (off) to {MAX_TTA} (all signed axis permutations), got {tta!r}")
    return int(tta)


class Model:
    """A NerVE network; a backend subclasses it and implements the underscored methods.

    Use :func:`create_model` / :func:`load_model` rather than the constructor.
    """

    backend: str = "?"

    def __init__(self, config: ModelConfig, seed: int = 0, weights: Optional[Dict[str, np.ndarray]] = None) -> None:
        if not isinstance(config, ModelConfig):
            raise TypeError(f"config must be a ModelConfig, got {type(config).__name__}")
        self.config = config
        self.seed = int(seed)
        self.epochs_trained = 0
        self.steps_trained = 0
        self.epoch_step = 0  # steps done in the current, unfinished epoch (mid-epoch checkpoints)
        self.ema: Optional[Dict[str, np.ndarray]] = None  # exponential moving average of the weights
        self.ema_decay = 0.0
        self.warmup = 0  # steps of linear learning-rate warm-up (0: none); see lr_scale
        self._build(weights if weights is not None else init_weights(config, self.seed))

    # -- backend hooks ---------------------------------------------------------------
    def _build(self, weights: Dict[str, np.ndarray]) -> None:
        """Create framework state (parameters, optimizer) from named weights."""
        raise NotImplementedError

    def _get_weights(self) -> Dict[str, np.ndarray]:
        raise NotImplementedError

    def _set_weights(self, weights: Dict[str, np.ndarray]) -> None:
        raise NotImplementedError

    def _forward(self, inputs: NetworkInputs, mask_e: Optional[np.ndarray] = None) -> NetworkOutputs:
        raise NotImplementedError

    def _train_step(self, inputs: NetworkInputs, targets: Targets) -> Dict[str, float]:
        raise NotImplementedError

    def _get_optimizer_state(self) -> Optional[Dict[str, np.ndarray]]:
        """Adam state as ``step`` (scalar) and ``m.<name>`` / ``v.<name>``, or None before training."""
        return None

    def _set_optimizer_state(self, state: Dict[str, np.ndarray]) -> None:
        pass

    # -- public API --------------------------------------------------------------------
    @property
    def resolution(self) -> int:
        return self.config.resolution

    def get_weights(self) -> Dict[str, np.ndarray]:
        """Named float32 copies of every parameter (the shared layout)."""
        return {n: np.array(w, dtype=np.float32) for n, w in self._get_weights().items()}

    def set_weights(self, weights: Dict[str, np.ndarray]) -> None:
        self._set_weights(_check_weights(weights, self.config, "set_weights"))

    def predict(self, points, tta: int = 1) -> NerveGrid:
        """Predict the NerVE grid of a raw point cloud (N, 3) in any frame.

        The cloud is normalised internally; the grid is in grid coordinates and its
        ``transform`` maps input-frame coordinates into it (``grid.transform.to_input`` maps back).

        ``tta``: test-time symmetry averaging over K = ``tta`` copies (an int in 1..48; 1, the
        default, is the plain prediction). The rule: the cloud is normalised and thinned once;
        copy k sees the grid-frame points ``g @ P_k.T`` for the k-th of
        :func:`nervecore.symmetry.signed_permutations` (identity first, then flips), with the
        original kNN (isometries keep neighbours) and M_o moved by ``P_k``. Every copy decodes
        orientation and point on all of its M_o cubes; its dense outputs are mapped back by
        ``P_k^-1`` (:func:`nervecore.symmetry.apply_to_grid_arrays`) and occupancy, orientation
        and cube-local point are averaged over the K copies. Then M_e = averaged occupancy >=
        threshold and the grid is built from the averages as in the plain prediction. With
        K = 48 (the whole group) the prediction is equivariant: predicting ``P`` applied to the
        cloud gives ``P`` applied to the grid. Costs about K network passes.
        """
        k = check_tta(tta)
        if k == 1:
            inputs = prepare_inputs(points, self.config)
            return outputs_to_grid(self._forward(inputs), inputs, self.config.threshold)
        inputs, nn = _prepare(points, self.config)
        return outputs_to_grid(self._forward_tta(inputs, nn, k), inputs, self.config.threshold)

    def _forward_tta(self, inputs: NetworkInputs, nn: np.ndarray, k: int) -> NetworkOutputs:
        """The averaged dense outputs of the first ``k`` symmetric copies (see :meth:`predict`)."""
        from ..symmetry import apply_to_cubes, apply_to_grid_arrays, invert, signed_permutations

        r = inputs.resolution
        occ = np.zeros((r, r, r))
        ori = np.zeros((r, r, r, 3))
        local = np.zeros((r, r, r, 3))
        for matrix in signed_permutations()[:k]:
            mask_k = apply_to_cubes(inputs.mask_o, matrix)
            inputs_k = _inputs_from_neighbours(inputs.points @ matrix.T, nn, self.config, inputs.transform, mask_k)
            out = self._forward(inputs_k, mask_e=mask_k)
            o, f, p = apply_to_grid_arrays(np.asarray(out.occupancy_prob, dtype=np.float64).reshape(r, r, r),
                                           np.asarray(out.orientation_prob, dtype=np.float64).reshape(r, r, r, 3),
                                           np.asarray(out.points, dtype=np.float64).reshape(r, r, r, 3),
                                           invert(matrix))
            occ += o
            ori += f
            local += p
        occ = np.where(inputs.mask_o, occ / k, 0.0)
        mask_e = occ >= self.config.threshold
        ori = np.where(mask_e[..., None], ori / k, 0.0)
        local = np.where(mask_e[..., None], local / k, 0.0)
        return NetworkOutputs(occupancy_prob=occ, orientation_prob=ori, points=local, mask_e=mask_e)

    def predict_inputs(self, inputs: NetworkInputs, mask_e: Optional[np.ndarray] = None) -> NetworkOutputs:
        """Raw dense outputs for prepared inputs (``mask_e`` None = predicted occupancy)."""
        return self._forward(inputs, mask_e)

    def prepare(self, sample) -> tuple:
        """(NetworkInputs, Targets) of an object with ``points`` and ``curves`` (input frame);
        a :class:`PreparedSample` passes through (so callers can cache preparation)."""
        from ..prefetch import prepare_sample

        return prepare_sample(sample, self.config)

    def fit(
        self,
        samples: Iterable,
        epochs: int = 1,
        shuffle: bool = True,
        progress: Optional[Callable[[int, int, Dict[str, float]], None]] = None,
        cache: bool = False,
        ema_decay: Optional[float] = None,
        batch_size: int = 1,
        rank: int = 0,
        world_size: int = 1,
        workers: int = 0,
    ) -> List[float]:
        """Train with Adam; returns the mean total loss of each epoch (over its steps).

        ``samples``: any iterable of objects with ``points`` (N, 3) and ``curves`` (polylines,
        same frame); a one-shot iterator is materialised when ``epochs > 1``. Sequences are
        shuffled per epoch with a generator seeded by (seed, epochs trained so far), so
        ``fit(s, 2)`` equals ``fit(s, 1); fit(s, 1)``. ``progress(step, total, losses)`` is
        called after every step (total: steps of the epoch, None when unknown). ``cache``
        keeps the prepared inputs in memory between epochs (kNN and GT encoding run once per
        shape). A ``samples.set_epoch(n)`` method, if any, is called before each epoch (n =
        epochs trained).

        Batches (:mod:`nervecore.sampler`): each step takes a global batch of ``batch_size *
        world_size`` samples of the epoch's order; this process (``rank`` of ``world_size``
        data-parallel ranks, whose gradients the backend sums, e.g. torch.distributed) trains
        on its slice. The loss of a step is the mean over the global batch of each sample's
        loss (the per-sample losses of batch 1); ``batch_size=1`` on one rank is exactly the
        batch-1 training. ``workers`` N > 0 prepares the inputs in N processes ahead of the
        network step (:mod:`nervecore.prefetch`; the same results for every N).

        Resumable mid-epoch: ``epoch_step`` counts the steps done in the current epoch (saved in
        checkpoints); an unfinished epoch continues with the rest of the same shuffled order
        (resume with the same global batch). ``ema_decay`` (e.g. 0.999) keeps ``self.ema``, an
        exponential moving average of the weights updated after every step (the first step
        starts it at the weights).
        """
        from ..prefetch import prepared as prepared_stream
        from ..sampler import check_batch, epoch_order, num_steps, step_indices

        if ema_decay is not None:
            if not 0.0 <= float(ema_decay) < 1.0:
                raise ValueError(f"ema_decay must lie in [0, 1), got {ema_decay!r}")
            self.ema_decay = float(ema_decay)
        if isinstance(epochs, bool) or not isinstance(epochs, (int, np.integer)) or epochs < 0:
            raise ValueError(f"epochs must be a non-negative int, got {epochs!r}")
        check_batch(batch_size, rank, world_size)
        if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 0:
            raise ValueError(f"workers must be an int >= 0, got {workers!r}")
        indexable = hasattr(samples, "__len__") and hasattr(samples, "__getitem__")
        if (world_size > 1 or workers) and not indexable:
            samples = list(samples)
            indexable = True
        if epochs > 1 and iter(samples) is samples:
            samples = list(samples)
            indexable = True
        prepared: Dict[int, tuple] = {}
        history = []
        for _ in range(int(epochs)):
            if hasattr(samples, "set_epoch"):  # e.g. nervecore.data.Dataset: per-epoch augmentation
                samples.set_epoch(self.epochs_trained)
            start = self.epoch_step
            if not indexable:
                if start:
                    raise ValueError("resuming mid-epoch needs an indexable training set (len and [])")
                losses = self._fit_stream(samples, batch_size, progress)
            else:
                n = len(samples)
                order = epoch_order(n, self.seed, self.epochs_trained, shuffle)
                total = num_steps(n, batch_size, world_size)
                steps = [step_indices(order, s, batch_size, rank, world_size) for s in range(start, total)]
                mine = [int(i) for idx, _ in steps for i in idx]
                need = [i for i in mine if not (cache and i in prepared)]
                stream = prepared_stream(samples, need, self.config, workers, epoch=self.epochs_trained,
                                         local=lambda i: self.prepare(samples[i]))
                losses = []
                try:
                    for step, (idx, count) in enumerate(steps, start):
                        batch = []
                        for i in (int(j) for j in idx):
                            if cache and i in prepared:
                                batch.append(prepared[i])
                                continue
                            j, item = next(stream)
                            assert j == i, (j, i)
                            if cache:
                                prepared[i] = item
                            batch.append(item)
                        parts = self._step(batch, count, world_size)
                        self.epoch_step = step + 1
                        losses.append(parts["loss"])
                        if progress is not None:
                            progress(step + 1, total, parts)
                finally:
                    stream.close()
            if not losses and not start:
                raise ValueError("fit got no training samples")
            self.epochs_trained += 1
            self.epoch_step = 0
            history.append(float(np.mean(losses)) if losses else float("nan"))
        return history

    def _fit_stream(self, samples: Iterable, batch_size: int, progress) -> List[float]:
        """One epoch over a one-shot iterable, in batches of ``batch_size`` (one rank)."""
        losses: List[float] = []
        batch: list = []
        step = 0

        def flush() -> None:
            nonlocal step
            parts = self._step(batch, len(batch), 1)
            step += 1
            self.epoch_step = step
            losses.append(parts["loss"])
            if progress is not None:
                progress(step, None, parts)
            batch.clear()

        for sample in samples:
            batch.append(self.prepare(sample))
            if len(batch) == batch_size:
                flush()
        if batch:
            flush()
        return losses

    def _step(self, batch: list, count: int, world_size: int) -> Dict[str, float]:
        """One optimizer step on this rank's ``batch`` of a global batch of ``count`` samples."""
        if world_size == 1 and count == 1 and len(batch) == 1:
            parts = self._train_step(*batch[0])  # batch 1: exactly the per-sample step
        else:
            parts = self._train_batch(batch, count, world_size)
        self.steps_trained += 1
        if self.ema_decay > 0:
            self._update_ema()
        return parts

    def _train_batch(self, batch: list, count: int, world_size: int) -> Dict[str, float]:
        """One Adam step on the gradient of ``sum(per-sample loss) / count`` over the global
        batch: this rank's ``batch`` of (NetworkInputs, Targets) pairs, summed over the
        ``world_size`` ranks by the backend. Returns the global batch's mean losses."""
        raise NotImplementedError(f"the {self.backend} backend trains at batch size 1 only")

    def lr_scale(self) -> float:
        """The learning rate of the next step as a fraction of ``config.learning_rate``: a linear
        ramp ``(steps_trained + 1) / warmup`` over the first ``warmup`` steps, then 1."""
        if self.warmup <= 0:
            return 1.0
        return min(1.0, (self.steps_trained + 1) / float(self.warmup))

    def _update_ema(self) -> None:
        w = self._get_weights()
        if self.ema is None:
            self.ema = {n: np.array(v, dtype=np.float32) for n, v in w.items()}
            return
        d = np.float32(self.ema_decay)
        for n, v in w.items():
            e = self.ema[n]
            e *= d
            e += (np.float32(1.0) - d) * np.asarray(v, dtype=np.float32)

    def save_ema(self, path: str | os.PathLike) -> Optional[Path]:
        """Write the weight average (see ``fit(ema_decay=...)``) as a weights file; None if none."""
        if self.ema is None:
            return None
        extra = {"backend": self.backend, "seed": self.seed, "epochs_trained": self.epochs_trained,
                 "steps_trained": self.steps_trained, "epoch_step": self.epoch_step, "ema_decay": self.ema_decay}
        return write_weights(path, self.config, self.ema, None, extra)

    def save(self, path: str | os.PathLike, optimizer: bool = False) -> Path:
        """Write the weights and config to one file at exactly ``path`` (atomic).

        ``optimizer=True`` also stores the Adam state and the epoch/step counters (a checkpoint
        to resume training from); :func:`load_model` reads both kinds.
        """
        opt = self._get_optimizer_state() if optimizer else None
        extra = {"backend": self.backend, "seed": self.seed, "epochs_trained": self.epochs_trained,
                 "steps_trained": self.steps_trained}
        if optimizer and self.epoch_step:
            extra["epoch_step"] = self.epoch_step
        return write_weights(path, self.config, self.get_weights(), opt, extra)

    def __repr__(self) -> str:
        c = self.config
        return f"{type(self).__name__}(resolution={c.resolution}, width={c.width}, k={c.k}, epochs_trained={self.epochs_trained})"


# ---------------------------------------------------------------------- registry
def _entry_points() -> Dict[str, Any]:
    try:
        from importlib.metadata import entry_points

        return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}
    except Exception:  # pragma: no cover - broken metadata must not break the core
        return {}


def available_backends() -> List[str]:
    """Backend names known to this install (importable or not)."""
    return sorted(set(_BUILTIN_BACKENDS) | set(_entry_points()))


def _import_source_checkout(module_name: str):
    """Import ``backends/<module_name>`` of a source checkout that was not pip-installed."""
    init = Path(__file__).resolve().parents[2] / "backends" / module_name / "__init__.py"
    if not init.is_file():
        return None
    spec = importlib.util.spec_from_file_location(module_name, init, submodule_search_locations=[str(init.parent)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(module_name, None)
        raise
    return module


def _backend_class(name: str) -> type:
    """The Model subclass of backend ``name``, importing its package (and framework) now."""
    if not isinstance(name, str):
        raise ValueError(f"backend must be a name such as 'torch' or 'jax', got {name!r}")
    eps = _entry_points()
    builtin = _BUILTIN_BACKENDS.get(name)
    if builtin is None and name not in eps:
        raise ValueError(f"unknown backend {name!r}; known backends: {', '.join(available_backends())}")
    target = eps[name].value if name in eps else builtin[0]
    extra = builtin[1] if builtin else name
    framework = builtin[2] if builtin else None
    module_name, _, attr = target.partition(":")
    hint = f"pip install nervecore[{extra}]"
    try:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            module = _import_source_checkout(module_name)
            if module is None:
                raise ImportError(f"the {name!r} backend ({module_name}) is not installed: {hint}") from None
    except ModuleNotFoundError as exc:
        missing = (exc.name or "").split(".")[0]
        if framework is None or missing == framework:
            raise ImportError(f"the {name!r} backend needs {missing or 'a missing package'}, which is not installed: {hint}") from None
        raise
    cls = getattr(module, attr or "Model", None)
    if not (isinstance(cls, type) and issubclass(cls, Model)):
        raise ImportError(f"backend {name!r}: {target} is not a nervecore.model.Model subclass")
    return cls


def create_model(backend: str, resolution: int = 32, seed: int = 0, **config) -> Model:
    """An untrained NerVE network of ``backend`` ("torch", "jax"); ``config`` keys of :class:`ModelConfig`."""
    cls = _backend_class(backend)
    cfg = ModelConfig.from_dict({"resolution": resolution, **config})
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    return cls(cfg, seed=int(seed))


def default_weights_path(resolution: int = 32) -> Path:
    """Where the packaged default weights of a resolution live: ``nervecore/weights/default-r{r}.npz``."""
    return _WEIGHTS_DIR / f"default-r{int(resolution)}.npz"


def load_model(backend: str, weights: Optional[str | os.PathLike] = None) -> Model:
    """A trained network of ``backend`` from a weights file (any backend's; ``None`` = packaged defaults).

    A checkpoint (saved with ``optimizer=True``) also restores the Adam state and counters.
    """
    cls = _backend_class(backend)
    if weights is None:
        path = default_weights_path(32)
        if not path.is_file():
            raise FileNotFoundError(
                f"no packaged default weights yet (looked for {path}); train a model with "
                "`nervecore train --data DIR --out RUN` and pass weights='RUN/model.npz'"
            )
    else:
        path = Path(weights)
    config, w, opt, extra = read_weights(path)
    model = cls(config, seed=int(extra.get("seed", 0)), weights=w)
    model.epochs_trained = int(extra.get("epochs_trained", 0))
    model.steps_trained = int(extra.get("steps_trained", 0))
    if opt:
        model.epoch_step = int(extra.get("epoch_step", 0))
        model._set_optimizer_state(opt)
    return model
