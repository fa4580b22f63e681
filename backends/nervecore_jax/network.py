"""NerVE layers as pure JAX functions (paper Sec. 3.2, supplement A.1).

Parameters are a flat dict ``name -> array`` in exactly the shared layout of
:func:`nervecore.network.weight_shapes` (dense ``y = x @ W + b`` with ``W`` (in, out); 3x3x3
convolutions DHWIO cross-correlations, zero padding 1), so no conversion is needed to read or
write weights files. Every function here works on padded, fixed-size arrays (see
:mod:`nervecore_jax.model`): padded points carry cube index ``r^3`` and are dropped by the
pooling, padded cubes carry index ``r^3`` (a zero feature row) and a loss weight 0.
"""

from __future__ import annotations

import functools
from typing import Dict, Tuple

import jax
import jax.numpy as jnp

from nervecore.network import ModelConfig

__all__ = [
    "conv3x3x3",
    "conv_weight_grad",
    "point_mlp_max",
    "leaky_relu",
    "mlp",
    "encode",
    "decode_occupancy",
    "decode_orientation",
    "decode_point",
    "losses",
    "Params",
]

Params = Dict[str, jax.Array]

# Cube features are (r^3, C) arrays in C order; (i, j, k, C) when convolved.
_CONV2D_DIMS = ("NHWC", "HWIO", "NHWC")
# Full float32 products on every device (GPUs would otherwise use TF32 and lose torch parity);
# on CPU this is what XLA does anyway.
_PRECISION = jax.lax.Precision.HIGHEST


def _conv2d_sum(g: jax.Array, w: jax.Array) -> jax.Array:
    """The forward 3x3x3 cross-correlation as the sum over the i offset of three 2D convolutions
    (batch = i slices): XLA:CPU runs 2D convolutions ~5x faster than one 3D convolution.
    (Summing the outputs shifted by one slice instead of slicing a padded input saves ~6% of
    CPU time but runs ~17% longer on an idle machine: XLA overlaps less of it.)"""
    n0 = g.shape[0]
    padded = jnp.pad(g, ((1, 1), (0, 0), (0, 0), (0, 0)))
    out = None
    for a in range(3):
        y = jax.lax.conv_general_dilated(
            padded[a : a + n0], w[a], (1, 1), ((1, 1), (1, 1)), dimension_numbers=_CONV2D_DIMS, precision=_PRECISION
        )
        out = y if out is None else out + y
    return out


