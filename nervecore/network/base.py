"""The :class:`Model` base: weights, prediction and the network's forward flow, shared by every backend.

Paper Sec. 3.2 and supplement A.1. A backend (``backends/nervecore_torch``,
``backends/nervecore_jax``, :mod:`nervecore.numpy_backend`) implements only its layers: it
receives ready NumPy arrays (:class:`~nervecore.network.NetworkInputs`,
:class:`~nervecore.network.Targets`) and returns NumPy arrays; which cubes each decoder sees
(occupancy on M_o, orientation and point on M_e = the predicted or the given occupied cubes)
is decided here, once, in :meth:`Model._forward`.

Contract for a backend class (a subclass of :class:`Model`)::

    _build(weights)              # framework state from named float32 weights
    _set_weights(weights)        # named float32 arrays in the layout of weight_shapes(config)
    _get_weights() -> dict       # the same names and shapes
    _encode(inputs)              # -> (f_occ, f_ori, f_pnt) cube features (any array type; may be the same object)
    _decode_occupancy(f_occ, flat_o)            # -> (n,) float32 occupancy probabilities of cubes flat_o
    _decode_edges(f_ori, f_pnt, flat_e, lower)  # -> (n, 3) orientation probabilities, (n, 3) points in [-1, 1]
    _inference()                 # a context the three calls above run in (threads, no-grad; optional)
    _train_step(inputs, targets) # one Adam step (batch 1) -> dict of float losses
    _train_batch(batch, count, world_size)  # one Adam step on several samples (optional; see fit)
    _get_optimizer_state() / _set_optimizer_state(state)   # Adam moments, same names (optional)

``flat_o`` / ``flat_e`` are C-order flat cube indices; ``lower`` (n, 3) the flat index of each
cube's lower neighbour along i, j, k, or r^3 (a zero feature row) on the grid's lower boundary
(:func:`~nervecore.network.lower_neighbours`).
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Dict, Optional

import numpy as np

from ..grid import NerveGrid
from .config import ModelConfig
from .inputs import NetworkInputs, _inputs_from_neighbours, _prepare, lower_neighbours, prepare_inputs
from .outputs import NetworkOutputs, check_mask, outputs_to_grid
from .training import Training
from .weights import check_weights, init_weights, write_weights

__all__ = ["Model", "check_tta", "resolve_tta", "MAX_TTA", "AUTO_TTA", "AUTO_TTA_POINTS"]

MAX_TTA = 48  # the signed axis permutations (nervecore.symmetry)

#: ``tta="auto"``: clouds of at least AUTO_TTA_POINTS points are averaged over AUTO_TTA copies,
#: smaller ones are not. Big clouds: on the synthetic part of ``benchmarks/big_cloud_match.py``
#: one copy gave a 1,048,576-point cloud and its 262,144-point subsample different curves on
#: 3 of 3 seeds (circles breaking into arcs where a few cubes near the threshold differ), 4
#: copies the same 12 lines and 2 circles on all 3 (CD between them 3e-6 to 5e-6); on 60
#: held-out parts at 262,144 points curve F1 0.639 -> 0.674 and median parametric CD 0.00133
#: -> 0.00097 (mean 0.00928 -> 0.00934). The copies cost about 0.3 s (torch) to 1 s (numpy)
#: more, beside a second or more of reading and thinning such a cloud. Ordinary clouds (the
#: 32768-point protocol, the 0.5 s predict budget) are predicted once, as before.
AUTO_TTA = 4
AUTO_TTA_POINTS = 131072


def check_tta(tta) -> int:
    """The number of test-time symmetry copies as an int in 1..48, or a ValueError."""
    if isinstance(tta, bool) or not isinstance(tta, (int, np.integer)) or not 1 <= tta <= MAX_TTA:
        raise ValueError(f"tta must be an int from 1 (off) to {MAX_TTA} (all signed axis permutations), got {tta!r}")
    return int(tta)


def resolve_tta(tta, n_points: int) -> int:
    """The copies K for a cloud of ``n_points``: ``"auto"`` gives :data:`AUTO_TTA` from
    :data:`AUTO_TTA_POINTS` points up and 1 below; an int is checked by :func:`check_tta`."""
    if isinstance(tta, str):
        if tta != "auto":
            raise ValueError(f"tta must be 'auto' or an int from 1 (off) to {MAX_TTA}, got {tta!r}")
        return AUTO_TTA if n_points >= AUTO_TTA_POINTS else 1
    return check_tta(tta)


class Model(Training):
    """A NerVE network; a backend subclasses it and implements the underscored hooks.

    Use :func:`~nervecore.network.create_model` / :func:`~nervecore.network.load_model` rather
    than the constructor. Training (``fit``) comes from :class:`~nervecore.network.training.Training`.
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

    def _encode(self, inputs: NetworkInputs) -> tuple:
        """(f_occ, f_ori, f_pnt): the cube features each decoder reads (r^3 + 1 rows, the last zero)."""
        raise NotImplementedError

    def _decode_occupancy(self, f_occ, flat_o: np.ndarray) -> np.ndarray:
        """(n,) float32 occupancy probabilities of the cubes ``flat_o``."""
        raise NotImplementedError

    def _decode_edges(self, f_ori, f_pnt, flat_e: np.ndarray, lower: np.ndarray) -> tuple:
        """(n, 3) float32 face orientation probabilities and (n, 3) cube-local points clipped to
        [-1, 1] of the cubes ``flat_e`` (``lower``: their lower neighbours, see the module doc)."""
        raise NotImplementedError

    def _inference(self):
        """The context the forward pass runs in (thread counts, no gradients)."""
        return contextlib.nullcontext()

    def _get_optimizer_state(self) -> Optional[Dict[str, np.ndarray]]:
        """Adam state as ``step`` (scalar) and ``m.<name>`` / ``v.<name>``, or None before training."""
        return None

    def _set_optimizer_state(self, state: Dict[str, np.ndarray]) -> None:
        pass

    # -- the forward flow ----------------------------------------------------------------
    def _forward(self, inputs: NetworkInputs, mask_e: Optional[np.ndarray] = None,
                 recover: Optional[dict] = None) -> NetworkOutputs:
        """The network on prepared inputs: occupancy on M_o; orientation and point on ``mask_e``
        (None: the cubes whose occupancy probability reaches ``config.threshold``, and with
        ``recover`` options those :func:`nervecore.network.recovery.recovered_cubes` adds)."""
        r = inputs.resolution
        with self._inference():
            f_occ, f_ori, f_pnt = self._encode(inputs)
            flat_o = np.flatnonzero(inputs.mask_o)
            occ_prob = np.zeros(r**3, dtype=np.float32)
            occ_prob[flat_o] = self._decode_occupancy(f_occ, flat_o)
            if mask_e is None:
                mask_e = (occ_prob >= self.config.threshold).reshape(r, r, r)
                if recover is not None:
                    mask_e = mask_e | self._recovered(occ_prob.reshape(r, r, r), inputs, recover)
            mask_e = check_mask(mask_e, r, "mask_e")
            flat_e = np.flatnonzero(mask_e)
            ori_prob = np.zeros((r**3, 3), dtype=np.float32)
            points = np.zeros((r**3, 3), dtype=np.float32)
            if len(flat_e):
                ori_prob[flat_e], points[flat_e] = self._decode_edges(f_ori, f_pnt, flat_e, lower_neighbours(flat_e, r))
        return NetworkOutputs(
            occupancy_prob=occ_prob.reshape(r, r, r),
            orientation_prob=ori_prob.reshape(r, r, r, 3),
            points=points.reshape(r, r, r, 3),
            mask_e=mask_e,
        )

    def _recovered(self, occupancy_prob: np.ndarray, inputs: NetworkInputs, recover: dict) -> np.ndarray:
        """(r, r, r) bool: the cubes crease recovery adds (:mod:`nervecore.network.recovery`)."""
        from .recovery import recovered_cubes

        return recovered_cubes(occupancy_prob, inputs.points, inputs.cube, inputs.mask_o, self.config.threshold,
                               **recover)

    def predict_inputs(self, inputs: NetworkInputs, mask_e: Optional[np.ndarray] = None) -> NetworkOutputs:
        """Raw dense outputs for prepared inputs (``mask_e`` None = predicted occupancy)."""
        return self._forward(inputs, mask_e)

    # -- public API --------------------------------------------------------------------
    @property
    def resolution(self) -> int:
        return self.config.resolution

    def get_weights(self) -> Dict[str, np.ndarray]:
        """Named float32 copies of every parameter (the shared layout)."""
        return {n: np.array(w, dtype=np.float32) for n, w in self._get_weights().items()}

    def set_weights(self, weights: Dict[str, np.ndarray]) -> None:
        self._set_weights(check_weights(weights, self.config, "set_weights"))

    def predict(self, points, tta: int | str = "auto", recover: Optional[dict] = None) -> NerveGrid:
        """Predict the NerVE grid of a raw point cloud (N, 3) in any frame.

        The cloud is normalised internally; the grid is in grid coordinates and its
        ``transform`` maps input-frame coordinates into it (``grid.transform.to_input`` maps back).

        ``tta``: test-time symmetry averaging over K = ``tta`` copies (an int in 1..48; 1 is the
        plain prediction; ``"auto"``, the default, is 1 for clouds below 131072 points and 4 from
        there up, :func:`resolve_tta`). The rule: the cloud is normalised and thinned once;
        copy k sees the grid-frame points ``g @ P_k.T`` for the k-th of
        :func:`nervecore.symmetry.signed_permutations` (identity first, then flips), with the
        original kNN (isometries keep neighbours) and M_o moved by ``P_k``. Every copy decodes
        orientation and point on all of its M_o cubes; its dense outputs are mapped back by
        ``P_k^-1`` (:func:`nervecore.symmetry.apply_to_grid_arrays`) and occupancy, orientation
        and cube-local point are averaged over the K copies. Then M_e = averaged occupancy >=
        threshold and the grid is built from the averages as in the plain prediction. With
        K = 48 (the whole group) the prediction is equivariant: predicting ``P`` applied to the
        cloud gives ``P`` applied to the grid. Costs about K network passes.

        ``recover``: options of the crease recovery (:mod:`nervecore.network.recovery`, on by
        default: M_o cubes of occupancy 0.3-0.5 whose points read as a crease are occupied too,
        decoded like the others; ``{"enabled": False}`` gives the plain threshold). With
        ``tta`` it acts on the averaged occupancy.
        """
        from .recovery import recovery_options

        rec = recovery_options(recover)
        rec = rec if rec["enabled"] else None
        k = resolve_tta(tta, len(points) if hasattr(points, "__len__") else 0)
        if k == 1:
            inputs = prepare_inputs(points, self.config)
            out = self._forward(inputs, recover=rec)
        else:
            inputs, nn = _prepare(points, self.config)
            out = self._forward_tta(inputs, nn, k, recover=rec)
        return outputs_to_grid(out, inputs, self.config.threshold, occupied=out.mask_e)

    def _forward_tta(self, inputs: NetworkInputs, nn: np.ndarray, k: int,
                     recover: Optional[dict] = None) -> NetworkOutputs:
        """The averaged dense outputs of the first ``k`` symmetric copies (see :meth:`predict`)."""
        from ..symmetry import apply_to_cubes, apply_to_grid_arrays, invert, signed_permutations

        r = inputs.resolution
        occ = np.zeros((r, r, r))
        ori = np.zeros((r, r, r, 3))
        local = np.zeros((r, r, r, 3))
        for matrix in signed_permutations()[:k]:
            mask_k = apply_to_cubes(inputs.mask_o, matrix)
            inputs_k = _inputs_from_neighbours(inputs.points @ matrix.T, nn, self.config, inputs.transform, mask_k,
                                               inputs.variation)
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
        if recover is not None:
            mask_e = mask_e | self._recovered(occ, inputs, recover)
        ori = np.where(mask_e[..., None], ori / k, 0.0)
        local = np.where(mask_e[..., None], local / k, 0.0)
        return NetworkOutputs(occupancy_prob=occ, orientation_prob=ori, points=local, mask_e=mask_e)


    def prepare(self, sample) -> tuple:
        """(NetworkInputs, Targets) of an object with ``points`` and ``curves`` (input frame);
        a :class:`PreparedSample` passes through (so callers can cache preparation)."""
        from ..prefetch import prepare_sample

        return prepare_sample(sample, self.config)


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

