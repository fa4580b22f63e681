"""``JaxModel``: the :class:`nervecore.network.Model` hooks in JAX (jit-compiled layers of the shared
forward flow, masked losses, optax Adam), with inputs padded to size buckets so clouds of
different sizes reuse the compiled functions.

Buckets: a cloud of N points is padded to :func:`point_bucket` (N) (the next of 4, 5, 6, 7 x a
power of two, at least 256: at most 25 % padding, four compilations per octave of cloud
sizes); padded points get zero features and cube index ``r^3``, which the pooling drops, so
they change nothing. Cube lists (M_o, M_e) are padded to :func:`cube_bucket` (a power of two,
at least 64, at most r^3) with index ``r^3`` (a zero feature row) and loss weight 0. The
decoders are cheap next to the encoder, so their coarser buckets cost little; the training
step decodes occupancy on all r^3 cubes with weight M_o, so it compiles once per (point
bucket, M_e bucket).

The compiled functions are module-level, keyed by the network's configuration and the bucket
sizes, so every model of one configuration shares them. :func:`trace_counts` says how often
each was traced (compiled), for tests and benchmarks.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
from typing import Dict, Optional

import jax
import jax.numpy as jnp
import numpy as np
import optax

from nervecore.network import Model, ModelConfig, NetworkInputs, Targets, training_cubes

from . import network

__all__ = ["JaxModel", "point_bucket", "cube_bucket", "trace_counts"]

_TRACES: "collections.Counter[str]" = collections.Counter()
_MIN_POINTS = 256
_MIN_CUBES = 64


def trace_counts() -> Dict[str, int]:
    """How many times each jit-compiled function was traced in this process (a diagnostic)."""
    return dict(_TRACES)


def point_bucket(n: int) -> int:
    """Padded size of a cloud of ``n`` points: the smallest m * 2^e >= n with m in 4..7 (>= 256)."""
    n = int(n)
    if n <= _MIN_POINTS:
        return _MIN_POINTS
    base = 1 << ((n - 1).bit_length() - 3)
    return next(m * base for m in (4, 5, 6, 7, 8) if m * base >= n)


def cube_bucket(n: int, resolution: int) -> int:
    """Padded length of a list of ``n`` cubes: the next power of two (>= 64), at most r^3."""
    n = max(int(n), 1)
    return min(max(1 << (n - 1).bit_length(), _MIN_CUBES), int(resolution) ** 3)


def _network_key(config: ModelConfig) -> ModelConfig:
    """The config with the options the forward pass ignores set to defaults (one compilation
    serves models differing only in threshold, extent or learning rate)."""
    d = ModelConfig()
    return dataclasses.replace(config, threshold=d.threshold, extent=d.extent, learning_rate=d.learning_rate)


# ---------------------------------------------------------------------- compiled functions
@functools.partial(jax.jit, static_argnames=("config",))
def _encode(params, features, cube, inverse_count, config: ModelConfig):
    _TRACES["encode"] += 1
    feats = network.encode(params, features, cube, inverse_count, config)
    return feats[:1] if config.num_encoders == 1 else feats


@functools.partial(jax.jit, static_argnames=("config",))
def _occupancy(params, feat, idx_o, config: ModelConfig):
    _TRACES["occupancy"] += 1
    return jax.nn.sigmoid(network.decode_occupancy(params, feat, idx_o, config))


@functools.partial(jax.jit, static_argnames=("config",))
def _edges(params, f_ori, f_pnt, idx_e, lower_e, config: ModelConfig):
    _TRACES["edges"] += 1
    ori = jax.nn.sigmoid(network.decode_orientation(params, f_ori, idx_e, lower_e, config))
    pnt = jnp.clip(network.decode_point(params, f_pnt, idx_e, config), -1.0, 1.0)
    return ori, pnt


def _optimizer(config: ModelConfig) -> optax.GradientTransformation:
    """Adam as torch.optim.Adam's defaults (betas 0.9 / 0.999, eps 1e-8 outside the sqrt)."""
    return optax.adam(config.learning_rate, b1=0.9, b2=0.999, eps=1e-8)


@functools.partial(jax.jit, static_argnames=("config",))
def _train_step(params, opt_state, batch, scale, config: ModelConfig):
    _TRACES["train_step"] += 1

    def loss_fn(p):
        parts = network.losses(p, batch, config)
        return parts["loss"], parts

    (_, parts), grads = jax.value_and_grad(loss_fn, has_aux=True)(params)
    updates, opt_state = _optimizer(config).update(grads, opt_state, params)
    updates = jax.tree_util.tree_map(lambda u: u * scale, updates)  # warm-up: Adam's step is linear in lr
    return optax.apply_updates(params, updates), opt_state, parts


