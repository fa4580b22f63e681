"""The NerVE network's forward pass in plain NumPy: ``create_model("numpy")`` / ``load_model("numpy", ...)``.

Prediction only (no training: use the torch or JAX backend for that), on the shared weight layout
of :func:`nervecore.network.weight_shapes`, so any backend's weights file loads here. It needs no
framework, so a command that only predicts (``nervecore extract``) starts without importing torch
(about a second of its start-up on the measured machine). Tested against the torch backend to
1e-5 (tests/test_numpy_backend.py).

The arithmetic is the documented network, in float32:

- the per-neighbour MLP and the max over the k neighbours, block by block of
  :data:`POINT_BLOCK` points (a block's activations stay in the cache; memory stays bounded);
- mean pooling into cubes as a sparse 0/1 (cubes x points) matrix product;
- each 3x3x3 convolution as three matrix products (one per offset along the first grid axis) of
  the grid unfolded over the 3 x 3 offsets of the other two axes, channels-last;
- the three decoders on the cubes the shared forward flow (:meth:`nervecore.network.Model._forward`)
  asks for.

Matrix products run in NumPy's BLAS with :func:`nervecore.threads.network_threads` threads when
``threadpoolctl`` is installed (else BLAS's own default).
"""

from __future__ import annotations

import contextlib
from typing import Dict

import numpy as np

from .network import Model, NetworkInputs, Targets
from .threads import network_threads

__all__ = ["NumpyModel", "POINT_BLOCK"]

#: Points per block of the per-neighbour MLP (x k rows).
POINT_BLOCK = 256


