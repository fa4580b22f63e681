"""NerVE layers as pure JAX functions (paper Sec. 3.2, supplement A.1).

Parameters are a flat dict ``name -> array`` in exactly the shared layout of
:func:`nervecore.network.weight_shapes` (dense ``y = x @ W + b`` with ``W`` (in, out); 3x3x3
convolutions DHWIO cross-correlations, zero padding 1), so no conversion is needed to read or
write weights files. Every function here works on padded, fixed-size arrays (see
:mod:`nervecore_jax.model`): padded points carry cube index ``r^3`` and are dropped by the
pooling, padded cubes carry index ``r^3`` (a zero feature row) and a loss weight 0.
"""

from __future__ import annotations

from typing import Dict, Tuple

import jax
import jax.numpy as jnp

from nervecore.network import ModelConfig

__all__ = [
    "conv3x3x3",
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


def conv3x3x3(g: jax.Array, w: jax.Array) -> jax.Array:
    """3x3x3 cross-correlation, stride 1, zero padding 1, of a (r, r, r, C) grid with a
    (3, 3, 3, C_in, C_out) kernel, as the sum over the i offset of three 2D convolutions
    (batch = i slices): XLA:CPU runs 2D convolutions ~5x faster than one 3D convolution."""
    r = g.shape[0]
    padded = jnp.pad(g, ((1, 1), (0, 0), (0, 0), (0, 0)))
    out = None
    for a in range(3):
        y = jax.lax.conv_general_dilated(
            padded[a : a + r], w[a], (1, 1), ((1, 1), (1, 1)), dimension_numbers=_CONV2D_DIMS, precision=_PRECISION
        )
        out = y if out is None else out + y
    return out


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


def _encoder(params: Params, e: int, features, cube, inverse_count, config: ModelConfig) -> jax.Array:
    """(Nb, k, F) neighbour inputs -> (r^3 + 1, C) cube features; the last row is zero (the
    feature of 'outside the grid' and of padded cubes)."""
    r, c, slope = config.resolution, config.width, config.negative_slope
    x = mlp(features, params, f"encoder{e}.point", config.point_layers, slope, True).max(axis=1)  # (Nb, C)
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