@functools.partial(jax.jit, static_argnames=("config",))
def _train_batch_step(params, opt_state, batch, weight, scale, config: ModelConfig):
    """One Adam step on a stacked batch (leading axis B): the loss is ``sum_b weight[b] *
    loss_b`` (weight 1/count for real samples, 0 for padding). With the batch sharded over a
    mesh's data axis and the parameters replicated, XLA sums the gradients over devices."""
    _TRACES["train_batch"] += 1

    def loss_fn(p):
        per = jax.vmap(lambda b: network.losses(p, b, config))(batch)
        parts = {k: jnp.sum(v * weight) for k, v in per.items()}
        return parts["loss"], parts

    (_, parts), grads = jax.value_and_grad(loss_fn, has_aux=True)(params)
    updates, opt_state = _optimizer(config).update(grads, opt_state, params)
    updates = jax.tree_util.tree_map(lambda u: u * scale, updates)  # warm-up: Adam's step is linear in lr
    return optax.apply_updates(params, updates), opt_state, parts


# ---------------------------------------------------------------------- padding
def _pad(a: np.ndarray, size: int, fill) -> np.ndarray:
    """``a`` padded along axis 0 to ``size`` rows of ``fill``."""
    if len(a) == size:
        return a
    out = np.full((size,) + a.shape[1:], fill, dtype=a.dtype)
    out[: len(a)] = a
    return out


def _point_arrays(inputs: NetworkInputs):
    """(features, cube, inverse_count) padded to the cloud's point bucket."""
    r3 = inputs.resolution**3
    nb = point_bucket(inputs.num_points)
    features = _pad(np.asarray(inputs.features, dtype=np.float32), nb, 0.0)
    cube = _pad(np.asarray(inputs.cube, dtype=np.int32), nb, r3)
    return features, cube, np.asarray(inputs.inverse_count, dtype=np.float32)


def _padded_cubes(flat: np.ndarray, size: int, r: int):
    """A flat cube index list padded to ``size`` rows with index r^3, and its 1/0 weights."""
    return _pad(flat.astype(np.int32), size, r**3), _pad(np.ones(len(flat), np.float32), size, 0.0)


def _cube_list(flat: np.ndarray, lower: np.ndarray, r: int):
    """Padded cube indices, their lower neighbours and 1/0 weights of a flat index list."""
    size = cube_bucket(len(flat), r)
    idx, weight = _padded_cubes(flat, size, r)
    return idx, _pad(lower.astype(np.int32), size, r**3), weight


