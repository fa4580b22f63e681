"""Check fitted curves against the cloud: drop a curve that lies on a flat surface with no
crease anywhere near it, or on a blend whose curvature is spread out rather than creased.

The network's worst spurious curves lie on smooth faces: across flat faces, on the seams of
cylinders, beside small blends, 2 l or more from any true edge. The cloud itself says so: the
surface variation of its points (:mod:`nervecore.network.variation`, ``l0 / (l0 + l1 + l2)``
within l/2) is about 0 there, where a true crease reads 0.0067 at 20 degrees (the label
rule's angle) and 0.13 at 90. A curve is dropped when both

* the variation where it lies (each sample every l/2 takes its nearest cloud point's
  variation; the median along the curve) is below ``flat``, and
* the largest variation of the cloud within ``reach`` l of it (the median along the curve) is
  below ``near``: no crease nearby, so it is not a true curve the network drew a cube off.

A curve is also dropped as a blend (a fillet or another smooth, curved face the network
mistook for an edge) when

* it is at least ``blend_min_length`` l long (a median over six readings or more) and, if a
  circle or an arc, of radius ``blend_min_radius`` l or more (on a tighter bend the ball of
  ``wide_radius`` holds the curve's own turn - a small hole's far side - and the test below
  would read any rim as spread out),
* the variation where it lies is below ``blend_here`` and the largest within ``reach`` l below
  ``blend_near`` (about a 70-degree crease: curved, no strong edge), and
* the variation is spread out: at the cloud point of largest variation within ``reach`` l,
  the variation within l/2 is below ``blend_concentration`` times the one within
  ``wide_radius`` l (the median along the curve). A crease reads the same at both radii
  (about 1: its angle does not depend on the ball), a blend grows with the ball (it turns more
  within a wider one); held-out spurious curves read a median 0.57, true ones 1.1.

The same readings guide the refinement before any curve is fitted: a join whose middle lies on
a flat face with no crease within ``gate_reach`` l, or off the surface, is not made
(:func:`repair_gate`, ``gate``), and two close parallel paths that both read at least
``merge_crease`` where they lie are both kept by the multi-path merge (:func:`crease_paths`:
a counterbore's two rims a cube apart, not a double track of one edge).

Readings from balls of fewer than ``min_points`` points (sparse clouds) count as unknown; a
curve with fewer than half of its readings known is unknown, and an unknown curve is kept. Measured on the held-out synthetic split (``benchmarks/crease_indicators.py``,
README): spurious curves (>= 2 l from the GT) read a median 0.03 within 2 l, true ones 0.13.
"""

from __future__ import annotations

from typing import Dict, List, Optional, Tuple

import numpy as np
from scipy.spatial import cKDTree

from ..curves import Curve
from ..grid import PWL, cube_size
from ..input_policy import DEFAULT_VOXEL, reading_cube, voxel_representatives
from ..metrics import resample
from ..option_maps import with_defaults

__all__ = ["CHECK_DEFAULTS", "EDGE_REACH", "CloudReader", "crease_paths", "crease_readings", "drop_curve_edges",
           "drop_flat_curves", "flat_curve_flags", "flat_or_blend", "repair_gate"]

