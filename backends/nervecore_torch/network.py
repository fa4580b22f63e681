"""NerVE layers in torch (paper Sec. 3.2, supplement A.1): point MLP + max over neighbours,
mean pooling into cubes, 3x3x3 convolutions, and three MLP decoders.

On the CPU the encoder runs a faster form of the same arithmetic (``NerveNet(reference=False)``,
the default; ``reference=True`` is the plain autograd form it is tested against):

- the per-neighbour MLP and the max over the k neighbours are one autograd function that works
  through the N x k rows in blocks of :data:`POINT_BLOCK` points, forward and backward, so each
  block's matmul, bias, LeakyReLU and max (and their gradients) run while the block is in the
  cache; the max's gradient is split among ties exactly as ``amax``'s; inference keeps only one
  block's activations (memory bounded for big clouds);
- the 3x3x3 convolutions run channels-last (the pooled (r^3, C) rows already are that layout):
  no transposing copies, and oneDNN's channels-last kernels are faster on the CPU.
"""

from __future__ import annotations

from typing import Dict, List, Optional, Tuple

import torch
import torch.nn.functional as F
from torch import nn

from nervecore.network import ModelConfig

__all__ = ["NerveNet", "Encoder", "MLP", "point_mlp_max", "POINT_BLOCK"]

#: Points per block of the fused per-neighbour MLP (x k rows; a block's activations fit the L2 cache).
POINT_BLOCK = 1024
_leaky_relu_backward = torch.ops.aten.leaky_relu_backward


class _PointMLPMax(torch.autograd.Function):
    """max over k of LeakyReLU MLP layers on (N, k, F) rows -> (N, C); see :func:`point_mlp_max`."""

    @staticmethod
    def forward(ctx, features, slope, block, *params):
        n, k, f = features.shape
        x = features.reshape(n * k, f)
        ws, bs = params[0::2], params[1::2]
        wts = [w.t().contiguous() for w in ws]
        c = ws[-1].shape[0]
        hs = [x.new_empty(n * k, w.shape[0]) for w in ws]  # every layer's output, for the backward
        out = x.new_empty(n, c)
        for p0 in range(0, n, block):
            p1 = min(n, p0 + block)
            h = x[p0 * k : p1 * k]
            for wt, b, buf in zip(wts, bs, hs):
                z = buf[p0 * k : p1 * k]
                torch.mm(h, wt, out=z)
                z.add_(b)
                F.leaky_relu(z, slope, inplace=True)
                h = z
            torch.amax(h.view(p1 - p0, k, c), dim=1, out=out[p0:p1])
        ctx.slope, ctx.block, ctx.k = slope, block, k
        ctx.save_for_backward(x, out, *hs, *ws)
        return out

    @staticmethod
    def backward(ctx, grad):
        x, out, *rest = ctx.saved_tensors
        nl = len(rest) // 2
        hs, ws = rest[:nl], rest[nl:]
        slope, block, k = ctx.slope, ctx.block, ctx.k
        n, c = out.shape
        grad = grad.contiguous()
        dws = [torch.zeros_like(w) for w in ws]
        dbs = [w.new_zeros(w.shape[0]) for w in ws]
        for p0 in range(0, n, block):
            p1 = min(n, p0 + block)
            r0, r1 = p0 * k, p1 * k
            o = out[p0:p1]
            # amax's gradient: split evenly among the neighbours that reach the max (ties);
            # the last LeakyReLU's slope read off the max itself (same sign as its input).
            # (The comparison writes floats: bool tensors are several times slower here.)
            hit = torch.eq(hs[-1][r0:r1].view(p1 - p0, k, c), o[:, None, :], out=o.new_empty(p1 - p0, k, c))
            g = grad[p0:p1]
            g = torch.where(o > 0, g, g * slope).div_(hit.sum(dim=1))
            dz = hit.mul_(g[:, None, :]).view(r1 - r0, c)
            dh = None
            for i in range(nl - 1, -1, -1):
                if dh is not None:  # the gradient reaching layer i's output, through its LeakyReLU
                    dz = _leaky_relu_backward(dh, hs[i][r0:r1], slope, True)
                dws[i].addmm_(dz.t(), hs[i - 1][r0:r1] if i > 0 else x[r0:r1])
                dbs[i] += dz.sum(dim=0)
                if i > 0:
                    dh = dz.mm(ws[i])
        grads = []
        for dw, db in zip(dws, dbs):
            grads += [dw, db]
        return (None, None, None, *grads)


