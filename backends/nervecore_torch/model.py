"""``TorchModel``: the :class:`nervecore.network.Model` hooks in torch (the layers of the shared
forward flow, masked losses, Adam)."""

from __future__ import annotations

import contextlib
from typing import Dict, List, Optional, Tuple

import numpy as np
import torch
import torch.nn.functional as F

from nervecore.network import Model, NetworkInputs, Targets, training_cubes
from nervecore.threads import network_threads, torch_threads

from .network import NerveNet, from_layout, to_layout

__all__ = ["TorchModel", "losses", "batch_losses", "all_reduce_sum"]


def losses(net: NerveNet, inputs: NetworkInputs, targets: Targets) -> Dict[str, torch.Tensor]:
    """The paper's masked losses: BCE on M_o (occupancy), BCE on M_e (3 faces per cube),
    L1 (summed over xyz, cube-local units, before clipping) on M_p; M_e = M_p = GT occupancy
    (the cubes of :func:`nervecore.network.training_cubes`)."""
    dev = next(net.parameters()).device
    t = lambda a: torch.from_numpy(np.ascontiguousarray(a)).to(dev)  # noqa: E731
    f_occ, f_ori, f_pnt = net.encode(*_tensors(inputs, dev))
    cubes = training_cubes(inputs, targets)
    occ_logit = net.decode_occupancy(f_occ, t(cubes.flat_o))
    l_o = F.binary_cross_entropy_with_logits(occ_logit, t(cubes.gt_occ))
    if len(cubes.flat_e):
        idx_e = t(cubes.flat_e)
        ori_logit = net.decode_orientation(f_ori, idx_e, t(cubes.lower_e))
        l_e = F.binary_cross_entropy_with_logits(ori_logit, t(cubes.gt_ori))
        pnt = net.decode_point(f_pnt, idx_e)
        l_p = (pnt - t(cubes.gt_pnt)).abs().sum(dim=1).mean()
    else:  # a shape without curves: only occupancy is learned
        l_e = l_p = occ_logit.new_zeros(())
    return {"loss": l_o + l_e + l_p, "occupancy": l_o, "orientation": l_e, "point": l_p}


def batch_losses(net: NerveNet, batch: List[Tuple[NetworkInputs, Targets]], count: int) -> Dict[str, torch.Tensor]:
    """``sum over the batch of each sample's losses (as :func:`losses`) / count``, in one
    batched pass: the clouds' points concatenated, cube indices of sample b offset by b r^3,
    the convolutions on a (B, C, r, r, r) batch, the decoders on the concatenated cube lists
    with per-element weights 1 / (the sample's list length * count). ``count`` is the size of
    the global batch (this rank's ``batch`` is part of it)."""
    r = net.config.resolution
    r3, b_n = r**3, len(batch)
    dev = next(net.parameters()).device
    t = lambda a: torch.from_numpy(np.ascontiguousarray(a)).to(dev)  # noqa: E731
    features = np.concatenate([i.features for i, _ in batch])
    cube = np.concatenate([i.cube + b * r3 for b, (i, _) in enumerate(batch)])
    inv = np.concatenate([i.inverse_count for i, _ in batch])
    f_occ, f_ori, f_pnt = net.encode(t(features), t(cube), t(inv), batch=b_n)
    idx_o, w_o, gt_o, idx_e, low_e, w_e, gt_e, gt_p = [], [], [], [], [], [], [], []
    for b, (inputs, targets) in enumerate(batch):
        c = training_cubes(inputs, targets)
        idx_o.append(c.flat_o + b * r3)
        w_o.append(np.full(len(c.flat_o), 1.0 / (len(c.flat_o) * count), np.float32))
        gt_o.append(c.gt_occ)
        if len(c.flat_e):
            idx_e.append(c.flat_e + b * r3)
            low_e.append(np.where(c.lower_e == r3, b_n * r3, c.lower_e + b * r3))  # outside the grid: the zero row
            w_e.append(np.full(len(c.flat_e), 1.0 / (len(c.flat_e) * count), np.float32))
            gt_e.append(c.gt_ori)
            gt_p.append(c.gt_pnt)
    occ_logit = net.decode_occupancy(f_occ, t(np.concatenate(idx_o)))
    bce_o = F.binary_cross_entropy_with_logits(occ_logit.float(), t(np.concatenate(gt_o)), reduction="none")
    l_o = (bce_o * t(np.concatenate(w_o))).sum()
    if idx_e:
        idx, weight = t(np.concatenate(idx_e)), t(np.concatenate(w_e))
        ori_logit = net.decode_orientation(f_ori, idx, t(np.concatenate(low_e)))
        bce_e = F.binary_cross_entropy_with_logits(ori_logit.float(), t(np.concatenate(gt_e)), reduction="none")
        l_e = (bce_e.sum(dim=1) * weight).sum() / 3.0
        pnt = net.decode_point(f_pnt, idx).float()
        l_p = ((pnt - t(np.concatenate(gt_p))).abs().sum(dim=1) * weight).sum()
    else:  # no curves in this batch: only occupancy is learned
        l_e = l_p = l_o.new_zeros(())
    return {"loss": l_o + l_e + l_p, "occupancy": l_o, "orientation": l_e, "point": l_p}


