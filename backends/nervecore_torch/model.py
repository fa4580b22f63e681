"""``TorchModel``: the :class:`nervecore.model.Model` hooks in torch (forward, masked losses, Adam)."""

from __future__ import annotations

from typing import Dict, Optional

import numpy as np
import torch
import torch.nn.functional as F

from nervecore.model import Model, NetworkInputs, NetworkOutputs, Targets, lower_neighbours
from nervecore.threads import network_threads, torch_threads

from .network import NerveNet, from_layout, to_layout

__all__ = ["TorchModel", "losses"]


def losses(net: NerveNet, inputs: NetworkInputs, targets: Targets) -> Dict[str, torch.Tensor]:
    """The paper's masked losses: BCE on M_o (occupancy), BCE on M_e (3 faces per cube),
    L1 (summed over xyz, cube-local units, before clipping) on M_p; M_e = M_p = GT occupancy."""
    r = inputs.resolution
    dev = next(net.parameters()).device
    t = lambda a: torch.from_numpy(np.ascontiguousarray(a)).to(dev)  # noqa: E731
    f_occ, f_ori, f_pnt = net.encode(*_tensors(inputs, dev))
    flat_o = np.flatnonzero(inputs.mask_o)
    flat_e = np.flatnonzero(targets.mask_e)
    occ_logit = net.decode_occupancy(f_occ, t(flat_o))
    gt_occ = t(targets.occupancy.reshape(-1)[flat_o])
    l_o = F.binary_cross_entropy_with_logits(occ_logit, gt_occ)
    if len(flat_e):
        idx_e = t(flat_e)
        lower = t(lower_neighbours(flat_e, r))
        ori_logit = net.decode_orientation(f_ori, idx_e, lower)
        gt_ori = t(targets.orientation.reshape(-1, 3)[flat_e])
        l_e = F.binary_cross_entropy_with_logits(ori_logit, gt_ori)
        pnt = net.decode_point(f_pnt, idx_e)
        gt_pnt = t(targets.points.reshape(-1, 3)[flat_e])
        l_p = (pnt - gt_pnt).abs().sum(dim=1).mean()
    else:  # a shape without curves: only occupancy is learned
        l_e = l_p = occ_logit.new_zeros(())
    return {"loss": l_o + l_e + l_p, "occupancy": l_o, "orientation": l_e, "point": l_p}


def _tensors(inputs: NetworkInputs, device: torch.device):
    return (
        torch.from_numpy(inputs.features).to(device),
        torch.from_numpy(inputs.cube).to(device),
        torch.from_numpy(inputs.inverse_count).to(device),
    )


