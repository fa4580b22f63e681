"""``TorchModel``: the :class:`nervecore.model.Model` hooks in torch (forward, masked losses, Adam)."""

from __future__ import annotations

from typing import Dict, Optional

import numpy as np
import torch
import torch.nn.functional as F

from nervecore.model import Model, NetworkInputs, NetworkOutputs, Targets, lower_neighbours

from .network import NerveNet, from_layout, to_layout

__all__ = ["TorchModel", "losses"]


def losses(net: NerveNet, inputs: NetworkInputs, targets: Targets) -> Dict[str, torch.Tensor]:
    """The paper's masked losses: BCE on M_o (occupancy), BCE on M_e (3 faces per cube),
    L1 (summed over xyz, cube-local units, before clipping) on M_p; M_e = M_p = GT occupancy."""
    r = inputs.resolution
    f_occ, f_ori, f_pnt = net.encode(*_tensors(inputs))
    idx_o = torch.from_numpy(np.flatnonzero(inputs.mask_o))
    flat_e = np.flatnonzero(targets.mask_e)
    occ_logit = net.decode_occupancy(f_occ, idx_o)
    gt_occ = torch.from_numpy(targets.occupancy.reshape(-1)[idx_o.numpy()])
    l_o = F.binary_cross_entropy_with_logits(occ_logit, gt_occ)
    if len(flat_e):
        idx_e = torch.from_numpy(flat_e)
        lower = torch.from_numpy(lower_neighbours(flat_e, r))
        ori_logit = net.decode_orientation(f_ori, idx_e, lower)
        gt_ori = torch.from_numpy(targets.orientation.reshape(-1, 3)[flat_e])
        l_e = F.binary_cross_entropy_with_logits(ori_logit, gt_ori)
        pnt = net.decode_point(f_pnt, idx_e)
        gt_pnt = torch.from_numpy(targets.points.reshape(-1, 3)[flat_e])
        l_p = (pnt - gt_pnt).abs().sum(dim=1).mean()
    else:  # a shape without curves: only occupancy is learned
        l_e = l_p = occ_logit.new_zeros(())
    return {"loss": l_o + l_e + l_p, "occupancy": l_o, "orientation": l_e, "point": l_p}


def _tensors(inputs: NetworkInputs):
    return (
        torch.from_numpy(inputs.features),
        torch.from_numpy(inputs.cube),
        torch.from_numpy(inputs.inverse_count),
    )


class TorchModel(Model):
    """NerVE in torch (CPU or whatever device torch's default is; float32)."""

    backend = "torch"

    def _build(self, weights: Dict[str, np.ndarray]) -> None:
        torch.manual_seed(self.seed)  # nothing random runs, but keep torch's global RNG reproducible
        self.net = NerveNet(self.config)
        self._layout = self.net.named_layout()
        self._set_weights(weights)
        for p in self.net.parameters():
            p.grad = torch.zeros_like(p)  # unused decoders get zero (not None) grads, as in optax
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=self.config.learning_rate)

    def _get_weights(self) -> Dict[str, np.ndarray]:
        return {n: to_layout(p.detach(), kind).numpy().copy() for n, (p, kind) in self._layout.items()}

    def _set_weights(self, weights: Dict[str, np.ndarray]) -> None:
        with torch.no_grad():
            for name, (p, kind) in self._layout.items():
                p.copy_(from_layout(torch.from_numpy(np.asarray(weights[name], dtype=np.float32)), kind))

    def _forward(self, inputs: NetworkInputs, mask_e: Optional[np.ndarray] = None) -> NetworkOutputs:
        r = inputs.resolution
        self.net.eval()
        with torch.inference_mode():
            f_occ, f_ori, f_pnt = self.net.encode(*_tensors(inputs))
            flat_o = np.flatnonzero(inputs.mask_o)
            occ = torch.sigmoid(self.net.decode_occupancy(f_occ, torch.from_numpy(flat_o))).numpy()
            occ_prob = np.zeros(r**3, dtype=np.float32)
            occ_prob[flat_o] = occ
            if mask_e is None:
                mask_e = (occ_prob >= self.config.threshold).reshape(r, r, r)
            flat_e = np.flatnonzero(mask_e)
            ori_prob = np.zeros((r**3, 3), dtype=np.float32)
            points = np.zeros((r**3, 3), dtype=np.float32)
            if len(flat_e):
                idx_e = torch.from_numpy(flat_e)
                lower = torch.from_numpy(lower_neighbours(flat_e, r))
                ori_prob[flat_e] = torch.sigmoid(self.net.decode_orientation(f_ori, idx_e, lower)).numpy()
                points[flat_e] = self.net.decode_point(f_pnt, idx_e).clamp(-1.0, 1.0).numpy()
        return NetworkOutputs(
            occupancy_prob=occ_prob.reshape(r, r, r),
            orientation_prob=ori_prob.reshape(r, r, r, 3),
            points=points.reshape(r, r, r, 3),
            mask_e=np.asarray(mask_e, dtype=bool).reshape(r, r, r),
        )

    def _train_step(self, inputs: NetworkInputs, targets: Targets) -> Dict[str, float]:
        self.net.train()
        self.optimizer.zero_grad(set_to_none=False)
        parts = losses(self.net, inputs, targets)
        parts["loss"].backward()
        self.optimizer.step()
        return {k: float(v.detach()) for k, v in parts.items()}

    def _get_optimizer_state(self) -> Optional[Dict[str, np.ndarray]]:
        state = self.optimizer.state
        out: Dict[str, np.ndarray] = {}
        step = 0.0
        for name, (p, kind) in self._layout.items():
            s = state.get(p)
            if not s:
                return None  # never stepped
            step = float(s["step"])
            out[f"m.{name}"] = to_layout(s["exp_avg"], kind).numpy().copy()
            out[f"v.{name}"] = to_layout(s["exp_avg_sq"], kind).numpy().copy()
        out["step"] = np.array(step, dtype=np.float32)
        return out

    def _set_optimizer_state(self, opt: Dict[str, np.ndarray]) -> None:
        names = list(self._layout)
        need = ["step"] + [f"{w}.{n}" for n in names for w in ("m", "v")]
        missing = [k for k in need if k not in opt]
        if missing:
            raise ValueError(f"optimizer state incomplete (missing {', '.join(missing[:3])} ...)")
        step = float(opt["step"])
        for name, (p, kind) in self._layout.items():
            self.optimizer.state[p] = {
                "step": torch.tensor(step),
                "exp_avg": from_layout(torch.from_numpy(np.asarray(opt[f"m.{name}"], dtype=np.float32)), kind).contiguous().clone(),
                "exp_avg_sq": from_layout(torch.from_numpy(np.asarray(opt[f"v.{name}"], dtype=np.float32)), kind).contiguous().clone(),
            }
