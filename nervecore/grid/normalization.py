"""The similarity transform between a user's input frame and the grid frame [-1, 1]^3.

Networks work in the grid frame; users think in the frame of their scan. A
:class:`Normalization` maps one to the other (``grid = (x - center) * scale``) and
travels with every :class:`~nervecore.grid.NerveGrid`, so outputs can be mapped back.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Normalization", "normalization_for", "check_scale", "MAX_MAGNITUDE"]

#: Coordinates and sizes are kept within 1/MAX_MAGNITUDE .. MAX_MAGNITUDE, where every length,
#: squared distance and grid step of the pipeline is a normal float64.
MAX_MAGNITUDE = 1e150


def _vec3(value) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64).reshape(3)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Normalization:
    """``grid = (x - center) * scale``; the identity by default."""

    center: np.ndarray = field(default_factory=lambda: _vec3((0.0, 0.0, 0.0)))
    scale: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vec3(self.center))
        scale = float(self.scale)
        if not np.isfinite(scale) or scale <= 0.0:
            raise ValueError(f"Normalization scale must be finite and positive, got {self.scale!r}")
        if not np.all(np.isfinite(self.center)):
            raise ValueError(f"Normalization center must be finite, got {self.center!r}")
        object.__setattr__(self, "scale", scale)

    @property
    def is_identity(self) -> bool:
        return self.scale == 1.0 and not np.any(self.center)

    def to_grid(self, x: np.ndarray) -> np.ndarray:
        """Map points (..., 3) from the input frame into the grid frame."""
        return (np.asarray(x, dtype=np.float64) - self.center) * self.scale

    def to_input(self, g: np.ndarray) -> np.ndarray:
        """Map points (..., 3) from the grid frame back into the input frame."""
        return np.asarray(g, dtype=np.float64) / self.scale + self.center

    def to_dict(self) -> dict:
        return {"center": self.center.tolist(), "scale": self.scale}

    @classmethod
    def from_dict(cls, d: dict) -> "Normalization":
        return cls(center=d["center"], scale=d["scale"])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Normalization):
            return NotImplemented
        return self.scale == other.scale and bool(np.array_equal(self.center, other.center))

    def __hash__(self) -> int:
        return hash((self.scale, tuple(self.center.tolist())))


def normalization_for(points: np.ndarray, extent: float = 0.9) -> Normalization:
    """The paper's normalisation: bounding-box centre to the origin, longest side to [-extent, extent].

    A degenerate cloud (all points equal) gets scale 1 so nothing divides by zero.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise ValueError(f"points must be a non-empty (N, 3) array, got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points contain NaN or inf")
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    half = float((hi - lo).max()) / 2.0
    scale = extent / half if half > 0 else 1.0
    return Normalization(center=(lo + hi) / 2.0, scale=scale)


def check_scale(points: np.ndarray, resolution: int = 32, name: str = "points") -> float:
    """The cloud's longest bounding-box side, or a one-line ``ValueError`` when no float64 grid
    can represent the part: all points equal, a size or offset beyond 1e150 (or a size below
    1e-150), or a size so small next to the coordinates that a cube of the ``resolution``^3
    grid spans fewer than a million float steps. Any unit from 1e-6 to 1e6 passes."""
    pts = np.asarray(points, dtype=np.float64)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    with np.errstate(over="ignore", invalid="ignore"):
        side = float((hi - lo).max())
    mag = float(np.abs(np.concatenate([lo, hi])).max())
    if not side > 0:
        raise ValueError(f"{name}: all {len(pts)} points are the same point; no part to find curves on")
    if not (np.isfinite(side) and side <= MAX_MAGNITUDE and mag <= MAX_MAGNITUDE):
        raise ValueError(f"{name}: coordinates up to {mag:.3g} (size {side:.3g}) are beyond what the grid "
                         f"can represent (at most {MAX_MAGNITUDE:g}); rescale the part")
    if side < 1.0 / MAX_MAGNITUDE:
        raise ValueError(f"{name}: the part is {side:.3g} across, below what the grid can represent "
                         f"(at least {1.0 / MAX_MAGNITUDE:g}); rescale it")
    if side / resolution < 1e6 * np.spacing(mag):
        raise ValueError(f"{name}: the part is {side:.3g} across at coordinates up to {mag:.3g}: too small "
                         "for float64 there (move it nearer the origin or rescale it)")
    return side
