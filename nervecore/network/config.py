"""``ModelConfig``: the network's architecture and training hyper-parameters, validated."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..input_policy import DEFAULT_VOXEL

__all__ = ["ModelConfig", "CONFIG_LIMITS", "CREASE_RADII", "CREASE_SCALE"]

#: Radii, in cube edges, of the surface variation channels (``ModelConfig.crease_features``).
CREASE_RADII = (0.5, 1.0)
#: The channels are the variation (0 on a plane, at most 1/3) times this, about the size of the
#: coordinate channels (creases read about 1.3, small blends 0.2, noise of l/2 up to 6.7), so
#: Adam's steps move their weights' effect as fast as the others'.
CREASE_SCALE = 20.0

#: Upper bounds of the integer options of :class:`ModelConfig` (memory grows as resolution^3 x width).
CONFIG_LIMITS = {"resolution": 256, "width": 1024, "k": 64, "point_layers": 32, "conv_layers": 32,
                 "decoder_layers": 32}
#: A weights file may declare at most this many bytes of arrays (checked before decompressing).


@dataclass(frozen=True)
class ModelConfig:
    """Architecture and training hyper-parameters; ``width=128`` is the paper's configuration.

    ``input_features``: ``"both"`` feeds each neighbour as (neighbour - point) * r and
    (neighbour - centre of the point's cube) * r (6 channels; the authors' point network uses
    the second form, and without it a shared encoder cannot place the edge point inside its
    cube); ``"point"`` feeds only (neighbour - point) * r (3 channels, the paper's text).
    ``separate_encoders`` gives each decoder its own encoder, as the authors' three networks.
    ``input_voxel``: the input policy (:mod:`nervecore.input_policy`): every cloud, in training
    and use, is thinned to one point per voxel of ``input_voxel`` cube edges (0 = off).
    ``crease_features``: two more channels per neighbour, the neighbour's surface variation
    within l/2 and within l in the thinned cloud (:mod:`nervecore.network.variation`, times
    :data:`CREASE_SCALE`): the classical crease indicator, which tells small-radius blends from creases.
    """

    resolution: int = 32
    width: int = 32
    k: int = 8
    point_layers: int = 4
    conv_layers: int = 3
    decoder_layers: int = 5
    negative_slope: float = 0.01
    input_features: str = "both"
    separate_encoders: bool = False
    learning_rate: float = 5e-4
    threshold: float = 0.5
    extent: float = 0.9
    input_voxel: float = DEFAULT_VOXEL
    crease_features: bool = False

    def __post_init__(self) -> None:
        for name in ("resolution", "width", "k", "point_layers", "conv_layers", "decoder_layers"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"model config: {name} must be a positive int, got {v!r}")
            if v > CONFIG_LIMITS[name]:
                raise ValueError(f"model config: {name} {v} is over the supported {CONFIG_LIMITS[name]}")
            object.__setattr__(self, name, int(v))
        if self.decoder_layers < 1:
            raise ValueError("model config: decoder_layers must be >= 1")
        if self.input_features not in ("both", "point"):
            raise ValueError(f"model config: input_features must be 'both' or 'point', got {self.input_features!r}")
        for name, lo, hi in (("threshold", 0.0, 1.0), ("extent", 0.0, 1.0)):
            v = float(getattr(self, name))
            if not lo < v <= hi:
                raise ValueError(f"model config: {name} must lie in ({lo}, {hi}], got {v!r}")
            object.__setattr__(self, name, v)
        v = float(self.input_voxel)
        if not (math.isfinite(v) and 0.0 <= v <= 1.0):
            raise ValueError(f"model config: input_voxel must lie in [0, 1] cube edges, got {self.input_voxel!r}")
        object.__setattr__(self, "input_voxel", v)
        for name in ("negative_slope", "learning_rate"):
            v = float(getattr(self, name))
            if not math.isfinite(v) or v < 0 or (name == "learning_rate" and v == 0):
                raise ValueError(f"model config: {name} must be finite and {'positive' if name == 'learning_rate' else '>= 0'}, got {v!r}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "separate_encoders", bool(self.separate_encoders))
        if self.crease_features not in (True, False):  # bools, numpy bools, 0 and 1
            raise ValueError(f"model config: crease_features must be true or false, got {self.crease_features!r}")
        object.__setattr__(self, "crease_features", bool(self.crease_features))

    @property
    def in_features(self) -> int:
        return (6 if self.input_features == "both" else 3) + (len(CREASE_RADII) if self.crease_features else 0)

    @property
    def num_encoders(self) -> int:
        return 3 if self.separate_encoders else 1

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"model config: unknown option(s) {', '.join(unknown)}; known: {', '.join(sorted(names))}")
        return cls(**d)