def conv_weight_grad(g: jax.Array, dy: jax.Array) -> jax.Array:
    """Gradient (3, 3, 3, C_in, C_out) of ``sum(conv3x3x3(g, w) * dy)`` with respect to ``w``,
    for (n0, n1, n2, C_in) ``g`` and (n0, n1, n2, C_out) ``dy``.

    Rows: the three k-shifted copies of the padded grid side by side, flattened to
    q ((n0 + 2) (n1 + 2) n2, 3 C_in); ``dy`` on the same rows (zero in the padding), d. The
    (a, b) offset then is a shift of the rows by o = (a (n1 + 2) + b) n2,
    ``dW[a, b] = sum_m q[m]^T d[m - o]``: the scan takes q in contiguous blocks of L rows (two
    i slices) and, for each of the nine offsets, the matching (C_out, L) window of d^T
    (cheaper to cut than a window of the 3 C_in-wide q). 1.8x faster than XLA's own filter
    gradient at r = 32, width 32 (``benchmarks/jax_speed.py --kernels``)."""
    n0, n1, n2, c_in = g.shape
    c_out = dy.shape[-1]
    rows = 2 * (n1 + 2) * n2  # L
    padded = jnp.pad(g, ((1, 1), (1, 1), (1, 1), (0, 0)))
    q = jnp.concatenate([padded[:, :, c : c + n2] for c in range(3)], axis=-1).reshape(-1, 3 * c_in)
    blocks = -(-(q.shape[0] + 2 * n2) // rows)  # the b = 2 windows reach 2 n2 rows past the grid
    q = jnp.pad(q, ((0, blocks * rows - q.shape[0]), (0, 0))).reshape(blocks, rows, 3 * c_in)
    most = (2 * (n1 + 2) + 2) * n2  # the largest shift
    d = jnp.pad(dy, ((0, 0), (0, 2), (0, 0), (0, 0))).reshape(-1, c_out)
    d_t = jnp.pad(d, ((most, blocks * rows - d.shape[0]), (0, 0))).T  # (C_out, most + blocks L)

    def step(acc, xs):
        t, q_block = xs
        w = [jnp.matmul(jax.lax.dynamic_slice_in_dim(d_t, t * rows + most - (a * (n1 + 2) + b) * n2, rows, axis=1),
                        q_block, precision=_PRECISION)
             for a in range(3) for b in range(3)]
        return acc + jnp.stack(w), None

    acc = jnp.zeros((9, c_out, 3 * c_in), dy.dtype)
    out = jax.lax.scan(step, acc, (jnp.arange(blocks), q))[0]  # (a b, C_out, c C_in)
    return out.reshape(3, 3, c_out, 3, c_in).transpose(0, 1, 3, 4, 2)


@jax.custom_vjp
def conv3x3x3(g: jax.Array, w: jax.Array) -> jax.Array:
    """3x3x3 cross-correlation, stride 1, zero padding 1, of a (r, r, r, C) grid with a
    (3, 3, 3, C_in, C_out) kernel. Its gradients: the input's is the same convolution of the
    output gradient with the flipped, transposed kernel; the kernel's :func:`conv_weight_grad`."""
    return _conv2d_sum(g, w)


def _conv_fwd(g, w):
    return _conv2d_sum(g, w), (g, w)


def _conv_bwd(saved, dy):
    g, w = saved
    return _conv2d_sum(dy, jnp.flip(w, (0, 1, 2)).swapaxes(3, 4)), conv_weight_grad(g, dy)


conv3x3x3.defvjp(_conv_fwd, _conv_bwd)


def leaky_relu(x: jax.Array, slope: float) -> jax.Array:
    """LeakyReLU with torch's gradient at 0 (``slope``; jax.nn.leaky_relu uses 1). It matters:
    biases start at 0, so pre-activations of empty cubes are exactly 0 in the first step."""
    return jnp.where(x > 0, x, x * slope)


def mlp(x: jax.Array, params: Params, prefix: str, layers: int, slope: float, last_activation: bool) -> jax.Array:
    """Dense layers ``prefix0 .. prefix{layers-1}`` with LeakyReLU after each (not the last
    unless ``last_activation``)."""
    for i in range(layers):
        x = jnp.matmul(x, params[f"{prefix}{i}.weight"], precision=_PRECISION) + params[f"{prefix}{i}.bias"]
        if i < layers - 1 or last_activation:
            x = leaky_relu(x, slope)
    return x


def point_block(n: int, largest: int = 2048) -> int:
    """Points per block of :func:`point_mlp_max`: the largest power of two <= ``largest`` that
    divides ``n`` (point buckets are m * 2^e, so blocks stay large)."""
    return min(n & -n, largest) if n else 1


def _point_mlp_block(layers, x, slope):
    """Per-neighbour MLP of one block (b, k, F) -> activations of every layer, rows (b*k, .)."""
    acts = [x.reshape(-1, x.shape[-1])]
    for w, b in layers:
        acts.append(leaky_relu(jnp.matmul(acts[-1], w, precision=_PRECISION) + b, slope))
    return acts


def _point_max_blocks(layers, features, slope):
    n, k = features.shape[:2]
    size = point_block(n)

    def block(x):
        return _point_mlp_block(layers, x, slope)[-1].reshape(size, k, -1).max(axis=1)

    out = jax.lax.map(block, features.reshape(n // size, size, k, -1))
    return out.reshape(n, -1)


@functools.partial(jax.custom_vjp, nondiff_argnums=(2,))
def point_mlp_max(layers, features: jax.Array, slope: float) -> jax.Array:
    """max over the k neighbours of the per-neighbour MLP (LeakyReLU after every layer):
    ((w, b), ...) layers, (N, k, F) features -> (N, C). Runs block by block (a map in the
    forward pass; in the backward pass a scan that recomputes each block's activations and
    back-propagates them while they are in the cache, as the torch backend's fused encoder);
    the max's gradient is split equally among ties, as ``jnp.max``'s. ``features`` gets no
    gradient (zeros): they are inputs."""
    return _point_max_blocks(layers, features, slope)


def _point_fwd(layers, features, slope):
    return _point_max_blocks(layers, features, slope), (layers, features)


def _point_bwd(slope, saved, grad):
    layers, features = saved
    n, k = features.shape[:2]
    size = point_block(n)

    def step(acc, xs):
        x, g = xs
        acts = _point_mlp_block(layers, x, slope)
        y = acts[-1].reshape(size, k, -1)
        hit = (y == y.max(axis=1, keepdims=True)).astype(y.dtype)
        d = (hit * (g / hit.sum(axis=1))[:, None, :]).reshape(size * k, -1)
        grads = []
        for i in reversed(range(len(layers))):
            d = jnp.where(acts[i + 1] > 0, d, d * slope)
            grads.append((jnp.matmul(acts[i].T, d, precision=_PRECISION), d.sum(axis=0)))
            if i:
                d = jnp.matmul(d, layers[i][0].T, precision=_PRECISION)
        grads = tuple(reversed(grads))
        return jax.tree_util.tree_map(jnp.add, acc, grads), None

    zero = jax.tree_util.tree_map(jnp.zeros_like, layers)
    xs = (features.reshape(n // size, size, k, -1), grad.reshape(n // size, size, -1))
    return jax.lax.scan(step, zero, xs)[0], jnp.zeros_like(features)


point_mlp_max.defvjp(_point_fwd, _point_bwd)


def _encoder(params: Params, e: int, features, cube, inverse_count, config: ModelConfig) -> jax.Array:
    """(Nb, k, F) neighbour inputs -> (r^3 + 1, C) cube features; the last row is zero (the
    feature of 'outside the grid' and of padded cubes)."""
    r, c, slope = config.resolution, config.width, config.negative_slope
    layers = tuple((params[f"encoder{e}.point{i}.weight"], params[f"encoder{e}.point{i}.bias"]) for i in range(config.point_layers))
    x = point_mlp_max(layers, features, slope)  # (Nb, C)
    # Mean pooling = scatter-add then 1/count (empty cubes 0); padded points land in row r^3.
    pooled = jnp.zeros((r**3 + 1, c), x.dtype).at[cube].add(x)[: r**3] * inverse_count[:, None]
    g = pooled.reshape(r, r, r, c)
    for i in range(config.conv_layers):
        g = leaky_relu(conv3x3x3(g, params[f"encoder{e}.conv{i}.weight"]) + params[f"encoder{e}.conv{i}.bias"], slope)
    return jnp.concatenate([g.reshape(r**3, c), jnp.zeros((1, c), g.dtype)])


def encode(params: Params, features, cube, inverse_count, config: ModelConfig) -> Tuple[jax.Array, jax.Array, jax.Array]:
    """Padded cube features (r^3 + 1, C) for the occupancy, orientation and point decoders."""
    feats = [_encoder(params, e, features, cube, inverse_count, config) for e in range(config.num_encoders)]
    return (feats[0], feats[0], feats[0]) if len(feats) == 1 else tuple(feats)


def decode_occupancy(params: Params, feat: jax.Array, idx: jax.Array, config: ModelConfig) -> jax.Array:
    """Occupancy logits (n,) of cubes ``idx``."""
    return mlp(feat[idx], params, "occupancy", config.decoder_layers, config.negative_slope, False)[:, 0]


def decode_orientation(params: Params, feat: jax.Array, idx: jax.Array, lower: jax.Array, config: ModelConfig) -> jax.Array:
    """Face logits (n, 3): concat(cube feature, lower neighbour's feature) per axis."""
    own = jnp.broadcast_to(feat[idx][:, None, :], lower.shape + (feat.shape[1],))
    x = jnp.concatenate([own, feat[lower]], axis=-1)
    return mlp(x, params, "orientation", config.decoder_layers, config.negative_slope, False)[..., 0]


def decode_point(params: Params, feat: jax.Array, idx: jax.Array, config: ModelConfig) -> jax.Array:
    """Raw (unclipped) cube-local edge points (n, 3)."""
    return mlp(feat[idx], params, "point", config.decoder_layers, config.negative_slope, False)


def _bce_with_logits(logit: jax.Array, target: jax.Array) -> jax.Array:
    """Element-wise binary cross-entropy on logits, stable for large |logit|."""
    return jnp.maximum(logit, 0) - logit * target + jnp.log1p(jnp.exp(-jnp.abs(logit)))


def _masked_mean(values: jax.Array, weight: jax.Array) -> jax.Array:
    """Mean of ``values`` where ``weight`` is 1 (0 when there are none)."""
    return jnp.sum(values * weight) / jnp.maximum(jnp.sum(weight), 1.0)


def losses(params: Params, batch: Dict[str, jax.Array], config: ModelConfig) -> Dict[str, jax.Array]:
    """The paper's masked losses on padded arrays: BCE on M_o, BCE on M_e (3 faces per cube),
    L1 (summed over xyz, cube-local units, before clipping) on M_p = M_e = GT occupancy.

    ``batch``: ``features``, ``cube``, ``inverse_count`` (see NetworkInputs); ``idx_o``,
    ``w_o``, ``gt_occ`` (padded M_o cubes, 1/0 weights, GT occupancy); ``idx_e``, ``lower_e``,
    ``w_e``, ``gt_ori``, ``gt_pnt`` (padded GT occupied cubes).
    """
    f_occ, f_ori, f_pnt = encode(params, batch["features"], batch["cube"], batch["inverse_count"], config)
    occ_logit = decode_occupancy(params, f_occ, batch["idx_o"], config)
    l_o = _masked_mean(_bce_with_logits(occ_logit, batch["gt_occ"]), batch["w_o"])
    w_e = batch["w_e"]
    ori_logit = decode_orientation(params, f_ori, batch["idx_e"], batch["lower_e"], config)
    l_e = _masked_mean(_bce_with_logits(ori_logit, batch["gt_ori"]), w_e[:, None] * jnp.ones((1, 3), w_e.dtype))
    pnt = decode_point(params, f_pnt, batch["idx_e"], config)
    l_p = _masked_mean(jnp.abs(pnt - batch["gt_pnt"]).sum(axis=1), w_e)
    return {"loss": l_o + l_e + l_p, "occupancy": l_o, "orientation": l_e, "point": l_p}
