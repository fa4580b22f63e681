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
from .fitting import drop_curve_edges, extract_curves, flat_curve_flags
from .fitting.cloud_check import CHECK_DEFAULTS, CloudReader, crease_paths, repair_gate
from .option_maps import with_defaults
from .grid import PWL, NerveGrid, to_pwl
from .refine import refine

__all__ = ["Result", "extract", "from_grid"]


@dataclass(frozen=True)
class Result:
    """What the pipeline produced.

    ``grid`` stays in the grid frame (``grid.transform`` maps the input frame into it);
    ``pwl``, ``raw_pwl`` and ``curves`` are in the input's frame. ``raw_pwl`` is the grid's own
    PWL graph, ``pwl`` the refined one less the edges of the curves the cloud check dropped
    (what the curves show). ``timings`` are seconds.
    """

    grid: NerveGrid
    pwl: PWL
    curves: List[Curve]
    raw_pwl: PWL
    timings: Dict[str, float] = field(default_factory=dict)

    def save(self, path: str | os.PathLike, **options) -> Path:
        """Write the curves and the refined PWL, atomically; the extension picks the format
        (.json, .obj, .ply, or .step / .iges / .brep through OpenCascade). ``options`` go to
        :func:`nervecore.io.save_curves` (``spacing``, ``size``, ``samples``, ``binary``, ``units``)."""
        from .io import save_curves

        return save_curves(path, self.curves, pwl=self.pwl, **options)

    def plot(self, path: str | os.PathLike, points=None, title: str = "") -> Path:
        """A picture of the result (.png or .html), with the input ``points`` drawn faintly."""
        from .plot import save_plot

        return save_plot(path, points, self.pwl, self.curves, title)

    def _polylines(self, spacing: Optional[float], max_samples: Optional[int]) -> List[np.ndarray]:
        from .io import MAX_SAMPLES, curves_diagonal, sample_counts

        counts = sample_counts(self.curves, spacing, curves_diagonal(self.curves, self.pwl), max_samples or MAX_SAMPLES)
        return [c.sample(n) for c, n in zip(self.curves, counts)]

    def to_trimesh(self, spacing: Optional[float] = None, max_samples: Optional[int] = None):
        """The curves as a ``trimesh.path.Path3D``: one polyline entity per curve (dense samples
        ``spacing`` x the part's diagonal apart, as :func:`nervecore.io.save_curves`), vertices in
        the input's frame; ``metadata["kinds"]`` lists the curves' kinds. Needs trimesh."""
        try:
            from trimesh.path import Path3D
            from trimesh.path.entities import Line
        except ImportError as exc:
            raise ImportError("Result.to_trimesh needs trimesh: pip install 'nervecore[mesh]'") from exc
        parts = self._polylines(spacing, max_samples)
        entities, start = [], 0
        for c, s in zip(self.curves, parts):
            idx = np.arange(start, start + len(s))
            if c.closed:
                idx[-1] = idx[0]  # a closed curve ends on its first vertex
            entities.append(Line(points=idx))
            start += len(s)
        vertices = np.concatenate(parts) if parts else np.zeros((0, 3))
        return Path3D(entities=entities, vertices=vertices, process=False,
                      metadata={"kinds": [c.kind for c in self.curves]})

    def to_open3d(self, spacing: Optional[float] = None, max_samples: Optional[int] = None):
        """The curves as an ``open3d.geometry.LineSet`` (segments of the dense samples, coloured
        by kind as the plots are). Needs open3d."""
        try:
            import open3d as o3d
        except ImportError as exc:
            raise ImportError("Result.to_open3d needs open3d: pip install open3d") from exc
        from .plot import KIND_COLORS

        parts = self._polylines(spacing, max_samples)
        lines, colors, start = [], [], 0
        for c, s in zip(self.curves, parts):
            k = np.arange(start, start + len(s) - 1)
            lines.append(np.stack([k, k + 1], axis=1))
            hexc = KIND_COLORS.get(c.kind, "#000000").lstrip("#")
            colors.append(np.tile([int(hexc[i:i + 2], 16) / 255.0 for i in (0, 2, 4)], (len(k), 1)))
            start += len(s)
        ls = o3d.geometry.LineSet()
        ls.points = o3d.utility.Vector3dVector(np.concatenate(parts) if parts else np.zeros((0, 3)))
        ls.lines = o3d.utility.Vector2iVector(np.concatenate(lines).astype(np.int32) if lines else np.zeros((0, 2), np.int32))
        ls.colors = o3d.utility.Vector3dVector(np.concatenate(colors) if colors else np.zeros((0, 3)))
        return ls

    def __repr__(self) -> str:
        kinds: Dict[str, int] = {}
        for c in self.curves:
            kinds[c.kind] = kinds.get(c.kind, 0) + 1
        mix = ", ".join(f"{n} {k}" for k, n in sorted(kinds.items()))
        return f"Result({len(self.curves)} curves{f' ({mix})' if mix else ''}, pwl={self.pwl!r}, grid={self.grid!r})"