_PARTS = ("loss", "occupancy", "orientation", "point")


def all_reduce_sum(tensors: List[torch.Tensor]) -> None:
    """Sum ``tensors`` in place over the ranks of torch.distributed's default process group, as
    one flat buffer (one collective per step; gloo on the CPU, NCCL on GPUs)."""
    import torch.distributed as dist

    flat = torch.cat([x.reshape(-1) for x in tensors])
    dist.all_reduce(flat, op=dist.ReduceOp.SUM)
    offset = 0
    for x in tensors:
        n = x.numel()
        x.copy_(flat[offset: offset + n].view_as(x))
        offset += n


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

    # -- the layers the shared forward flow (Model._forward) calls -------------------------
    @contextlib.contextmanager
    def _inference(self):
        with torch_threads(torch, network_threads(training=False)), torch.inference_mode():
            self.net.eval()
            yield

    def _tensor(self, a: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(a)).to(self.device)

    def _encode(self, inputs: NetworkInputs) -> tuple:
        return self.net.encode(*_tensors(inputs, self.device))

    def _decode_occupancy(self, f_occ, flat_o: np.ndarray) -> np.ndarray:
        return torch.sigmoid(self.net.decode_occupancy(f_occ, self._tensor(flat_o))).cpu().numpy()

    def _decode_edges(self, f_ori, f_pnt, flat_e: np.ndarray, lower: np.ndarray) -> tuple:
        idx_e = self._tensor(flat_e)
        ori = torch.sigmoid(self.net.decode_orientation(f_ori, idx_e, self._tensor(lower))).cpu().numpy()
        return ori, self.net.decode_point(f_pnt, idx_e).clamp(-1.0, 1.0).cpu().numpy()

    #: Mixed precision (bf16 autocast of the forward pass) on CUDA; set by ``nervecore train --amp``.
    amp: bool = False

    def _autocast(self):
        if not self.amp:
            return contextlib.nullcontext()
        if self.device.type != "cuda":
            raise ValueError("mixed precision (--amp) needs the network on a CUDA device")
        return torch.autocast(device_type="cuda", dtype=torch.bfloat16)

    def _set_lr(self) -> None:
        lr = self.config.learning_rate * self.lr_scale()
        for group in self.optimizer.param_groups:
            group["lr"] = lr

    def _train_step(self, inputs: NetworkInputs, targets: Targets) -> Dict[str, float]:
        with torch_threads(torch, network_threads(training=True)):
            self.net.train()
            self.optimizer.zero_grad(set_to_none=False)
            with self._autocast():
                parts = losses(self.net, inputs, targets)
            parts["loss"].backward()
            self._set_lr()
            self.optimizer.step()
            return {k: float(v.detach()) for k, v in parts.items()}

    def _train_batch(self, batch: list, count: int, world_size: int) -> Dict[str, float]:
        """One Adam step on this rank's ``batch`` of a global batch of ``count`` samples; with
        ``world_size`` > 1 the gradients (and the reported losses) are summed over the ranks of
        torch.distributed's default group by an explicit all-reduce after the backward pass
        (what DistributedDataParallel does; its wrapper needs one ``forward``, this network has
        an encoder and three decoders called separately)."""
        with torch_threads(torch, network_threads(training=True)):
            self.net.train()
            opt = self.optimizer
            opt.zero_grad(set_to_none=False)
            if batch:
                with self._autocast():
                    parts = batch_losses(self.net, batch, count)
                parts["loss"].backward()
                values = torch.stack([parts[k].detach().float() for k in _PARTS])
            else:  # a short last global batch left this rank nothing: it adds zero gradients
                values = torch.zeros(len(_PARTS), device=self.device)
            if world_size > 1:
                all_reduce_sum([p.grad for p in self.net.parameters()] + [values])
            self._set_lr()
            opt.step()
            return {k: float(v) for k, v in zip(_PARTS, values.cpu().tolist())}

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