def point_mlp_max(features: torch.Tensor, layers, slope: float, block: Optional[int] = None) -> torch.Tensor:
    """``max_k LeakyReLU(... LeakyReLU(features @ W0 + b0) ...)`` of (N, k, F) rows -> (N, C), block
    by block (``layers``: the nn.Linear layers, each followed by a LeakyReLU). Without autograd
    (inference) only one block's activations are held at a time."""
    block = int(block or POINT_BLOCK)
    params = []
    for layer in layers:
        params += [layer.weight, layer.bias]
    if torch.is_grad_enabled() and any(p.requires_grad for p in params):
        return _PointMLPMax.apply(features, float(slope), int(block), *params)
    n, k, f = features.shape
    x = features.reshape(n * k, f)
    wts = [layer.weight.t().contiguous() for layer in layers]
    out = x.new_empty(n, wts[-1].shape[1])
    for p0 in range(0, n, block):
        p1 = min(n, p0 + block)
        h = x[p0 * k : p1 * k]
        for wt, layer in zip(wts, layers):
            h = torch.mm(h, wt).add_(layer.bias)
            F.leaky_relu(h, slope, inplace=True)
        torch.amax(h.view(p1 - p0, k, -1), dim=1, out=out[p0:p1])
    return out


class MLP(nn.Module):
    """Dense layers with LeakyReLU after each one (``last_activation=False``: not the last)."""

    def __init__(self, sizes: List[int], slope: float, last_activation: bool) -> None:
        super().__init__()
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:]))
        self.slope = slope
        self.last_activation = last_activation

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n = len(self.layers)
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < n - 1 or self.last_activation:
                x = F.leaky_relu(x, self.slope, inplace=True)
        return x


class Encoder(nn.Module):
    """Per-neighbour MLP, max over the k neighbours, mean into cubes (empty cubes 0), 3D convs."""

    def __init__(self, config: ModelConfig, reference: bool = False) -> None:
        super().__init__()
        c = config.width
        self.point = MLP([config.in_features] + [c] * config.point_layers, config.negative_slope, True)
        self.conv = nn.ModuleList(nn.Conv3d(c, c, 3, stride=1, padding=1) for _ in range(config.conv_layers))
        self.slope = config.negative_slope
        self.width = c
        self.reference = bool(reference)

    def forward(self, features: torch.Tensor, cube: torch.Tensor, inverse_count: torch.Tensor, r: int,
                batch: int = 1) -> torch.Tensor:
        """(N, k, F) neighbour inputs -> (batch * r^3, C) cube features in C order.

        A batch of B clouds is their concatenated points, with cube indices of cloud b offset
        by b r^3 and ``inverse_count`` (B r^3,) the concatenation of theirs; the convolutions
        run on a (B, C, r, r, r) batch."""
        if self.reference or features.device.type != "cpu":
            return self._forward_reference(features, cube, inverse_count, r, batch)
        x = point_mlp_max(features, self.point.layers, self.slope)  # (N, C)
        pooled = torch.zeros(batch * r**3, self.width, dtype=x.dtype, device=x.device).index_add_(0, cube, x) * inverse_count[:, None]
        g = pooled.view(batch, r, r, r, self.width).permute(0, 4, 1, 2, 3)  # (B, C, r, r, r), channels-last
        for conv in self.conv:
            w = conv.weight.contiguous(memory_format=torch.channels_last_3d)
            g = F.leaky_relu(F.conv3d(g, w, conv.bias, padding=1), self.slope, inplace=True)
        return g.permute(0, 2, 3, 4, 1).reshape(batch * r**3, self.width)

    def _forward_reference(self, features, cube, inverse_count, r: int, batch: int = 1) -> torch.Tensor:
        """The plain autograd form of :meth:`forward` (what the fast form is tested against)."""
        n, k, f = features.shape
        # 2-D rows, so every Linear output is a fresh tensor (in-place activations on the
        # 3-D views a Linear would return cost autograd a copy of each activation).
        x = self.point(features.reshape(n * k, f)).reshape(n, k, self.width).amax(dim=1)  # (N, C)
        pooled = torch.zeros(batch * r**3, self.width, dtype=x.dtype, device=x.device).index_add_(0, cube, x) * inverse_count[:, None]
        if batch == 1:
            g = pooled.t().reshape(1, self.width, r, r, r)
        else:
            g = pooled.view(batch, r**3, self.width).permute(0, 2, 1).reshape(batch, self.width, r, r, r)
        for conv in self.conv:
            g = F.leaky_relu(conv(g), self.slope, inplace=True)
        if batch == 1:
            return g.reshape(self.width, r**3).t()
        return g.reshape(batch, self.width, r**3).permute(0, 2, 1).reshape(batch * r**3, self.width)