def _blas_threads(n: int):
    """A context limiting BLAS to ``n`` threads (threadpoolctl), or a no-op without it."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - a dependency since 2026-12-24; kept for old installs
        return contextlib.nullcontext()
    return threadpool_limits(limits=int(n), user_api="blas")


def _leaky_relu_(x: np.ndarray, slope: float) -> np.ndarray:
    """LeakyReLU in place."""
    if 0.0 <= slope <= 1.0:
        return np.maximum(x, x * np.float32(slope), out=x)
    np.copyto(x, x * np.float32(slope), where=x <= 0)
    return x


def _sigmoid(x: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):
        return (1.0 / (1.0 + np.exp(-x))).astype(np.float32)


class NumpyModel(Model):
    """NerVE's forward pass in NumPy (float32, CPU); ``fit`` is not available."""

    backend = "numpy"

    def _build(self, weights: Dict[str, np.ndarray]) -> None:
        self._set_weights(weights)

    def _get_weights(self) -> Dict[str, np.ndarray]:
        return {n: w.copy() for n, w in self._w.items()}

    def _set_weights(self, weights: Dict[str, np.ndarray]) -> None:
        self._w = {n: np.ascontiguousarray(w, dtype=np.float32) for n, w in weights.items()}
        # conv weights (3, 3, 3, C_in, C_out) -> per first-axis offset (3, 9 C_in, C_out), rows
        # ordered (second-axis offset, third-axis offset, input channel) as the unfolded grid
        self._conv = {n: w.reshape(3, 9 * w.shape[3], w.shape[4]) for n, w in self._w.items()
                      if ".conv" in n and n.endswith(".weight")}

    def _train_step(self, inputs: NetworkInputs, targets: Targets) -> Dict[str, float]:
        raise NotImplementedError("the numpy backend only predicts; train with the torch or jax backend "
                                  "(their weights files load here)")

    # -- layers ------------------------------------------------------------------------
    def _mlp(self, x: np.ndarray, prefix: str, layers: int, last_activation: bool) -> np.ndarray:
        slope = self.config.negative_slope
        for i in range(layers):
            x = x @ self._w[f"{prefix}{i}.weight"]
            x += self._w[f"{prefix}{i}.bias"]
            if i < layers - 1 or last_activation:
                _leaky_relu_(x, slope)
        return x

    def _point_features(self, e: int, features: np.ndarray) -> np.ndarray:
        """(N, k, F) -> (N, C): the per-neighbour MLP, max over the neighbours, block by block.

        A block's rows are taken neighbour-major, (k, B), so the max over the neighbours is an
        element-wise max of k contiguous slabs; every layer writes into reused buffers."""
        n, k, f = features.shape
        c = self.config.width
        slope = np.float32(self.config.negative_slope)
        ws = [self._w[f"encoder{e}.point{i}.weight"] for i in range(self.config.point_layers)]
        bs = [self._w[f"encoder{e}.point{i}.bias"] for i in range(self.config.point_layers)]
        rows = k * min(n, POINT_BLOCK)
        xb = np.empty((rows, f), dtype=np.float32)
        bufs = [np.empty((rows, c), dtype=np.float32) for _ in range(3)]
        out = np.empty((n, c), dtype=np.float32)
        for p0 in range(0, n, POINT_BLOCK):
            p1 = min(n, p0 + POINT_BLOCK)
            m = k * (p1 - p0)
            h = xb[:m]
            h.reshape(k, p1 - p0, f)[...] = features[p0:p1].transpose(1, 0, 2)
            for i, (w, b) in enumerate(zip(ws, bs)):
                z, tmp = bufs[i % 2][:m], bufs[2][:m]
                np.matmul(h, w, out=z)
                z += b
                if 0.0 <= slope <= 1.0:  # LeakyReLU = max(z, slope z)
                    np.multiply(z, slope, out=tmp)
                    np.maximum(z, tmp, out=z)
                else:
                    _leaky_relu_(z, float(slope))
                h = z
            np.max(h.reshape(k, p1 - p0, c), axis=0, out=out[p0:p1])
        return out

    def _conv3(self, g: np.ndarray, name: str) -> np.ndarray:
        """3x3x3 cross-correlation, zero padding 1, of a (r, r, r, C) grid; + bias, LeakyReLU."""
        r, c = g.shape[0], g.shape[3]
        w = self._conv[f"{name}.weight"]
        padded = np.zeros((r + 2, r + 2, r + 2, c), dtype=np.float32)
        padded[1:-1, 1:-1, 1:-1] = g
        unfolded = np.empty((r + 2, r, r, 9, c), dtype=np.float32)
        for dj in range(3):
            for dk in range(3):
                unfolded[:, :, :, dj * 3 + dk] = padded[:, dj : dj + r, dk : dk + r]
        unfolded = unfolded.reshape(r + 2, r * r, 9 * c)
        out = unfolded[0:r].reshape(r**3, 9 * c) @ w[0]
        for di in (1, 2):
            out += unfolded[di : di + r].reshape(r**3, 9 * c) @ w[di]
        out += self._w[f"{name}.bias"]
        _leaky_relu_(out, self.config.negative_slope)
        return out.reshape(r, r, r, -1)

    @staticmethod
    def _pooling(inputs: NetworkInputs):
        """The (r^3, N) 0/1 sparse matrix summing each cube's points (rows: cubes)."""
        from scipy.sparse import csr_matrix

        r3 = inputs.resolution**3
        cube = np.asarray(inputs.cube, dtype=np.int64)
        indptr = np.zeros(r3 + 1, dtype=np.int64)
        np.cumsum(np.bincount(cube, minlength=r3), out=indptr[1:])
        order = np.argsort(cube, kind="stable")
        return csr_matrix((np.ones(len(cube), dtype=np.float32), order, indptr), shape=(r3, len(cube)))

    def _encoder(self, e: int, inputs: NetworkInputs) -> np.ndarray:
        """(r^3 + 1, C) cube features; the last row is zero ('outside the grid')."""
        r, c = inputs.resolution, self.config.width
        x = self._point_features(e, np.asarray(inputs.features, dtype=np.float32))
        pooled = self._pooling(inputs) @ x  # sums per cube
        pooled *= np.asarray(inputs.inverse_count, dtype=np.float32)[:, None]
        g = pooled.reshape(r, r, r, c)
        for i in range(self.config.conv_layers):
            g = self._conv3(g, f"encoder{e}.conv{i}")
        return np.concatenate([g.reshape(r**3, c), np.zeros((1, c), dtype=np.float32)])

    # -- the layers the shared forward flow (Model._forward) calls -------------------------
    def _inference(self):
        return _blas_threads(network_threads(training=False))

    def _encode(self, inputs: NetworkInputs) -> tuple:
        feats = [self._encoder(e, inputs) for e in range(self.config.num_encoders)]
        return (feats[0],) * 3 if len(feats) == 1 else tuple(feats)

    def _decode_occupancy(self, f_occ: np.ndarray, flat_o: np.ndarray) -> np.ndarray:
        return _sigmoid(self._mlp(f_occ[flat_o], "occupancy", self.config.decoder_layers, False)[:, 0])

    def _decode_edges(self, f_ori: np.ndarray, f_pnt: np.ndarray, flat_e: np.ndarray, lower: np.ndarray) -> tuple:
        c, n_dec = self.config.width, self.config.decoder_layers
        own = np.broadcast_to(f_ori[flat_e][:, None, :], (len(flat_e), 3, c))
        pair = np.concatenate([own, f_ori[lower]], axis=-1).reshape(-1, 2 * c)  # lower r^3: the zero row
        ori = _sigmoid(self._mlp(pair, "orientation", n_dec, False)[:, 0]).reshape(-1, 3)
        return ori, np.clip(self._mlp(f_pnt[flat_e], "point", n_dec, False), -1.0, 1.0)