#: Options of :func:`drop_flat_curves` (lengths in cube edges l). ``near``: what a crease at
#: the label rule's 20 degrees reads at l/2 (0.0067; 25 degrees 0.009, 30 degrees 0.012), so no
#: edge the data calls sharp counts as "no crease". Chosen on the held-out synthetic split
#: (``benchmarks/crease_indicators.py``, README "Checking curves against the cloud"): 0.01 gained
#: more there (param CD -6.1 % at 32768 points against -2.7 %) but reaches the shallow true
#: creases of a dev part at 8192 points. ``flat``: 0.016, a quarter of what true curves read
#: where they lie (median 0.065); 0.008 drops the same curves. The ``blend_*`` rule, chosen on
#: the same split (README): its thresholds sit on a plateau (``blend_here`` 0.025-0.04,
#: ``blend_near`` 0.05-0.06, ``blend_concentration`` 0.8-0.9 and ``blend_min_length`` 2-4 l
#: move param CD at 32768 points by under 3 %); the length guard keeps short chords of
#: shallow creases, whose few readings look like a blend's. ``blend_near`` 0.08 since 2026-12-24's
#: third session (was 0.05), re-chosen with the cloud in the refinement: 32768 points 0.00508 ->
#: 0.00494, HD 0.1426 -> 0.1394, F1 0.663 -> 0.664, 16384 points 0.00645 -> 0.00643, other rows
#: unchanged; 0.07 / 0.10 / 0.13 gave 0.00499 / 0.00494 / 0.00493 (per part: 15 gain -0.062,
#: 5 lose +0.016, a shallow true arc of a turned part among them). ``gate_*`` (:func:`repair_gate`), on
#: the same split, whole pipeline (README "Checking joins against the cloud"): parametric CD
#: 0.00514 -> 0.00513 at 32768 points, 0.00654 -> 0.00649 at 16384, HD lower on every row; of
#: the candidate joins with a middle, those >= 1.5 l from the GT read a median 0.024 within l,
#: those on it 0.11. ``gate_near`` 0.02 refused twice the bad joins but more good ones and lost
#: at 32768 points (0.00515). ``merge_crease`` 0.05 (a 60-degree crease reads about that), with
#: :data:`nervecore.refine.prune.TWIN_SEPARATION`: 0.00510 -> 0.00508 at 32768 points, median
#: 0.00067 -> 0.00065, HD and F1 no worse on any row; 0.03 gave 0.00510.
CHECK_DEFAULTS: Dict[str, float] = {
    "enabled": True,
    "flat": 0.016,
    "near": 0.0067,
    "reach": 2.0,
    "radius": 0.5,
    "min_points": 6,
    "voxel": DEFAULT_VOXEL,
    "blend_here": 0.03,
    "blend_near": 0.08,
    "blend_concentration": 0.8,
    "blend_min_length": 3.0,
    "blend_min_radius": 2.0,
    "wide_radius": 1.0,
    "gate": True,
    "gate_margin": 1.0,
    "gate_reach": 1.0,
    "gate_near": 0.0067,
    "merge_crease": 0.05,
    "gate_off": 1.0,
}


def _options(options: dict) -> dict:
    return with_defaults(CHECK_DEFAULTS, options, "cloud check")


class CloudReader:
    """A grid-frame cloud (N, 3, already thinned) made ready for readings: its KD-tree and each
    point's variation within ``radius`` l (NaN for balls under ``min_points``), built once and
    shared by the curve check and the repair gate of one shape."""

    def __init__(self, cloud: np.ndarray, resolution: int, **options):
        from ..network.variation import cloud_variation

        self.options = _options(options)
        self.l = reading_cube(resolution)
        self.cloud = np.asarray(cloud, dtype=np.float64).reshape(-1, 3)
        self.tree = cKDTree(self.cloud) if len(self.cloud) else None
        if len(self.cloud):
            v, counts = cloud_variation(self.cloud, [self.options["radius"] * self.l], return_counts=True)
            self.v = np.where(counts[:, 0] >= self.options["min_points"], v[:, 0].astype(np.float64), np.nan)
        else:
            self.v = np.zeros(0)
        self._wide: Dict[int, float] = {}  # cloud point -> variation within wide_radius l

    @classmethod
    def from_points(cls, points: np.ndarray, transform, resolution: int, **options) -> "CloudReader":
        """The reader of raw input-frame ``points`` (N, 3): mapped by ``transform`` into the
        grid, outside points dropped, thinned by the input policy (``voxel`` l of the 32^3 cube)."""
        o = _options(options)
        g = transform.to_grid(np.asarray(points, dtype=np.float64))
        g = g[np.abs(g).max(axis=1) <= 1.0]
        if o["voxel"] > 0 and len(g):
            g = g[voxel_representatives(g, o["voxel"] * reading_cube(resolution))]
        return cls(g, resolution, **options)

    def readings(self, samples: List[np.ndarray], flat: Optional[float] = None, reach: Optional[float] = None,
                 concentration: bool = True) -> np.ndarray:
        """(len(samples), 3) float64 per polyline of samples (k, 3): the median variation where
        it lies; where that is below ``flat`` (default: the larger of the options' ``flat`` and
        ``blend_here``) the median largest variation within ``reach`` l (default ``reach``);
        and, with ``concentration``, for those below ``blend_near`` the median concentration.
        NaN where unknown or not needed (empty samples: unknown)."""
        from ..network.variation import surface_variation

        o = self.options
        flat = max(o["flat"], o["blend_here"]) if flat is None else flat
        reach = o["reach"] if reach is None else reach
        out = np.full((len(samples), 3), np.nan)
        if self.tree is None:
            return out
        v, tree, cloud = self.v, self.tree, self.cloud
        for i, s in enumerate(samples):
            if len(s) == 0:
                continue
            out[i, 0] = _median_if_known(v[tree.query(s)[1]])
            if not out[i, 0] < flat:
                continue  # only a flat or blend-like curve needs the second reading
            best = np.array([j[int(np.nanargmax(v[j]))] if len(j) and np.isfinite(v[j]).any() else -1
                             for j in map(np.asarray, tree.query_ball_point(s, reach * self.l))], dtype=np.int64)
            near = np.where(best >= 0, v[np.maximum(best, 0)], np.nan)
            out[i, 1] = _median_if_known(near)
            if not concentration or not out[i, 1] < o["blend_near"]:
                continue
            todo = sorted(set(best[best >= 0].tolist()) - set(self._wide))
            if todo:
                w, n = surface_variation(cloud, o["wide_radius"] * self.l, at=cloud[todo], tree=tree)
                self._wide.update(zip(todo, np.where(n >= o["min_points"], w, np.nan).tolist()))
            w = np.array([self._wide[j] if j >= 0 else np.nan for j in best.tolist()])
            with np.errstate(divide="ignore", invalid="ignore"):
                out[i, 2] = _median_if_known(np.where(w > 0, near / w, np.nan))
        return out

    def curve_samples(self, curves: List[Curve]) -> List[np.ndarray]:
        """Each grid-frame curve's reading points, every l/2 along it."""
        return [resample(c.sample_spacing(0.25 * self.l), 0.5 * self.l) for c in curves]