class NerveNet(nn.Module):
    """Encoder(s) and the occupancy / orientation / point decoders."""

    def __init__(self, config: ModelConfig, reference: bool = False) -> None:
        super().__init__()
        c, slope, n = config.width, config.negative_slope, config.decoder_layers
        self.config = config
        self.encoders = nn.ModuleList(Encoder(config, reference) for _ in range(config.num_encoders))
        self.occupancy = MLP([c] + [c] * (n - 1) + [1], slope, False)
        self.orientation = MLP([2 * c] + [c] * (n - 1) + [1], slope, False)
        self.point = MLP([c] + [c] * (n - 1) + [3], slope, False)

    def encode(self, features, cube, inverse_count, batch: int = 1) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Cube features (batch * r^3, C) for the occupancy, orientation and point decoders
        (see :meth:`Encoder.forward` for a batch)."""
        r = self.config.resolution
        feats = [enc(features, cube, inverse_count, r, batch) for enc in self.encoders]
        return (feats[0], feats[0], feats[0]) if len(feats) == 1 else tuple(feats)

    def decode_occupancy(self, feat: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """Occupancy logits (n,) of cubes ``idx``."""
        return self.occupancy(feat[idx]).squeeze(-1)

    def decode_orientation(self, feat: torch.Tensor, idx: torch.Tensor, lower: torch.Tensor) -> torch.Tensor:
        """Face logits (n, 3): the decoder sees concat(cube feature, lower neighbour feature) per axis."""
        padded = torch.cat([feat, feat.new_zeros(1, feat.shape[1])])  # row r^3: outside the grid
        own = feat[idx][:, None, :].expand(-1, 3, -1)
        return self.orientation(torch.cat([own, padded[lower]], dim=-1)).squeeze(-1)

    def decode_point(self, feat: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """Raw (unclipped) cube-local edge points (n, 3)."""
        return self.point(feat[idx])

    # -- the shared weight layout (nervecore.network.weight_shapes) ------------------------
    def named_layout(self) -> Dict[str, Tuple[nn.Parameter, str]]:
        """Layout name -> (parameter, kind) with kind 'dense', 'conv' or 'bias'."""
        out: Dict[str, Tuple[nn.Parameter, str]] = {}

        def add(prefix: str, module: nn.Module, kind: str) -> None:
            out[f"{prefix}.weight"] = (module.weight, kind)
            out[f"{prefix}.bias"] = (module.bias, "bias")

        for e, enc in enumerate(self.encoders):
            for i, layer in enumerate(enc.point.layers):
                add(f"encoder{e}.point{i}", layer, "dense")
            for i, conv in enumerate(enc.conv):
                add(f"encoder{e}.conv{i}", conv, "conv")
        for name in ("occupancy", "orientation", "point"):
            for i, layer in enumerate(getattr(self, name).layers):
                add(f"{name}{i}", layer, "dense")
        return out


def to_layout(t: torch.Tensor, kind: str) -> torch.Tensor:
    """A torch parameter-shaped tensor in the shared layout: dense (in, out), conv (3, 3, 3, in, out)."""
    if kind == "dense":
        return t.t()
    if kind == "conv":
        return t.permute(2, 3, 4, 1, 0)
    return t


def from_layout(a: torch.Tensor, kind: str) -> torch.Tensor:
    """Inverse of :func:`to_layout`."""
    if kind == "dense":
        return a.t()
    if kind == "conv":
        return a.permute(4, 3, 0, 1, 2)
    return a