# ---------------------------------------------------------------------- the model
class JaxModel(Model):
    """NerVE in JAX (float32, jit-compiled on JAX's default device), Adam from optax."""

    backend = "jax"

    def _build(self, weights: Dict[str, np.ndarray]) -> None:
        self._key = _network_key(self.config)
        self._set_weights(weights)
        # The Adam state is made by the first training step (prediction needs none); a
        # checkpoint's Adam state waits here, as NumPy, until then.
        self._opt_state = None
        self._pending_optimizer_state: Optional[Dict[str, np.ndarray]] = None

    def _optimizer_state(self):
        """The optax state (built on first use, with any Adam state loaded from a checkpoint)."""
        if self._opt_state is None:
            self._opt_state = _optimizer(self.config).init(self.params)
            pending, self._pending_optimizer_state = self._pending_optimizer_state, None
            if pending is not None:
                self._apply_optimizer_state(pending)
        return self._opt_state

    def _get_weights(self) -> Dict[str, np.ndarray]:
        return {n: np.asarray(w) for n, w in self.params.items()}

    def _set_weights(self, weights: Dict[str, np.ndarray]) -> None:
        self.params = {n: jnp.asarray(np.asarray(w, dtype=np.float32)) for n, w in weights.items()}

    # -- the layers the shared forward flow (Model._forward) calls -------------------------
    def _encode(self, inputs: NetworkInputs) -> tuple:
        feats = _encode(self.params, *_point_arrays(inputs), config=self._key)
        return (feats[0],) * 3 if len(feats) == 1 else feats

    def _decode_occupancy(self, f_occ, flat_o: np.ndarray) -> np.ndarray:
        idx_o = _pad(flat_o.astype(np.int32), cube_bucket(len(flat_o), self.config.resolution), self.config.resolution**3)
        return np.asarray(_occupancy(self.params, f_occ, idx_o, config=self._key))[: len(flat_o)]

    def _decode_edges(self, f_ori, f_pnt, flat_e: np.ndarray, lower: np.ndarray) -> tuple:
        idx_e, lower_e, _ = _cube_list(flat_e, lower, self.config.resolution)
        ori, pnt = _edges(self.params, f_ori, f_pnt, idx_e, lower_e, config=self._key)
        return np.asarray(ori)[: len(flat_e)], np.asarray(pnt)[: len(flat_e)]

    # -- training --------------------------------------------------------------------
    def _batch(self, inputs: NetworkInputs, targets: Targets) -> Dict[str, np.ndarray]:
        """Padded arrays of one training shape (see :func:`nervecore_jax.network.losses`)."""
        r = inputs.resolution
        features, cube, inverse_count = _point_arrays(inputs)
        cubes = training_cubes(inputs, targets)
        # Occupancy is decoded on the M_o cubes padded to a fixed r^3 / 2 rows (weight 0 past
        # them; all r^3 cubes when M_o is larger, which none of 600 augmented parts of data/mix
        # reached at 32^3, largest 15503): half the rows of a dense decoder without adding an M_o bucket to the
        # compilation key (one compilation per (point bucket, M_e bucket) pair stays the rule).
        size_o = r**3 // 2 if len(cubes.flat_o) <= r**3 // 2 else r**3
        idx_o, w_o = _padded_cubes(cubes.flat_o, size_o, r)
        occ = _pad(np.asarray(cubes.gt_occ, dtype=np.float32), size_o, 0.0)
        idx_e, lower_e, w_e = _cube_list(cubes.flat_e, cubes.lower_e, r)  # M_e: the GT occupied cubes
        return {
            "features": features,
            "cube": cube,
            "inverse_count": inverse_count,
            "idx_o": idx_o,
            "w_o": w_o,
            "gt_occ": occ,
            "idx_e": idx_e,
            "lower_e": lower_e,
            "w_e": w_e,
            "gt_ori": _pad(np.asarray(cubes.gt_ori, dtype=np.float32), len(idx_e), 0.0),
            "gt_pnt": _pad(np.asarray(cubes.gt_pnt, dtype=np.float32), len(idx_e), 0.0),
        }

    # -- batches and data parallelism ----------------------------------------------------
    _mesh = None  # a jax.sharding.Mesh with axis "data" (set_devices), or None: one device
    _rows = 0  # the largest padded batch so far (short last batches reuse its compilation)

    def set_devices(self, n: int) -> "JaxModel":
        """Train data-parallel over the first ``n`` of ``jax.devices()`` (a Mesh with a
        ``data`` axis: each device takes 1/n of every batch, the parameters are replicated);
        n = 1: JAX's default device. Returns self."""
        from jax.sharding import Mesh

        devices = jax.devices()
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"devices must be an int >= 1, got {n!r}")
        if n > len(devices):
            raise ValueError(f"{n} devices asked for, JAX sees {len(devices)} ({devices[0].platform}); on the CPU "
                             f"set XLA_FLAGS=--xla_force_host_platform_device_count={n} before JAX starts")
        self._mesh = Mesh(np.array(devices[:n]), ("data",)) if n > 1 else None
        return self

    @property
    def num_devices(self) -> int:
        return 1 if self._mesh is None else int(self._mesh.devices.size)

    def _stack(self, batch: list, count: int):
        """The samples' padded arrays stacked to (B, ...) at common buckets (the largest point,
        M_o and M_e sizes of the batch), padded with weight-0 copies of the first sample to a
        multiple of the device count; and the (B,) sample weights."""
        per = [self._batch(i, t) for i, t in batch]
        r3 = self.config.resolution**3
        nb = max(len(p["features"]) for p in per)
        no = max(len(p["idx_o"]) for p in per)
        ne = max(len(p["idx_e"]) for p in per)
        fill = {"features": (0.0, nb), "cube": (r3, nb), "idx_o": (r3, no), "w_o": (0.0, no), "gt_occ": (0.0, no),
                "idx_e": (r3, ne), "lower_e": (r3, ne), "w_e": (0.0, ne), "gt_ori": (0.0, ne), "gt_pnt": (0.0, ne)}
        for p in per:
            for key, (value, size) in fill.items():
                p[key] = _pad(p[key], size, value)
        d = self.num_devices
        rows = max(-(-len(per) // d) * d, self._rows)
        self._rows = rows
        weight = np.zeros(rows, np.float32)
        weight[: len(per)] = 1.0 / count
        per += [per[0]] * (rows - len(per))
        stacked = {k: np.stack([p[k] for p in per]) for k in per[0]}
        return stacked, weight

    def _train_batch(self, batch: list, count: int, world_size: int) -> Dict[str, float]:
        if world_size != 1:
            raise ValueError("the JAX backend runs data parallel over the devices of one process (set_devices), "
                             "not over ranks")
        stacked, weight = self._stack(batch, count)
        opt_state = self._optimizer_state()
        params = self.params
        if self._mesh is not None:
            from jax.sharding import NamedSharding, PartitionSpec

            data = NamedSharding(self._mesh, PartitionSpec("data"))
            same = NamedSharding(self._mesh, PartitionSpec())
            stacked = jax.device_put(stacked, data)
            weight = jax.device_put(weight, data)
            params, opt_state = jax.device_put((params, opt_state), same)
        self.params, self._opt_state, parts = _train_batch_step(params, opt_state, stacked, weight,
                                                                  np.float32(self.lr_scale()), config=self.config)
        return {k: float(v) for k, v in parts.items()}

    def _train_step(self, inputs: NetworkInputs, targets: Targets) -> Dict[str, float]:
        batch = self._batch(inputs, targets)
        self.params, self._opt_state, parts = _train_step(self.params, self._optimizer_state(), batch,
                                                           np.float32(self.lr_scale()), config=self.config)
        return {k: float(v) for k, v in parts.items()}

    # -- Adam state in the shared names ---------------------------------------------------
    def _adam_index(self) -> int:
        for i, s in enumerate(self._opt_state):
            if isinstance(s, optax.ScaleByAdamState):
                return i
        raise RuntimeError("optax.adam state has no ScaleByAdamState")  # pragma: no cover

    def _get_optimizer_state(self) -> Optional[Dict[str, np.ndarray]]:
        if self._opt_state is None:  # never stepped here: the loaded state, if any, unchanged
            pending = self._pending_optimizer_state
            return None if pending is None else {k: np.array(v, dtype=np.float32) for k, v in pending.items()}
        adam = self._opt_state[self._adam_index()]
        step = int(adam.count)
        if step == 0:
            return None  # never stepped
        out: Dict[str, np.ndarray] = {"step": np.array(step, dtype=np.float32)}
        for name in self.params:
            out[f"m.{name}"] = np.array(adam.mu[name], dtype=np.float32)
            out[f"v.{name}"] = np.array(adam.nu[name], dtype=np.float32)
        return out

    def _set_optimizer_state(self, opt: Dict[str, np.ndarray]) -> None:
        names = list(self.params)
        need = ["step"] + [f"{w}.{n}" for n in names for w in ("m", "v")]
        missing = [k for k in need if k not in opt]
        if missing:
            raise ValueError(f"optimizer state incomplete (missing {', '.join(missing[:3])} ...)")
        for n in names:
            for w in ("m", "v"):
                if np.shape(opt[f"{w}.{n}"]) != self.params[n].shape:
                    raise ValueError(f"optimizer state {w}.{n} has shape {np.shape(opt[f'{w}.{n}'])}, the weight {self.params[n].shape}")
        state = {"step": np.array(float(opt["step"]), dtype=np.float32)}
        state.update({f"{w}.{n}": np.array(opt[f"{w}.{n}"], dtype=np.float32) for n in names for w in ("m", "v")})
        if self._opt_state is None:
            self._pending_optimizer_state = state  # applied when the optax state is made
        else:
            self._apply_optimizer_state(state)

    def _apply_optimizer_state(self, opt: Dict[str, np.ndarray]) -> None:
        names = list(self.params)
        i = self._adam_index()
        adam = self._opt_state[i]._replace(
            count=jnp.asarray(int(round(float(opt["step"]))), dtype=jnp.int32),
            mu={n: jnp.asarray(np.asarray(opt[f"m.{n}"], dtype=np.float32)) for n in names},
            nu={n: jnp.asarray(np.asarray(opt[f"v.{n}"], dtype=np.float32)) for n in names},
        )
        state = list(self._opt_state)
        state[i] = adam
        self._opt_state = tuple(state)