def crease_readings(curves: List[Curve], cloud: np.ndarray, resolution: int, **options) -> np.ndarray:
    """(len(curves), 3) float64: per grid-frame curve, the median variation where it lies; for
    curves flatter than ``flat`` or ``blend_here`` (pass ``flat=inf`` for all) the median of
    the largest variation within ``reach`` l; and for those also below ``blend_near`` the median
    concentration (at that largest reading's point, the variation within ``radius`` l over the
    one within ``wide_radius`` l). NaN where unknown or not needed; on the grid-frame ``cloud``
    (N, 3) thinned by the input policy (:meth:`CloudReader.readings`)."""
    if not curves:
        _options(options)  # unknown options fail even without curves
        return np.full((0, 3), np.nan)
    reader = CloudReader(cloud, resolution, **options)
    return reader.readings(reader.curve_samples(curves))


def repair_gate(reader: CloudReader):
    """A :data:`nervecore.refine.gaps.Gate` from the cloud: a join is refused when its middle -
    the samples every l/2 more than ``gate_margin`` l from both of its ends, where it crosses
    what the graph does not cover - lies on a flat face: it reads below ``flat`` there and
    below ``near`` within ``gate_reach`` l (the check's flat rule, nearer), or lies off the
    surface (the median sample more than ``gate_off`` l from any cloud point: a join through
    the air). Joins without such a middle, or whose readings are unknown, are allowed."""
    o = reader.options
    l = reader.l

    def gate(paths) -> np.ndarray:
        middles = []
        for p in paths:
            s = resample(np.asarray(p, dtype=np.float64), 0.5 * l)
            seg = np.linalg.norm(np.diff(s, axis=0), axis=1)
            t = np.concatenate([[0.0], np.cumsum(seg)])
            middles.append(s[(t > o["gate_margin"] * l) & (t < t[-1] - o["gate_margin"] * l)])
        ok = np.ones(len(paths), dtype=bool)
        if reader.tree is None:
            return ok
        r = reader.readings(middles, flat=o["flat"], reach=o["gate_reach"], concentration=False)
        flat = (r[:, 0] < o["flat"]) & (r[:, 1] < o["gate_near"])
        off = np.array([len(m) > 0 and float(np.median(reader.tree.query(m)[0])) > o["gate_off"] * l
                        for m in middles], dtype=bool)
        return ok & ~flat & ~off

    return gate


def crease_paths(reader: CloudReader):
    """A :data:`nervecore.refine.prune.Creased` from the cloud: a path lies on a crease when
    the median variation where it lies (samples every l/2) reaches ``merge_crease`` (inf:
    never, the paper's merge)."""
    o, l = reader.options, reader.l

    def creased(paths) -> np.ndarray:
        if not len(paths):
            return np.zeros(0, dtype=bool)
        samples = [resample(np.asarray(p, dtype=np.float64), 0.5 * l) for p in paths]
        return reader.readings(samples, flat=-np.inf, concentration=False)[:, 0] >= o["merge_crease"]

    return creased


