"""Widen a trained network without changing what it computes (Net2WiderNet, Chen et al. 2016).

A width-C model's hidden units are copied to reach width C' > C: unit ``j >= C`` of every
hidden layer is a copy of a randomly chosen unit ``g(j) < C`` (same incoming weights and
bias), and every layer that reads a copied unit divides that unit's outgoing weights by its
number of copies. Every layer of the network is a dense or 3x3x3 convolution followed by a
LeakyReLU, the max over the neighbours, a mean over the cube's points, or a concatenation, all
of which act on each channel alone, so the widened network computes the same function (to
float rounding). A little noise on the copies' incoming weights (``noise`` times the spread
of the weights they copy) lets training tell the copies apart: without it, Adam moves two
copies identically and the extra width is never used.

Why: the width-32 default had stopped improving on the held-out split at a low learning rate,
and a wider network learns faster per step (README, Capacity); widening the trained weights
keeps what they learned instead of starting a wider run from scratch.
"""

from __future__ import annotations

import dataclasses
from typing import Dict, List, Tuple

import numpy as np

from .config import ModelConfig
from .weights import check_weights

__all__ = ["widen_weights", "add_crease_inputs"]


def _mapping(c: int, wide: int, rng: np.random.Generator) -> Tuple[np.ndarray, np.ndarray]:
    """(wide,) source unit of each widened unit (the first ``c`` are themselves) and the
    (c,) number of copies of each source unit."""
    g = np.concatenate([np.arange(c), rng.choice(c, wide - c, replace=wide - c > c)])
    return g, np.bincount(g, minlength=c).astype(np.float32)


def _layer(w: np.ndarray, b: np.ndarray, g_in: List[Tuple[np.ndarray, np.ndarray]], g_out, noise: float,
           rng: np.random.Generator) -> Tuple[np.ndarray, np.ndarray]:
    """One layer widened: input rows through ``g_in`` (one (mapping, counts) per block of the
    concatenated input, or None for inputs that are not widened), output columns through
    ``g_out`` (None: not widened). ``w`` is (..., F_in, F_out) (dense or convolution)."""
    if g_in is not None:
        blocks, start = [], 0
        for g, counts in g_in:
            c = len(counts)
            part = w[..., start:start + c, :]
            blocks.append(part[..., g, :] / counts[g][:, None])
            start += c
        w = np.concatenate(blocks, axis=-2)
    if g_out is not None:
        g, _ = g_out
        c = len(b)
        w, b = w[..., g].copy(), b[g].copy()
        if noise > 0 and len(g) > c:
            spread = float(np.std(w[..., :c])) or 1.0
            w[..., c:] += (noise * spread * rng.standard_normal(w[..., c:].shape)).astype(np.float32)
    return w.astype(np.float32), b.astype(np.float32)


def widen_weights(weights: Dict[str, np.ndarray], config: ModelConfig, width: int, seed: int = 0,
                  noise: float = 0.01) -> Tuple[ModelConfig, Dict[str, np.ndarray]]:
    """``weights`` of a width-``config.width`` model widened to ``width`` -> (config, weights).

    The result computes the same function when ``noise`` is 0 (tested against the original to
    1e-5); the default noise of 1 % of the copied weights' spread changes the outputs a little
    and lets training use the new units. ``width`` must be at least the model's width."""
    c = config.width
    if not isinstance(width, (int, np.integer)) or isinstance(width, bool) or width < c:
        raise ValueError(f"widen_weights: width must be an int >= the model's width {c}, got {width!r}")
    weights = check_weights(weights, config, "widen_weights")
    if width == c:
        return config, dict(weights)
    rng = np.random.default_rng(seed)
    out: Dict[str, np.ndarray] = {}

    def put(name: str, g_in, g_out) -> None:
        out[f"{name}.weight"], out[f"{name}.bias"] = _layer(weights[f"{name}.weight"], weights[f"{name}.bias"],
                                                            g_in, g_out, noise, rng)

    encoded = []
    for e in range(config.num_encoders):
        prev = None
        for i in range(config.point_layers):
            m = _mapping(c, width, rng)
            put(f"encoder{e}.point{i}", None if prev is None else [prev], m)
            prev = m
        for i in range(config.conv_layers):
            m = _mapping(c, width, rng)
            put(f"encoder{e}.conv{i}", [prev], m)
            prev = m
        encoded.append(prev)
    feeds = encoded * 3 if config.num_encoders == 1 else encoded
    for (name, blocks), enc in zip((("occupancy", 1), ("orientation", 2), ("point", 1)), feeds):
        prev_in = [enc] * blocks  # orientation reads [own cube, neighbour cube]: the same channels twice
        for i in range(config.decoder_layers):
            last = i == config.decoder_layers - 1
            m = None if last else _mapping(c, width, rng)
            put(f"{name}{i}", prev_in, m)
            prev_in = [m]
    wide = dataclasses.replace(config, width=int(width))
    return wide, check_weights(out, wide, "widen_weights")


def add_crease_inputs(weights: Dict[str, np.ndarray], config: ModelConfig) -> Tuple[ModelConfig, Dict[str, np.ndarray]]:
    """``weights`` of a model without ``crease_features`` given the crease channels as extra
    inputs -> (config, weights). The first point layer of every encoder gets zero rows for the
    new channels (they come last in each neighbour's row), so the model computes exactly what
    it did until training moves those rows; a fine-tune then learns what the channels add."""
    if config.crease_features:
        raise ValueError("add_crease_inputs: the model already has crease_features")
    weights = check_weights(weights, config, "add_crease_inputs")
    wide = dataclasses.replace(config, crease_features=True)
    extra = wide.in_features - config.in_features
    out = dict(weights)
    for e in range(config.num_encoders):
        w = weights[f"encoder{e}.point0.weight"]
        out[f"encoder{e}.point0.weight"] = np.concatenate([w, np.zeros((extra, w.shape[1]), w.dtype)], axis=0)
    return wide, check_weights(out, wide, "add_crease_inputs")
