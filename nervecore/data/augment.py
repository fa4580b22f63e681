"""Seeded, composable augmentations of a :class:`Shape` (the paper's stress tests).

* :class:`Noise`: Gaussian noise on the points, sigma in units of the cube edge l = 2 / r
  (the paper uses l/4 and l/2);
* :class:`Resample`: keep N points (the paper: 16384, 8192, 4096);
* :class:`Rotate`: a uniformly random rotation, then points and curves re-normalised together;
* :class:`Normalize`: only the re-normalisation (for files whose curves leave the grid);
* :class:`AxisSymmetry`: one of the 48 signed axis permutations, exact symmetries of the NerVE
  grid (:mod:`nervecore.symmetry`), so the GT grid of the result is the moved GT grid.

Each step is a small frozen object called as ``step(shape, rng)``; :class:`Compose` chains
them and :func:`augment` runs a chain from a seed, so the same seed gives the same sample.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from ..grid import cube_size
from ..grid import Normalization
from .shape import Shape, normalize_together

__all__ = ["Noise", "Resample", "Rotate", "Normalize", "AxisSymmetry", "ScanVariation", "Compose", "augment",
           "random_rotation"]


@dataclass(frozen=True)
class Noise:
    """Add N(0, (sigma * l)^2) to every point coordinate, l = 2 / resolution (one cube edge)."""

    sigma: float = 0.25
    resolution: int = 32

    def __post_init__(self) -> None:
        if not self.sigma >= 0:
            raise ValueError(f"noise sigma must be >= 0 cube edges, got {self.sigma}")
        cube_size(self.resolution)  # validates the resolution

    def __call__(self, shape: Shape, rng: np.random.Generator) -> Shape:
        if self.sigma == 0:
            return shape
        std = self.sigma * cube_size(self.resolution)
        noisy = shape.points + rng.normal(0.0, std, size=shape.points.shape)
        meta = {**shape.meta, "noise_sigma_cubes": self.sigma, "noise_resolution": self.resolution}
        return shape.replace(points=noisy.astype(np.float32), meta=meta)


@dataclass(frozen=True)
class Resample:
    """Keep ``n`` of the points, drawn without replacement (with replacement if there are fewer)."""

    n: int = 8192

    def __post_init__(self) -> None:
        if int(self.n) < 1:
            raise ValueError(f"resample needs a positive number of points, got {self.n}")

    def __call__(self, shape: Shape, rng: np.random.Generator) -> Shape:
        total = shape.num_points
        if total == 0:
            raise ValueError(f"shape {shape.name!r} has no points to resample")
        idx = rng.choice(total, size=int(self.n), replace=int(self.n) > total)
        normals = None if shape.normals is None else shape.normals[idx]
        return shape.replace(points=shape.points[idx], normals=normals)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A rotation matrix drawn uniformly from SO(3) (QR of a Gaussian matrix, signs fixed)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


@dataclass(frozen=True)
class Rotate:
    """Rotate points, normals and curves by a random rotation, then re-normalise them together
    (bounding-box centre at the origin, largest |coordinate| ``extent``), so curves stay in the grid.

    ``transform`` and ``rotation`` are updated so ``shape_to_source`` still maps back.
    """

    extent: float = 0.95

    def __call__(self, shape: Shape, rng: np.random.Generator) -> Shape:
        rot = random_rotation(rng)
        pts = shape.points.astype(np.float64) @ rot.T
        curves = [c @ rot.T for c in shape.curves]
        norm = normalize_together(pts, curves, self.extent)
        # old: x = (R0 s - c) k; rotated then normalised: ((rot R0 s - rot c) k - c2) k2
        #    = (R' s - (rot c + c2 / k)) (k k2)
        old = shape.transform
        center = rot @ old.center + norm.center / old.scale
        transform = Normalization(center=center, scale=old.scale * norm.scale)
        r0 = np.eye(3) if shape.rotation is None else shape.rotation
        normals = None if shape.normals is None else (shape.normals.astype(np.float64) @ rot.T).astype(np.float32)
        return shape.replace(
            points=norm.to_grid(pts).astype(np.float32),
            curves=[norm.to_grid(c) for c in curves],
            normals=normals,
            transform=transform,
            rotation=rot @ r0,
        )


@dataclass(frozen=True)
class AxisSymmetry:
    """Map points, normals and curves by a signed axis permutation drawn uniformly from the 48
    (``index`` fixes one: 0 is the identity, see :func:`nervecore.symmetry.signed_permutations`).

    Shapes are bounding-box centred, so the result needs no re-normalisation and its GT grid is
    exactly the moved grid of the original; ``transform`` and ``rotation`` are updated so
    ``shape_to_source`` still maps back.
    """

    index: Optional[int] = None

    def __post_init__(self) -> None:
        if self.index is not None and not 0 <= int(self.index) < 48:
            raise ValueError(f"axis symmetry index must be in 0..47, got {self.index}")

    def __call__(self, shape: Shape, rng: np.random.Generator) -> Shape:
        from ..symmetry import signed_permutations

        i = int(rng.integers(0, 48)) if self.index is None else int(self.index)
        m = signed_permutations()[i]
        if i == 0:
            return shape
        pts = (shape.points.astype(np.float64) @ m.T).astype(np.float32)
        normals = None if shape.normals is None else (shape.normals.astype(np.float64) @ m.T).astype(np.float32)
        old = shape.transform
        transform = Normalization(center=m @ old.center, scale=old.scale)
        r0 = np.eye(3) if shape.rotation is None else shape.rotation
        return shape.replace(points=pts, normals=normals, curves=[np.asarray(c, np.float64) @ m.T for c in shape.curves],
                             transform=transform, rotation=m @ r0)


@dataclass(frozen=True)
class Normalize:
    """Re-normalise points and curves together (bounding-box centre at the origin, largest
    |coordinate| ``extent``), e.g. for files whose curves reach past the grid [-1, 1]^3.
    ``transform`` is updated so ``shape_to_source`` still maps back. Draws nothing from ``rng``."""

    extent: float = 0.95

    def __call__(self, shape: Shape, rng: Optional[np.random.Generator] = None) -> Shape:
        pts = shape.points.astype(np.float64)
        norm = normalize_together(pts, shape.curves, self.extent)
        old = shape.transform
        transform = Normalization(center=old.center + norm.center / old.scale, scale=old.scale * norm.scale)
        return shape.replace(points=norm.to_grid(pts).astype(np.float32),
                             curves=[norm.to_grid(c) for c in shape.curves], transform=transform)


@dataclass(frozen=True)
class ScanVariation:
    """Training-time variation of scans: keep a random number of points, log-uniform in
    [``min_points``, ``max_points``], then add Gaussian noise with sigma uniform in
    [0, ``max_noise``] cube edges (``noise_probability`` of the time), so one network sees the
    densities and noise levels of the paper's stress tests (4096-32768 points, l/4, l/2)."""

    min_points: int = 4096
    max_points: int = 32768
    max_noise: float = 0.5
    noise_probability: float = 0.5
    resolution: int = 32

    def __post_init__(self) -> None:
        if not 1 <= int(self.min_points) <= int(self.max_points):
            raise ValueError(f"need 1 <= min_points <= max_points, got {self.min_points}, {self.max_points}")
        if not (self.max_noise >= 0 and 0 <= self.noise_probability <= 1):
            raise ValueError("max_noise must be >= 0 and noise_probability in [0, 1]")

    def __call__(self, shape: Shape, rng: np.random.Generator) -> Shape:
        lo, hi = np.log(int(self.min_points)), np.log(int(self.max_points))
        n = min(int(round(np.exp(rng.uniform(lo, hi)))), shape.num_points)
        if n < shape.num_points:
            shape = Resample(n)(shape, rng)
        if self.max_noise > 0 and rng.random() < self.noise_probability:
            shape = Noise(float(rng.uniform(0.0, self.max_noise)), self.resolution)(shape, rng)
        return shape


@dataclass(frozen=True)
class Compose:
    """Apply steps in order with one generator."""

    steps: Sequence = ()

    def __call__(self, shape: Shape, rng: np.random.Generator) -> Shape:
        for step in self.steps:
            shape = step(shape, rng)
        return shape


def augment(shape: Shape, steps, seed: Optional[int | Sequence[int]] = 0) -> Shape:
    """Run a step (or a list of steps) on ``shape`` with ``numpy.random.default_rng(seed)``."""
    chain = steps if callable(steps) else Compose(tuple(steps))
    return chain(shape, np.random.default_rng(seed))
