"""The shared weight layout and the weights file (one .npz: named float32 arrays, the config as JSON).

Dense layers compute ``y = x @ W + b`` with ``W`` of shape (in, out); 3x3x3 convolutions are
cross-correlations with ``W`` of shape (3, 3, 3, in, out) indexed (di, dj, dk) along the grid
axes (i, j, k) and zero padding 1. Initial weights are drawn here with NumPy, so
``create_model(b, seed=s)`` gives the same network for every backend ``b``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Dict, Iterable, Optional

import numpy as np

from .config import ModelConfig

__all__ = ["weight_shapes", "init_weights", "check_weights", "write_weights", "check_weights_file",
           "read_weights", "average_weights", "WEIGHTS_FORMAT", "WEIGHTS_VERSION", "MAX_WEIGHTS_BYTES"]

WEIGHTS_FORMAT = "nervecore.weights"
WEIGHTS_VERSION = 1
MAX_WEIGHTS_BYTES = 1 << 30
_META = {"__format__": "U", "__version__": "iu", "__config__": "U", "__extra__": "U"}
_COUNTERS = ("seed", "epochs_trained", "steps_trained", "epoch_step")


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


def check_weights(weights: Dict[str, np.ndarray], config: ModelConfig, source: str) -> Dict[str, np.ndarray]:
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
    from ..atomic import atomic_write

    path = Path(path)
    weights = check_weights(weights, config, "write_weights")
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
    return config, check_weights(weights, config, str(path)), (opt or None), extra



def average_weights(paths: Iterable[str | os.PathLike], out: str | os.PathLike) -> Path:
    """Write the uniform average of several weights files of one architecture to ``out``.

    Weight averages of one training run (its EMA snapshots) are a network of the same
    architecture; their mean smooths the snapshot-to-snapshot noise of a run that has stopped
    gaining. Every file must have the same config and weight names (else a ``ValueError``
    naming the file); optimizer states are dropped. ``__extra__`` records the sources
    (``average_of``: file name and ``steps_trained`` of each). ``out`` must not be one of the
    inputs; it is written atomically.
    """
    paths = [Path(p) for p in paths]
    if not paths:
        raise ValueError("average_weights: no weights files given")
    out = Path(out)
    if any(out.resolve() == p.resolve() for p in paths):
        raise ValueError(f"average_weights: the output {out} is one of the inputs")
    config, total, sources = None, None, []
    for path in paths:
        cfg, weights, _, extra = read_weights(path)
        if config is None:
            config, total = cfg, {n: w.astype(np.float64) for n, w in weights.items()}
        else:
            if cfg != config:
                raise ValueError(f"{path}: its config differs from {paths[0]}'s; only one architecture can be averaged")
            if set(weights) != set(total):
                raise ValueError(f"{path}: its weight names differ from {paths[0]}'s")
            for n, w in weights.items():
                total[n] += w
        sources.append({"file": path.name, "steps_trained": int(extra.get("steps_trained", 0))})
    mean = {n: (w / len(paths)).astype(np.float32) for n, w in total.items()}
    return write_weights(out, config, mean, extra={"average_of": sources})
