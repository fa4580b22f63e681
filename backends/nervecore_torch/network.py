"""NerVE layers in torch (paper Sec. 3.2, supplement A.1): point MLP + max over neighbours,
mean pooling into cubes, 3x3x3 convolutions, and three MLP decoders."""

from __future__ import annotations

from typing import Dict, List, Tuple

import torch
import torch.nn.functional as F
from torch import nn

from nervecore.model import ModelConfig

__all__ = ["NerveNet", "Encoder", "MLP"]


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

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        c = config.width
        self.point = MLP([config.in_features] + [c] * config.point_layers, config.negative_slope, True)
        self.conv = nn.ModuleList(nn.Conv3d(c, c, 3, stride=1, padding=1) for _ in range(config.conv_layers))
        self.slope = config.negative_slope
        self.width = c

    def forward(self, features: torch.Tensor, cube: torch.Tensor, inverse_count: torch.Tensor, r: int) -> torch.Tensor:
        """(N, k, F) neighbour inputs -> (r^3, C) cube features in C order."""
        n, k, f = features.shape
        # 2-D rows, so every Linear output is a fresh tensor (in-place activations on the
        # 3-D views a Linear would return cost autograd a copy of each activation).
        x = self.point(features.reshape(n * k, f)).reshape(n, k, self.width).amax(dim=1)  # (N, C)
        pooled = torch.zeros(r**3, self.width, dtype=x.dtype, device=x.device).index_add_(0, cube, x) * inverse_count[:, None]
        g = pooled.t().reshape(1, self.width, r, r, r)
        for conv in self.conv:
            g = F.leaky_relu(conv(g), self.slope, inplace=True)
        return g.reshape(self.width, r**3).t()


class NerveNet(nn.Module):
    """Encoder(s) and the occupancy / orientation / point decoders."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        c, slope, n = config.width, config.negative_slope, config.decoder_layers
        self.config = config
        self.encoders = nn.ModuleList(Encoder(config) for _ in range(config.num_encoders))
        self.occupancy = MLP([c] + [c] * (n - 1) + [1], slope, False)
        self.orientation = MLP([2 * c] + [c] * (n - 1) + [1], slope, False)
        self.point = MLP([c] + [c] * (n - 1) + [3], slope, False)

    def encode(self, features, cube, inverse_count) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Cube features (r^3, C) for the occupancy, orientation and point decoders."""
        r = self.config.resolution
        feats = [enc(features, cube, inverse_count, r) for enc in self.encoders]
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

    # -- the shared weight layout (nervecore.model.weight_shapes) ------------------------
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
