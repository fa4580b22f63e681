"""The whole pipeline in one call: points -> NerVE grid -> PWL -> refined PWL -> curves.

``extract(points, backend="torch")`` runs a network backend on a raw point cloud and returns
everything in the input's frame; ``from_grid(grid)`` runs the backend-free second half on any
grid (a prediction, or a ground-truth grid for checks).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np

from .curves import Curve
from .curve_extraction import extract_curves
from .grid import NerveGrid
from .pwl import PWL, to_pwl
from .refine import refine

__all__ = ["Result", "extract", "from_grid"]


@dataclass(frozen=True)
class Result:
    """What the pipeline produced.

    ``grid`` stays in the grid frame (``grid.transform`` maps the input frame into it);
    ``pwl``, ``raw_pwl`` and ``curves`` are in the input's frame. ``timings`` are seconds.
    """

    grid: NerveGrid
    pwl: PWL
    curves: List[Curve]
    raw_pwl: PWL
    timings: Dict[str, float] = field(default_factory=dict)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the curves and the refined PWL (.json, .obj or .ply by extension), atomically."""
        from .io import save_curves

        return save_curves(path, self.curves, pwl=self.pwl)

    def plot(self, path: str | os.PathLike, points=None, title: str = "") -> Path:
        """A picture of the result (.png or .html), with the input ``points`` drawn faintly."""
        from .plot import save_plot

        return save_plot(path, points, self.pwl, self.curves, title)


def _to_input_frame(grid: NerveGrid, pwl: PWL) -> PWL:
    return PWL(grid.transform.to_input(pwl.vertices), pwl.edges)


def from_grid(
    grid: NerveGrid,
    refine_options: Optional[dict] = None,
    curve_options: Optional[dict] = None,
) -> Result:
    """Decode, refine and fit a grid; outputs are mapped back through ``grid.transform``."""
    if not isinstance(grid, NerveGrid):
        raise TypeError(f"from_grid expects a NerveGrid, got {type(grid).__name__}")
    t0 = time.perf_counter()
    raw = to_pwl(grid)
    t1 = time.perf_counter()
    refined = refine(raw, grid.resolution, **(refine_options or {}))
    t2 = time.perf_counter()
    curves = extract_curves(refined, grid.resolution, **(curve_options or {}))
    t3 = time.perf_counter()
    norm = grid.transform
    if not norm.is_identity:
        curves = [c.transformed(norm.to_input, 1.0 / norm.scale) for c in curves]
    return Result(
        grid=grid,
        pwl=_to_input_frame(grid, refined),
        curves=curves,
        raw_pwl=_to_input_frame(grid, raw),
        timings={"to_pwl": t1 - t0, "refine": t2 - t1, "extract_curves": t3 - t2},
    )


def extract(
    points,
    backend: str = "torch",
    weights: Optional[str | os.PathLike] = None,
    model=None,
    refine_options: Optional[dict] = None,
    curve_options: Optional[dict] = None,
    tta: int = 1,
) -> Result:
    """Sharp feature curves of a raw point cloud (N, 3) in any frame.

    ``model`` (from :func:`nervecore.load_model`) is reused when given; otherwise the
    ``backend``'s model is loaded from ``weights`` (``None``: the packaged default).
    ``tta`` > 1 averages the network over that many symmetric copies of the cloud
    (``Model.predict(points, tta=K)``; 1 = off).
    """
    from .model import check_points, check_tta, load_model

    pts = check_points(points)
    k = check_tta(tta)
    t0 = time.perf_counter()
    if model is None:
        model = load_model(backend, weights)
    t1 = time.perf_counter()
    grid = model.predict(pts) if k == 1 else model.predict(pts, tta=k)
    t2 = time.perf_counter()
    result = from_grid(grid, refine_options, curve_options)
    result.timings.update({"load_model": t1 - t0, "predict": t2 - t1})
    return result