def _median_if_known(values: np.ndarray) -> float:
    """The median of the known (finite) readings along a curve, NaN unless at least half of its
    samples are known: in a sparse cloud the few full balls are not the curve's surface."""
    known = np.isfinite(values)
    return float(np.median(values[known])) if known.sum() * 2 >= len(values) and known.any() else np.nan


def flat_curve_flags(curves: List[Curve], points: np.ndarray, transform, resolution: int,
                     reader: Optional[CloudReader] = None, **options) -> np.ndarray:
    """(len(curves),) bool: which grid-frame ``curves`` the check drops, read against the raw
    cloud ``points`` (N, 3, the input frame; ``transform`` its grid normalisation) as the
    module docstring says (``reader``: the cloud already prepared,
    :meth:`CloudReader.from_points`). ``enabled=False`` drops none."""
    o = _options(options)
    if not o["enabled"] or not curves:
        return np.zeros(len(curves), dtype=bool)
    if reader is None:
        reader = CloudReader.from_points(points, transform, resolution, **options)
    readings = reader.readings(reader.curve_samples(curves))
    per_l = 1.0 / reading_cube(resolution)
    lengths = np.array([c.length for c in curves]) * per_l
    radii = np.array([c.params["radius"] if c.kind in ("circle", "arc") else np.inf for c in curves]) * per_l
    return flat_or_blend(readings, lengths, o, radii=radii)


def drop_flat_curves(curves: List[Curve], points: np.ndarray, transform, resolution: int,
                     reader: Optional[CloudReader] = None, **options) -> Tuple[List[Curve], int]:
    """(kept curves, number dropped): :func:`flat_curve_flags` applied."""
    drop = flat_curve_flags(curves, points, transform, resolution, reader=reader, **options)
    return [c for c, d in zip(curves, drop) if not d], int(drop.sum())


#: How far (cube edges l) an edge's midpoint may lie from a dropped curve for
#: :func:`drop_curve_edges` to count it as that curve's: a curve is fitted to its path's
#: vertices within the fit tolerances (well under l), so 1 l holds every edge of the path.
EDGE_REACH = 1.0


def drop_curve_edges(pwl: PWL, kept: List[Curve], dropped: List[Curve], resolution: int,
                     reach: float = EDGE_REACH) -> PWL:
    """The graph ``pwl`` less the edges of the ``dropped`` curves (all in one frame, the grid's):
    an edge goes when its midpoint lies within ``reach`` l of a dropped curve and nearer to it
    than to every ``kept`` curve; vertices left without edges go with them (vertices that had
    none stay). So the PWL graph an output holds shows what its curves show, not the spurious
    pieces the cloud check removed from them."""
    if not dropped or pwl.num_edges == 0:
        return pwl
    l = cube_size(resolution)
    v, e = pwl.vertices, pwl.edges
    mid = 0.5 * (v[e[:, 0]] + v[e[:, 1]])

    def distance(curves: List[Curve]) -> np.ndarray:
        if not curves:
            return np.full(len(mid), np.inf)
        samples = np.concatenate([c.sample_spacing(0.25 * l) for c in curves])
        return cKDTree(samples).query(mid)[0]

    d_drop = distance(dropped)
    gone = (d_drop <= reach * l) & (d_drop < distance(kept))
    if not gone.any():
        return pwl
    had = np.zeros(pwl.num_vertices, dtype=bool)
    had[e.ravel()] = True
    keep_e = e[~gone]
    has = np.zeros(pwl.num_vertices, dtype=bool)
    has[keep_e.ravel()] = True
    keep_v = has | ~had
    new_id = np.cumsum(keep_v) - 1
    return PWL(v[keep_v], new_id[keep_e])


def flat_or_blend(readings: np.ndarray, lengths: np.ndarray, options: Optional[dict] = None,
                  radii: Optional[np.ndarray] = None) -> np.ndarray:
    """(n,) bool: which curves the check drops, from their :func:`crease_readings` (n, 3),
    lengths (n,) and radii (n,; circles and arcs, inf for other kinds, the default) in cube
    edges l; unknown (NaN) readings never drop."""
    o = _options(options or {})
    here, near, concentration = readings[:, 0], readings[:, 1], readings[:, 2]
    radii = np.full(len(readings), np.inf) if radii is None else np.asarray(radii, dtype=np.float64)
    flat = (here < o["flat"]) & (near < o["near"])  # NaN compares False: kept
    blend = ((lengths >= o["blend_min_length"]) & (radii >= o["blend_min_radius"]) & (here < o["blend_here"])
             & (near < o["blend_near"]) & (concentration < o["blend_concentration"]))
    return flat | blend