class TorchModel(Model):
    """NerVE in torch, float32, on the CPU unless moved with :meth:`to` (e.g. ``"cuda"``)."""

    backend = "torch"

    @property
    def device(self) -> torch.device:
        return next(self.net.parameters()).device

    def to(self, device) -> "TorchModel":
        """Move the network and the Adam state to ``device``; returns self."""
        device = torch.device(device)
        self.net.to(device)
        if self._optimizer is not None:  # (Module.to moves the parameters' grads)
            for state in self._optimizer.state.values():
                for key, value in state.items():
                    if torch.is_tensor(value) and key != "step":
                        state[key] = value.to(device)
        return self  # a pending (loaded, not yet used) Adam state goes to the device when applied

    def _build(self, weights: Dict[str, np.ndarray]) -> None:
        torch.manual_seed(self.seed)  # nothing random runs, but keep torch's global RNG reproducible
        self.net = NerveNet(self.config)
        self._layout = self.net.named_layout()
        self._set_weights(weights)
        # Adam is built by the first training step (or the first use of ``optimizer``): building
        # torch.optim.Adam imports torch._dynamo (about as long as importing torch), which
        # prediction never needs. A checkpoint's Adam state waits here, as NumPy, until then.
        self._optimizer: Optional[torch.optim.Optimizer] = None
        self._pending_optimizer_state: Optional[Dict[str, np.ndarray]] = None

    @property
    def optimizer(self) -> "torch.optim.Optimizer":
        """The Adam optimizer (built on first use, with any Adam state loaded from a checkpoint)."""
        if self._optimizer is None:
            for p in self.net.parameters():
                if p.grad is None:
                    p.grad = torch.zeros_like(p)  # unused decoders get zero (not None) grads, as in optax
            self._optimizer = torch.optim.Adam(self.net.parameters(), lr=self.config.learning_rate)
            pending, self._pending_optimizer_state = self._pending_optimizer_state, None
            if pending is not None:
                self._apply_optimizer_state(pending)
        return self._optimizer

    def _get_weights(self) -> Dict[str, np.ndarray]:
        return {n: to_layout(p.detach(), kind).cpu().numpy().copy() for n, (p, kind) in self._layout.items()}

    def _set_weights(self, weights: Dict[str, np.ndarray]) -> None:
        with torch.no_grad():
            for name, (p, kind) in self._layout.items():
                p.copy_(from_layout(torch.from_numpy(np.asarray(weights[name], dtype=np.float32)), kind).to(p.device))

    def _forward(self, inputs: NetworkInputs, mask_e: Optional[np.ndarray] = None) -> NetworkOutputs:
        with torch_threads(torch, network_threads(training=False)):
            return self._forward_threads(inputs, mask_e)

    def _forward_threads(self, inputs: NetworkInputs, mask_e: Optional[np.ndarray]) -> NetworkOutputs:
        r = inputs.resolution
        self.net.eval()
        dev = self.device
        t = lambda a: torch.from_numpy(np.ascontiguousarray(a)).to(dev)  # noqa: E731
        with torch.inference_mode():
            f_occ, f_ori, f_pnt = self.net.encode(*_tensors(inputs, dev))
            flat_o = np.flatnonzero(inputs.mask_o)
            occ = torch.sigmoid(self.net.decode_occupancy(f_occ, t(flat_o))).cpu().numpy()
            occ_prob = np.zeros(r**3, dtype=np.float32)
            occ_prob[flat_o] = occ
            if mask_e is None:
                mask_e = (occ_prob >= self.config.threshold).reshape(r, r, r)
            flat_e = np.flatnonzero(mask_e)
            ori_prob = np.zeros((r**3, 3), dtype=np.float32)
            points = np.zeros((r**3, 3), dtype=np.float32)
            if len(flat_e):
                idx_e, lower = t(flat_e), t(lower_neighbours(flat_e, r))
                ori_prob[flat_e] = torch.sigmoid(self.net.decode_orientation(f_ori, idx_e, lower)).cpu().numpy()
                points[flat_e] = self.net.decode_point(f_pnt, idx_e).clamp(-1.0, 1.0).cpu().numpy()
        return NetworkOutputs(
            occupancy_prob=occ_prob.reshape(r, r, r),
            orientation_prob=ori_prob.reshape(r, r, r, 3),
            points=points.reshape(r, r, r, 3),
            mask_e=np.asarray(mask_e, dtype=bool).reshape(r, r, r),
        )

    def _train_step(self, inputs: NetworkInputs, targets: Targets) -> Dict[str, float]:
        with torch_threads(torch, network_threads(training=True)):
            self.net.train()
            self.optimizer.zero_grad(set_to_none=False)
            parts = losses(self.net, inputs, targets)
            parts["loss"].backward()
            self.optimizer.step()
            return {k: float(v.detach()) for k, v in parts.items()}

    def _get_optimizer_state(self) -> Optional[Dict[str, np.ndarray]]:
        if self._optimizer is None:  # never stepped here: the loaded state, if any, unchanged
            pending = self._pending_optimizer_state
            if pending is None:
                return None
            return {k: np.array(v, dtype=np.float32) for k, v in pending.items()}
        state = self._optimizer.state
        out: Dict[str, np.ndarray] = {}
        step = 0.0
        for name, (p, kind) in self._layout.items():
            s = state.get(p)
            if not s:
                return None  # never stepped
            step = float(s["step"])
            out[f"m.{name}"] = to_layout(s["exp_avg"], kind).cpu().numpy().copy()
            out[f"v.{name}"] = to_layout(s["exp_avg_sq"], kind).cpu().numpy().copy()
        out["step"] = np.array(step, dtype=np.float32)
        return out

    def _set_optimizer_state(self, opt: Dict[str, np.ndarray]) -> None:
        names = list(self._layout)
        need = ["step"] + [f"{w}.{n}" for n in names for w in ("m", "v")]
        missing = [k for k in need if k not in opt]
        if missing:
            raise ValueError(f"optimizer state incomplete (missing {', '.join(missing[:3])} ...)")
        shapes = {name: tuple(to_layout(p, kind).shape) for name, (p, kind) in self._layout.items()}
        for name, shape in shapes.items():
            for w in ("m", "v"):
                if np.shape(opt[f"{w}.{name}"]) != shape:
                    raise ValueError(f"optimizer state {w}.{name} has shape {np.shape(opt[f'{w}.{name}'])}, the weight {shape}")
        state = {"step": np.array(float(opt["step"]), dtype=np.float32)}
        state.update({f"{w}.{n}": np.array(opt[f"{w}.{n}"], dtype=np.float32) for n in names for w in ("m", "v")})
        if self._optimizer is None:
            self._pending_optimizer_state = state  # applied when Adam is built (see ``optimizer``)
        else:
            self._apply_optimizer_state(state)

    def _apply_optimizer_state(self, opt: Dict[str, np.ndarray]) -> None:
        step = float(opt["step"])

        def moment(key: str, p: torch.Tensor, kind: str) -> torch.Tensor:
            a = torch.from_numpy(np.asarray(opt[key], dtype=np.float32))
            return from_layout(a, kind).contiguous().clone().to(p.device)

        for name, (p, kind) in self._layout.items():
            self._optimizer.state[p] = {
                "step": torch.tensor(step),
                "exp_avg": moment(f"m.{name}", p, kind),
                "exp_avg_sq": moment(f"v.{name}", p, kind),
            }