def _to_input_frame(grid: NerveGrid, pwl: PWL) -> PWL:
    return PWL(grid.transform.to_input(pwl.vertices), pwl.edges)


def from_grid(
    grid: NerveGrid,
    refine_options: Optional[dict] = None,
    curve_options: Optional[dict] = None,
    points=None,
    check_options: Optional[dict] = None,
) -> Result:
    """Decode, refine and fit a grid; outputs are mapped back through ``grid.transform``.

    With the raw cloud ``points`` (N, 3, the frame the grid was predicted from), the fitted
    curves are checked against it (:func:`nervecore.fitting.flat_curve_flags`: a curve on a
    flat surface with no crease near it or along a blend is dropped, and its edges leave the
    refined PWL graph, :func:`nervecore.fitting.drop_curve_edges`; ``check_options`` override
    :data:`nervecore.fitting.CHECK_DEFAULTS`, ``{"enabled": False}`` keeps every curve)."""
    if not isinstance(grid, NerveGrid):
        raise TypeError(f"from_grid expects a NerveGrid, got {type(grid).__name__}")
    norm = grid.transform
    t0 = time.perf_counter()
    raw = to_pwl(grid)
    t1 = time.perf_counter()
    reader, gate, creased = None, None, None
    check = check_options or {}
    if points is not None and with_defaults(CHECK_DEFAULTS, check, "cloud check")["enabled"]:
        reader = CloudReader.from_points(points, norm, grid.resolution, **check)
        gate = repair_gate(reader) if reader.options["gate"] else None
        creased = crease_paths(reader) if reader.options["merge_crease"] < np.inf else None
    t_read = time.perf_counter()
    refined = refine(raw, grid.resolution, gate=gate, creased=creased, **(refine_options or {}))
    t2 = time.perf_counter()
    curves = extract_curves(refined, grid.resolution, **(curve_options or {}))
    t3 = time.perf_counter()
    timings = {"to_pwl": t1 - t0, "refine": t2 - t_read, "extract_curves": t3 - t2}
    if reader is not None:
        drop = flat_curve_flags(curves, points, norm, grid.resolution, reader=reader, **check)
        dropped = [c for c, d in zip(curves, drop) if d]
        curves = [c for c, d in zip(curves, drop) if not d]
        refined = drop_curve_edges(refined, curves, dropped, grid.resolution)
        timings["cloud_check"] = time.perf_counter() - t3 + (t_read - t1)
    if not norm.is_identity:
        curves = [c.transformed(norm.to_input, 1.0 / norm.scale) for c in curves]
    return Result(
        grid=grid,
        pwl=_to_input_frame(grid, refined),
        curves=curves,
        raw_pwl=_to_input_frame(grid, raw),
        timings=timings,
    )


def extract(
    points,
    backend: str = "torch",
    weights: Optional[str | os.PathLike] = None,
    model=None,
    refine_options: Optional[dict] = None,
    curve_options: Optional[dict] = None,
    tta: int | str = "auto",
    check_options: Optional[dict] = None,
    recover: Optional[dict] = None,
) -> Result:
    """Sharp feature curves of a raw point cloud (N, 3) in any frame.

    ``model`` (from :func:`nervecore.load_model`) is reused when given; otherwise the
    ``backend``'s model is loaded from ``weights`` (``None``: the packaged default).
    ``tta`` > 1 averages the network over that many symmetric copies of the cloud
    (``Model.predict(points, tta=K)``; 1 = off); ``"auto"`` (the default) is 1 below 131072
    points and 4 from there up (:func:`nervecore.network.resolve_tta`). The curves are checked
    against the cloud (:func:`from_grid`; ``check_options={"enabled": False}`` skips it).
    ``recover``: options of the network's crease recovery (``Model.predict``;
    ``{"enabled": False}`` gives the plain occupancy threshold).
    """
    from .network import check_points, load_model, resolve_tta
    from .grid import check_scale

    pts = check_points(points)
    k = resolve_tta(tta, len(pts))
    t0 = time.perf_counter()
    if model is None:
        model = load_model(backend, weights)
    check_scale(pts, model.resolution)
    t1 = time.perf_counter()
    grid = model.predict(pts, tta=k, recover=recover)
    t2 = time.perf_counter()
    result = from_grid(grid, refine_options, curve_options, pts, check_options)
    result.timings.update({"load_model": t1 - t0, "predict": t2 - t1})
    return result
