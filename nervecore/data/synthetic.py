"""Random CAD parts on a real B-Rep kernel (OpenCascade), the default training source.

``synthetic_shape(seed)`` draws one part resembling the ABC dataset's mechanical parts:
plates with holes, pockets, slots and bosses; L/U brackets with bends; stepped blocks with
chamfers; revolved profiles (shafts, flanges, bushes) with bolt circles; boolean unions and
cuts of boxes, cylinders and cones; extruded sketches with arcs and B-spline sides; fillets
and chamfers throughout. Ground truth and sampling come from :mod:`nervecore.data.brep`.

Everything is drawn from ``numpy.random.default_rng([seed, variation])``; a modelling
operation that fails (a boolean or fillet OpenCascade refuses, an invalid or split solid)
moves on to the next variation, so a seed always gives a part and always the same one.
Dimensions are in arbitrary model units (a part is about 100 long); the result is normalised.
"""

from __future__ import annotations

import math
import time
from typing import Callable, List, Optional, Sequence, Tuple

import numpy as np

from .brep import BRepOptions, require_ocp, shape_from_brep
from .shape import Shape

__all__ = ["synthetic_shape", "synthetic_solid", "FAMILIES"]

#: Part families and how often each is drawn. The first six are prismatic (ABC is mostly
#: prismatic); the last five add what real parts have and the first six lack: sheet metal
#: with tangent bends, turned parts with grooves and blended steps, free-form lofts whose sharp
#: edges are B-splines, heavily filleted parts (tangent transitions that must not be labelled)
#: with pins, and plates with patterns of small holes (0.5-2 cube edges at 32^3).
FAMILIES = {
    "plate": 0.16,
    "bracket": 0.08,
    "block": 0.08,
    "revolved": 0.06,
    "primitives": 0.06,
    "sketch": 0.08,
    "sheet": 0.14,
    "turned": 0.10,
    "freeform": 0.08,
    "blended": 0.08,
    "perforated": 0.08,
}

MAX_VARIATIONS = 12


class _Failed(Exception):
    """A modelling step OpenCascade could not do; the caller tries the next variation."""


def synthetic_shape(seed: int, n_points: int = 32768, options: Optional[BRepOptions] = None,
                    family: Optional[str] = None) -> Shape:
    """One random part: points (n_points, 3) float32, sharp curves, kinds, normals, transform.

    Deterministic per ``seed`` (and ``family``, which forces one of :data:`FAMILIES` instead of
    drawing it). ``options`` overrides the ground-truth settings (sharp angle, curve spacing,
    tessellation); its ``n_points`` is replaced by ``n_points``.
    """
    require_ocp()
    seed = _check_seed(seed)
    opts = BRepOptions() if options is None else options
    if opts.n_points != n_points:
        opts = BRepOptions(**{**opts.__dict__, "n_points": int(n_points)})
    start = time.perf_counter()
    solid, family, variation = synthetic_solid(seed, family)
    shape = shape_from_brep(
        solid,
        seed=np.random.SeedSequence([seed, max(variation, 0), 1]).generate_state(1)[0],
        options=opts,
        name=f"synth_{seed:07d}",
        meta={"source": "synthetic", "seed": seed, "family": family, "variation": variation},
    )
    shape.meta["seconds"] = round(time.perf_counter() - start, 4)
    return shape


def synthetic_solid(seed: int, family: Optional[str] = None) -> Tuple[object, str, int]:
    """The OpenCascade solid of a seed, its family and the variation that succeeded.

    Variation -1 is the fallback plate used only if every drawn variation failed. ``family``
    forces one family (the draw still consumes the same random numbers).
    """
    require_ocp()
    seed = _check_seed(seed)
    if family is not None and family not in FAMILIES:
        raise ValueError(f"unknown family {family!r}; known: {', '.join(FAMILIES)}")
    forced = family
    names = list(FAMILIES)
    weights = np.array([FAMILIES[n] for n in names])
    weights = weights / weights.sum()
    for variation in range(MAX_VARIATIONS):
        rng = np.random.default_rng([seed, variation])
        family = names[int(rng.choice(len(names), p=weights))]
        family = forced or family
        try:
            solid = _BUILDERS[family](rng)
            solid = _orient(solid, rng)
            _check_solid(solid)
            return solid, family, variation
        except _Failed:
            continue
        except ValueError as exc:  # a random range that closed up (numpy: high < low): next variation
            if "high - low" in str(exc):
                continue
            raise
        except Exception as exc:  # OpenCascade raises Standard_Failure subclasses
            if type(exc).__module__.startswith("OCP"):
                continue
            raise
    return _box(0, 0, 0, 100, 60, 5), "plate", -1


def _check_seed(seed) -> int:
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


# ----------------------------------------------------------------------------- primitives


def _pnt(x, y, z):
    from OCP.gp import gp_Pnt

    return gp_Pnt(float(x), float(y), float(z))


def _dir(axis):
    from OCP.gp import gp_Dir

    v = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}[axis] if isinstance(axis, str) else axis
    return gp_Dir(*(float(c) for c in v))


def _box(x0, y0, z0, dx, dy, dz):
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox

    if min(dx, dy, dz) <= 0:
        raise _Failed("box with a non-positive side")
    return BRepPrimAPI_MakeBox(_pnt(x0, y0, z0), float(dx), float(dy), float(dz)).Shape()


def _cylinder(center, radius, height, axis="z"):
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeCylinder
    from OCP.gp import gp_Ax2

    if radius <= 0 or height <= 0:
        raise _Failed("degenerate cylinder")
    return BRepPrimAPI_MakeCylinder(gp_Ax2(_pnt(*center), _dir(axis)), float(radius), float(height)).Shape()


def _cone(center, r1, r2, height, axis="z"):
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeCone
    from OCP.gp import gp_Ax2

    return BRepPrimAPI_MakeCone(gp_Ax2(_pnt(*center), _dir(axis)), float(r1), float(r2), float(height)).Shape()


def _boolean(kind: str, a, b):
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Cut, BRepAlgoAPI_Fuse

    op = (BRepAlgoAPI_Fuse if kind == "fuse" else BRepAlgoAPI_Cut)(a, b)
    if not op.IsDone():
        raise _Failed(f"boolean {kind} failed")
    return _unify(op.Shape())


def _fuse(a, b):
    return _boolean("fuse", a, b)


def _cut(a, b):
    return _boolean("cut", a, b)


def _unify(shape):
    """Merge coplanar faces and collinear edges a boolean split (no spurious curves)."""
    from OCP.ShapeUpgrade import ShapeUpgrade_UnifySameDomain

    unify = ShapeUpgrade_UnifySameDomain(shape, True, True, False)
    unify.Build()
    return unify.Shape()


def _edge(p0, p1):
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeEdge

    maker = BRepBuilderAPI_MakeEdge(_pnt(*p0), _pnt(*p1))
    if not maker.IsDone():
        raise _Failed("degenerate line")
    return maker.Edge()


def _arc(p0, pm, p1):
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeEdge
    from OCP.GC import GC_MakeArcOfCircle

    arc = GC_MakeArcOfCircle(_pnt(*p0), _pnt(*pm), _pnt(*p1))
    if not arc.IsDone():
        raise _Failed("degenerate arc")
    return BRepBuilderAPI_MakeEdge(arc.Value()).Edge()


def _spline(points: Sequence[Sequence[float]], periodic: bool = False):
    """A B-spline edge through ``points``; ``periodic``: a closed one (first point not repeated)."""
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeEdge
    from OCP.collections import HArray1_gp_Pnt
    from OCP.GeomAPI import GeomAPI_Interpolate

    arr = HArray1_gp_Pnt(1, len(points))
    for i, p in enumerate(points):
        arr.SetValue(i + 1, _pnt(*p))
    interp = GeomAPI_Interpolate(arr, bool(periodic), 1e-6)
    interp.Perform()
    if not interp.IsDone():
        raise _Failed("B-spline interpolation failed")
    return BRepBuilderAPI_MakeEdge(interp.Curve()).Edge()


def _face(edges):
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeFace, BRepBuilderAPI_MakeWire

    wire = BRepBuilderAPI_MakeWire()
    for e in edges:
        wire.Add(e)
    if not wire.IsDone():
        raise _Failed("profile wire is not closed")
    face = BRepBuilderAPI_MakeFace(wire.Wire(), True)
    if not face.IsDone():
        raise _Failed("profile is not planar")
    return face.Face()


def _prism(face, vec):
    from OCP.BRepPrimAPI import BRepPrimAPI_MakePrism
    from OCP.gp import gp_Vec

    return BRepPrimAPI_MakePrism(face, gp_Vec(*(float(c) for c in vec))).Shape()


def _profile_face(prof: Sequence[Tuple[float, float]]):
    """The planar face (in the xz-plane, y = 0) of a closed (r, z) profile to revolve about z;
    repeated consecutive points (and a last point equal to the first) are dropped."""
    clean = [prof[0]]
    for p in prof[1:]:
        if math.hypot(p[0] - clean[-1][0], p[1] - clean[-1][1]) > 1e-6:
            clean.append(p)
    if math.hypot(clean[-1][0] - clean[0][0], clean[-1][1] - clean[0][1]) < 1e-6:
        clean.pop()
    pts = [(r, 0.0, zz) for r, zz in clean]
    return _face([_edge(pts[i], pts[(i + 1) % len(pts)]) for i in range(len(pts))])


def _revolve(face, angle_deg: float):
    from OCP.BRepPrimAPI import BRepPrimAPI_MakeRevol
    from OCP.gp import gp_Ax1

    return BRepPrimAPI_MakeRevol(face, gp_Ax1(_pnt(0, 0, 0), _dir("z")), math.radians(angle_deg)).Shape()


def _edge_list(shape):
    from OCP.BRepAdaptor import BRepAdaptor_Curve
    from OCP.GeomAbs import GeomAbs_Circle, GeomAbs_Line
    from OCP.TopAbs import TopAbs_EDGE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    out, seen = [], []
    explorer = TopExp_Explorer(shape, TopAbs_EDGE)
    while explorer.More():
        edge = TopoDS.Edge(explorer.Current())
        explorer.Next()
        if any(edge.IsSame(e) for e in seen):
            continue
        seen.append(edge)
        curve = BRepAdaptor_Curve(edge)
        kind = {GeomAbs_Line: "line", GeomAbs_Circle: "circle"}.get(curve.GetType(), "other")
        p0 = np.array(curve.Value(curve.FirstParameter()).Coord())
        p1 = np.array(curve.Value(curve.LastParameter()).Coord())
        out.append((edge, kind, p0, p1))
    return out


def _fillet(shape, edges, radius: float):
    from OCP.BRepFilletAPI import BRepFilletAPI_MakeFillet

    if not edges:
        return shape
    maker = BRepFilletAPI_MakeFillet(shape)
    for e in edges:
        maker.Add(float(radius), e)
    maker.Build()
    if not maker.IsDone():
        raise _Failed("fillet failed")
    return maker.Shape()


def _chamfer(shape, edges, dist: float):
    from OCP.BRepFilletAPI import BRepFilletAPI_MakeChamfer

    if not edges:
        return shape
    maker = BRepFilletAPI_MakeChamfer(shape)
    for e in edges:
        maker.Add(float(dist), e)
    maker.Build()
    if not maker.IsDone():
        raise _Failed("chamfer failed")
    return maker.Shape()


def _lines_along(shape, axis: int, where: Optional[Callable[[np.ndarray], bool]] = None):
    """Straight edges parallel to a coordinate axis (optionally filtered by their midpoint)."""
    out = []
    for edge, kind, p0, p1 in _edge_list(shape):
        if kind != "line":
            continue
        d = p1 - p0
        n = np.linalg.norm(d)
        if n == 0 or abs(d[axis]) / n < 0.999:
            continue
        if where is None or where((p0 + p1) / 2):
            out.append(edge)
    return out


def _pick(rng: np.random.Generator, items: list, k: int) -> list:
    if not items or k <= 0:
        return []
    idx = rng.choice(len(items), size=min(k, len(items)), replace=False)
    return [items[i] for i in sorted(idx)]


def _orient(solid, rng: np.random.Generator):
    """Stand the part on one of its three axes (so thin parts are thin along x, y or z)."""
    from OCP.BRepBuilderAPI import BRepBuilderAPI_Transform
    from OCP.gp import gp_Ax1, gp_Trsf

    choice = int(rng.integers(0, 3))
    if choice == 0:
        return solid
    trsf = gp_Trsf()
    trsf.SetRotation(gp_Ax1(_pnt(0, 0, 0), _dir("x" if choice == 1 else "y")), math.pi / 2)
    return BRepBuilderAPI_Transform(solid, trsf, True).Shape()


def _check_solid(shape) -> None:
    from OCP.BRepCheck import BRepCheck_Analyzer
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps
    from OCP.TopAbs import TopAbs_SOLID
    from OCP.TopExp import TopExp_Explorer

    if shape is None or shape.IsNull():
        raise _Failed("empty result")
    n_solids, explorer = 0, TopExp_Explorer(shape, TopAbs_SOLID)
    while explorer.More():
        n_solids += 1
        explorer.Next()
    if n_solids != 1:
        raise _Failed(f"{n_solids} solids")
    if not BRepCheck_Analyzer(shape).IsValid():
        raise _Failed("invalid solid")
    props = GProp_GProps()
    BRepGProp.VolumeProperties_s(shape, props)
    if not props.Mass() > 0:
        raise _Failed("zero volume")


# ----------------------------------------------------------------------------- 2D footprints


class _Footprint:
    """A part's outline in the xy-plane (a polygon) and the features already placed on it,
    used to put holes and bosses where they fit."""

    def __init__(self, polygon: np.ndarray):
        self.polygon = np.asarray(polygon, dtype=np.float64)
        self.taken: List[Tuple[float, float, float]] = []

    def clearance(self, x: float, y: float) -> float:
        """Signed distance to the outline (positive inside)."""
        p = np.array([x, y])
        a = self.polygon
        b = np.roll(a, -1, axis=0)
        ab = b - a
        t = np.clip(((p - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0, 1)
        dist = np.linalg.norm(a + t[:, None] * ab - p, axis=1).min()
        # even-odd rule
        cond = (a[:, 1] > y) != (b[:, 1] > y)
        xs = a[:, 0] + (y - a[:, 1]) * ab[:, 0] / np.where(ab[:, 1] == 0, 1e-12, ab[:, 1])
        inside = np.count_nonzero(cond & (x < xs)) % 2 == 1
        return dist if inside else -dist

    def place(self, rng: np.random.Generator, radius: float, margin: float, tries: int = 30):
        """A centre where a circle of ``radius`` fits inside with ``margin``, away from others."""
        lo, hi = self.polygon.min(0), self.polygon.max(0)
        for _ in range(tries):
            x, y = rng.uniform(lo, hi)
            if self.clearance(x, y) < radius + margin:
                continue
            if any(math.hypot(x - u, y - v) < radius + r + margin for u, v, r in self.taken):
                continue
            self.taken.append((x, y, radius))
            return x, y
        return None


def _rect(w: float, h: float) -> np.ndarray:
    return np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=np.float64)


# ----------------------------------------------------------------------------- features


def _holes(solid, fp: _Footprint, rng, z0: float, z1: float, count: int, rmin: float, rmax: float):
    """Through or blind holes (sometimes counterbored or countersunk) from the top face z1."""
    for _ in range(count):
        r = rng.uniform(rmin, rmax)
        at = fp.place(rng, 1.6 * r, 0.4 * r)
        if at is None:
            continue
        x, y = at
        depth = z1 - z0
        style = rng.random()
        if style < 0.65:  # through
            solid = _cut(solid, _cylinder((x, y, z0 - 1), r, depth + 2))
        elif style < 0.8:  # blind
            solid = _cut(solid, _cylinder((x, y, z0 + depth * rng.uniform(0.3, 0.7)), r, depth))
        elif style < 0.92:  # counterbore
            solid = _cut(solid, _cylinder((x, y, z0 - 1), r, depth + 2))
            solid = _cut(solid, _cylinder((x, y, z1 - depth * rng.uniform(0.2, 0.5)), 1.5 * r, depth))
        else:  # countersink
            solid = _cut(solid, _cylinder((x, y, z0 - 1), r, depth + 2))
            h, extra = 0.5 * r, 0.1 * r  # a 90-degree countersink that leaves through the top
            solid = _cut(solid, _cone((x, y, z1 - h), r, r + h + extra, h + extra))
    return solid


def _pockets(solid, fp: _Footprint, rng, top: float, thickness: float, count: int, size: float):
    for _ in range(count):
        w, h = rng.uniform(0.15, 0.35, size=2) * size
        at = fp.place(rng, 0.5 * math.hypot(w, h), 0.05 * size)
        if at is None:
            continue
        x, y = at
        depth = thickness * rng.uniform(0.3, 0.7)
        if rng.random() < 0.3:  # circular pocket
            solid = _cut(solid, _cylinder((x, y, top - depth), 0.5 * min(w, h), depth + 1))
        else:
            pocket = _box(x - w / 2, y - h / 2, top - depth, w, h, depth + 1)
            if rng.random() < 0.4:
                pocket = _fillet(pocket, _lines_along(pocket, 2), 0.2 * min(w, h))
            solid = _cut(solid, pocket)
    return solid


def _slots(solid, fp: _Footprint, rng, z0: float, z1: float, count: int, size: float):
    """Through slots: a stadium (two half circles and two lines) cut through."""
    for _ in range(count):
        length, r = size * rng.uniform(0.12, 0.3), size * rng.uniform(0.02, 0.05)
        at = fp.place(rng, 0.5 * length + r, 0.3 * r)
        if at is None:
            continue
        x, y = at
        a = rng.choice([0.0, math.pi / 2])
        d = np.array([math.cos(a), math.sin(a)]) * length / 2
        n = np.array([-d[1], d[0]]) / np.linalg.norm(d) * r
        c0, c1 = np.array([x, y]) - d, np.array([x, y]) + d
        z = z0 - 1
        p = lambda q: (q[0], q[1], z)  # noqa: E731
        u = d / np.linalg.norm(d) * r
        edges = [
            _edge(p(c0 - n), p(c1 - n)),
            _arc(p(c1 - n), p(c1 + u), p(c1 + n)),
            _edge(p(c1 + n), p(c0 + n)),
            _arc(p(c0 + n), p(c0 - u), p(c0 - n)),
        ]
        solid = _cut(solid, _prism(_face(edges), (0, 0, z1 - z0 + 2)))
    return solid


def _bosses(solid, fp: _Footprint, rng, top: float, count: int, size: float, thickness: float):
    for _ in range(count):
        r = size * rng.uniform(0.04, 0.1)
        at = fp.place(rng, r, 0.1 * r)
        if at is None:
            continue
        x, y = at
        height = thickness * rng.uniform(0.5, 2.0)
        solid = _fuse(solid, _cylinder((x, y, top), r, height))
        if rng.random() < 0.5:
            solid = _cut(solid, _cylinder((x, y, top - 0.5 * thickness), 0.45 * r, height + thickness))
    return solid


# ----------------------------------------------------------------------------- families


def _outline(rng, length: float, width: float) -> Tuple[list, np.ndarray]:
    """Edges of a plate outline at z=0 and a polygon approximating it.

    Rectangles (sometimes notched), convex polygons with some arc sides, stadiums, and
    outlines with a B-spline side.
    """
    style = rng.random()
    if style < 0.45 or width < 0.2 * length:
        poly = _rect(length, width)
        if rng.random() < 0.4:  # an L or a T outline: a rectangular notch out of a corner/side
            nw, nh = rng.uniform(0.2, 0.5) * length, rng.uniform(0.25, 0.55) * width
            if rng.random() < 0.5:
                poly = np.array([[0, 0], [length, 0], [length, width - nh], [length - nw, width - nh],
                                 [length - nw, width], [0, width]])
            else:
                x0 = rng.uniform(0.2, 0.8 - nw / length) * length
                poly = np.array([[0, 0], [length, 0], [length, width], [x0 + nw, width],
                                 [x0 + nw, width - nh], [x0, width - nh], [x0, width], [0, width]])
        pts = [(x, y, 0.0) for x, y in poly]
        edges = [_edge(pts[i], pts[(i + 1) % len(pts)]) for i in range(len(pts))]
        return edges, poly
    if style < 0.7:  # convex polygon; some sides bulge into arcs
        n = int(rng.integers(5, 9))
        ang = np.linspace(0, 2 * np.pi, n, endpoint=False) + rng.uniform(-0.25, 0.25, n) * (2 * np.pi / n)
        rad = rng.uniform(0.7, 1.0, n)
        poly = np.stack([0.5 * length * rad * np.cos(ang), 0.5 * width * rad * np.sin(ang)], 1)
        edges, approx = [], []
        for i in range(n):
            a, b = poly[i], poly[(i + 1) % n]
            approx.append(a)
            if rng.random() < 0.35:
                mid = (a + b) / 2
                out = mid / max(np.linalg.norm(mid), 1e-9)
                pm = mid + out * np.linalg.norm(b - a) * rng.uniform(0.08, 0.25)
                edges.append(_arc((*a, 0), (*pm, 0), (*b, 0)))
            else:
                edges.append(_edge((*a, 0), (*b, 0)))
        return edges, np.array(approx)
    if style < 0.85:  # stadium
        r = width / 2
        p = lambda x, y: (x, y, 0.0)  # noqa: E731
        edges = [
            _edge(p(r, 0), p(length - r, 0)),
            _arc(p(length - r, 0), p(length, r), p(length - r, width)),
            _edge(p(length - r, width), p(r, width)),
            _arc(p(r, width), p(0, r), p(r, 0)),
        ]
        t = np.linspace(-np.pi / 2, np.pi / 2, 9)
        right = np.stack([length - r + r * np.cos(t), r + r * np.sin(t)], 1)
        left = np.stack([r + r * np.cos(t + np.pi), r + r * np.sin(t + np.pi)], 1)
        return edges, np.concatenate([right, left])
    # a rectangle whose top side is a B-spline wave
    k = int(rng.integers(3, 6))
    xs = np.linspace(length, 0, k + 2)
    ys = width * (1 + rng.uniform(-0.25, 0.25, k + 2))
    ys[0] = ys[-1] = width
    top = [(x, y, 0.0) for x, y in zip(xs, ys)]
    edges = [_edge((0, 0, 0), (length, 0, 0)), _edge((length, 0, 0), top[0]), _spline(top),
             _edge(top[-1], (0, 0, 0))]
    poly = np.concatenate([[[0, 0], [length, 0]], np.stack([xs, np.minimum(ys, width)], 1)])
    return edges, poly


def _plate(rng) -> object:
    length = 100.0
    width = length * rng.uniform(0.3, 1.0)
    thick = length * (rng.uniform(0.02, 0.08) if rng.random() < 0.7 else rng.uniform(0.08, 0.2))
    edges, poly = _outline(rng, length, width)
    solid = _prism(_face(edges), (0, 0, thick))
    fp = _Footprint(poly)
    if rng.random() < 0.65:  # rounded or chamfered outline corners
        verticals = _lines_along(solid, 2)
        chosen = _pick(rng, verticals, int(rng.integers(1, len(verticals) + 1)))
        r = min(width, length) * rng.uniform(0.04, 0.12)
        solid = (_fillet if rng.random() < 0.6 else _chamfer)(solid, chosen, r)
    size = min(length, width)
    solid = _holes(solid, fp, rng, 0.0, thick, int(rng.integers(0, 7)), 0.02 * size + 0.5, 0.08 * size + 1)
    if rng.random() < 0.4:
        solid = _pockets(solid, fp, rng, thick, thick, int(rng.integers(1, 3)), size)
    if rng.random() < 0.3:
        solid = _slots(solid, fp, rng, 0.0, thick, int(rng.integers(1, 3)), length)
    if rng.random() < 0.3:
        solid = _bosses(solid, fp, rng, thick, int(rng.integers(1, 3)), size, thick)
    if rng.random() < 0.25:  # a chamfer round the top outline
        top = [e for e, kind, p0, p1 in _edge_list(solid)
               if kind == "line" and abs(p0[2] - thick) < 1e-6 and abs(p1[2] - thick) < 1e-6]
        solid = _chamfer(solid, _pick(rng, top, int(rng.integers(1, 4))), 0.3 * thick)
    return solid


def _bracket(rng) -> object:
    """L, U or Z section extruded along y, with holes through its flanges and a bent inside."""
    t = rng.uniform(3.0, 10.0)
    a, b = rng.uniform(40, 100), rng.uniform(25, 80)
    width = rng.uniform(25, 100)
    style = rng.choice(["L", "U", "Z"], p=[0.55, 0.3, 0.15])
    if style == "L":
        prof = [(0, 0), (a, 0), (a, t), (t, t), (t, b), (0, b)]
    elif style == "U":
        prof = [(0, 0), (a, 0), (a, b), (a - t, b), (a - t, t), (t, t), (t, b), (0, b)]
    else:
        prof = [(0, 0), (a, 0), (a, t), (t, t), (t, b), (t - a * 0.6, b), (t - a * 0.6, b - t), (0, b - t)]
    pts = [(x, 0.0, z) for x, z in prof]
    face = _face([_edge(pts[i], pts[(i + 1) % len(pts)]) for i in range(len(pts))])
    solid = _prism(face, (0, width, 0))
    if rng.random() < 0.6:  # bend radii on the inside corners
        inner = _lines_along(solid, 1, lambda m: abs(m[0] - t) < 1e-6 and abs(m[2] - t) < 1e-6)
        solid = _fillet(solid, inner, t * rng.uniform(0.5, 1.5))
    # holes through the base flange (along z) and the wall (along x)
    base = _Footprint(np.array([[1.5 * t, 0], [a - (t if style == "U" else 0), 0],
                                [a - (t if style == "U" else 0), width], [1.5 * t, width]]))
    solid = _holes(solid, base, rng, 0.0, t, int(rng.integers(0, 4)), 1.5, 0.12 * min(a, width))
    for _ in range(int(rng.integers(0, 3))):
        r = rng.uniform(1.5, 0.12 * min(b, width))
        y, z = rng.uniform(r + 2, width - r - 2), rng.uniform(2 * t + r, b - r - 1)
        if y > 0 and z < b - r:
            solid = _cut(solid, _cylinder((-1, y, z), r, t + 2, axis="x"))
    if rng.random() < 0.3:
        solid = _chamfer(solid, _pick(rng, _lines_along(solid, 2), 2), 0.5 * t)
    return solid


def _block(rng) -> object:
    """A box with steps, pockets, holes and chamfers."""
    dx, dy, dz = 100.0, rng.uniform(40, 100), rng.uniform(20, 80)
    solid = _box(0, 0, 0, dx, dy, dz)
    for _ in range(int(rng.integers(0, 3))):  # steps along a full side
        w, h = rng.uniform(0.15, 0.4) * dx, rng.uniform(0.2, 0.6) * dz
        if rng.random() < 0.5:
            x0 = 0 if rng.random() < 0.5 else dx - w
            solid = _cut(solid, _box(x0, -1, dz - h, w, dy + 2, h + 1))
        else:
            y0 = 0 if rng.random() < 0.5 else dy - w * dy / dx
            solid = _cut(solid, _box(-1, y0, dz - h, dx + 2, w * dy / dx, h + 1))
    fp = _Footprint(_rect(dx, dy))
    if rng.random() < 0.6:
        solid = _pockets(solid, fp, rng, dz, dz, int(rng.integers(1, 3)), min(dx, dy))
    solid = _holes(solid, fp, rng, 0.0, dz, int(rng.integers(0, 5)), 2.0, 0.08 * min(dx, dy))
    if rng.random() < 0.3:  # a cross hole along y
        r = rng.uniform(2, 0.15 * dz)
        solid = _cut(solid, _cylinder((rng.uniform(r + 5, dx - r - 5), -1, rng.uniform(r + 1, max(r + 1.5, 0.4 * dz))),
                                      r, dy + 2, axis="y"))
    edges = _lines_along(solid, 0) + _lines_along(solid, 1) + _lines_along(solid, 2)
    if rng.random() < 0.5:
        solid = _chamfer(solid, _pick(rng, edges, int(rng.integers(1, 4))), rng.uniform(1, 4))
    elif rng.random() < 0.4:
        solid = _fillet(solid, _pick(rng, edges, int(rng.integers(1, 3))), rng.uniform(1, 4))
    return solid


def _revolved(rng) -> object:
    """A shaft, flange or bush: a stepped (r, z) profile revolved about z, with bolt holes."""
    n = int(rng.integers(2, 5))
    heights = rng.uniform(5, 40, n)
    radii = rng.uniform(10, 50, n)
    if rng.random() < 0.4:  # a flange: one wide thin step
        i = int(rng.integers(0, n))
        radii[i], heights[i] = rng.uniform(45, 60), rng.uniform(4, 10)
    bore = rng.uniform(3, 0.8 * radii.min()) if rng.random() < 0.6 else 0.0
    z = np.concatenate([[0.0], np.cumsum(heights)])
    prof = [(bore, 0.0)]
    for i in range(n):
        r0 = radii[i]
        prof.append((r0, z[i]))
        if rng.random() < 0.25 and i + 1 < n:  # a taper (cone) into the next step
            prof.append((r0, z[i + 1] - 0.5 * heights[i]))
            prof.append((radii[i + 1], z[i + 1]))
        else:
            prof.append((r0, z[i + 1]))
    prof.append((bore, z[-1]))
    face = _profile_face(prof)
    angle = 360.0 if rng.random() < 0.8 else float(rng.choice([90.0, 180.0, 270.0]))
    solid = _revolve(face, angle)
    wide = int(np.argmax(radii))
    if angle == 360.0 and rng.random() < 0.6 and radii[wide] > bore + 12:  # a bolt circle
        count = int(rng.integers(3, 9))
        rc = (radii[wide] + max(bore, radii[wide] * 0.3)) / 2
        rh = min(0.35 * (radii[wide] - max(bore, 0.3 * radii[wide])), 0.8 * math.pi * rc / count, 6.0)
        for k in range(count):
            a = 2 * math.pi * k / count
            solid = _cut(solid, _cylinder((rc * math.cos(a), rc * math.sin(a), z[wide] - 1), rh, heights[wide] + 2))
    if rng.random() < 0.3:  # a flat or a keyway
        top = z[-1]
        w = rng.uniform(3, 10)
        r_last = radii[-1]
        solid = _cut(solid, _box(r_last - rng.uniform(1, 4), -w / 2, top - rng.uniform(5, heights[-1] + 5), 20, w, 30))
    if rng.random() < 0.3:
        circles = [e for e, kind, p0, p1 in _edge_list(solid) if kind == "circle"]
        solid = _chamfer(solid, _pick(rng, circles, 1), rng.uniform(0.5, 2.0))
    return solid


def _primitives(rng) -> object:
    """Boolean unions and cuts of boxes, cylinders and cones."""
    solid = _box(0, 0, 0, 100, rng.uniform(30, 100), rng.uniform(10, 60)) if rng.random() < 0.6 else \
        _cylinder((0, 0, 0), rng.uniform(25, 50), rng.uniform(10, 80))
    for _ in range(int(rng.integers(2, 5))):
        from OCP.Bnd import Bnd_Box
        from OCP.BRepBndLib import BRepBndLib

        box = Bnd_Box()
        BRepBndLib.Add_s(solid, box)
        lo, hi = np.array(box.CornerMin().Coord()), np.array(box.CornerMax().Coord())
        c = rng.uniform(lo, hi)
        axis = str(rng.choice(["x", "y", "z"], p=[0.25, 0.25, 0.5]))
        size = (hi - lo).max()
        kind = rng.choice(["box", "cylinder", "cone"], p=[0.4, 0.45, 0.15])
        if kind == "box":
            d = rng.uniform(0.1, 0.5, 3) * size
            tool = _box(*(c - d / 2), *d)
        elif kind == "cylinder":
            r, h = rng.uniform(0.05, 0.25) * size, rng.uniform(0.2, 0.8) * size
            tool = _cylinder(c - h / 2 * (np.array([axis == "x", axis == "y", axis == "z"], float)), r, h, axis)
        else:
            r1, h = rng.uniform(0.05, 0.25) * size, rng.uniform(0.1, 0.5) * size
            tool = _cone(c, r1, r1 * rng.uniform(0.0, 0.7), h, axis)
        solid = (_fuse if rng.random() < 0.5 else _cut)(solid, tool)
    return solid


def _sketch(rng) -> object:
    """An extruded sketch of lines, arcs and B-splines, maybe with a second, smaller extrusion."""
    length = 100.0
    width = length * rng.uniform(0.4, 1.0)
    edges, poly = _outline(rng, length, width) if rng.random() < 0.5 else _spline_outline(rng, length, width)
    height = length * (rng.uniform(0.03, 0.1) if rng.random() < 0.5 else rng.uniform(0.1, 0.4))
    solid = _prism(_face(edges), (0, 0, height))
    fp = _Footprint(poly)
    if rng.random() < 0.5:
        solid = _bosses(solid, fp, rng, height, 1, min(length, width) * 1.5, height)
    solid = _holes(solid, fp, rng, 0.0, height, int(rng.integers(0, 4)), 2.0, 0.08 * min(length, width))
    return solid


def _spline_outline(rng, length: float, width: float) -> Tuple[list, np.ndarray]:
    """A closed outline of straight sides and one or two B-spline sides."""
    corners = np.array([[0, 0], [length, 0], [length, width], [0, width]], dtype=np.float64)
    corners += rng.uniform(-0.1, 0.1, corners.shape) * np.array([length, width])
    edges, approx = [], []
    wavy = set(rng.choice(4, size=int(rng.integers(1, 3)), replace=False).tolist())
    centre = corners.mean(0)
    for i in range(4):
        a, b = corners[i], corners[(i + 1) % 4]
        approx.append(a)
        if i in wavy:
            k = int(rng.integers(2, 5))
            t = np.linspace(0, 1, k + 2)
            side = a[None] + t[:, None] * (b - a)[None]
            normal = np.array([(b - a)[1], -(b - a)[0]]) / np.linalg.norm(b - a)
            if normal @ (side.mean(0) - centre) < 0:
                normal = -normal
            off = rng.uniform(-0.12, 0.12, k + 2) * np.linalg.norm(b - a)
            off[0] = off[-1] = 0.0
            side = side + off[:, None] * normal[None]
            edges.append(_spline([(x, y, 0.0) for x, y in side]))
            approx.extend(side[1:-1])
        else:
            edges.append(_edge((*a, 0), (*b, 0)))
    return edges, np.array(approx)


# ----------------------------------------------------------------------------- families for generalisation


def _small_radius(rng, lo_cubes: float = 0.25, hi_cubes: float = 1.0, length: float = 100.0) -> float:
    """A hole radius of ``lo_cubes``-``hi_cubes`` cube edges of a 32^3 grid (diameter 0.5-2 cubes)
    for a part whose longest side is about ``length`` (a cube edge is about length / 28.8)."""
    cube = length / 28.8
    return float(rng.uniform(lo_cubes, hi_cubes) * cube)


def _thin_profile(centre: np.ndarray, t: float) -> Tuple[np.ndarray, list]:
    """The closed polygon of a strip of thickness ``t`` around an open 2D polyline ``centre``
    (mitred corners) and, per interior vertex, (inner vertex index, outer vertex index)."""
    c = np.asarray(centre, dtype=np.float64)
    n = len(c)
    seg = np.diff(c, axis=0)
    seg /= np.linalg.norm(seg, axis=1, keepdims=True)
    normals = np.stack([-seg[:, 1], seg[:, 0]], 1)  # left of each segment
    left, right = [], []
    for i in range(n):
        if i == 0:
            off = normals[0]
        elif i == n - 1:
            off = normals[-1]
        else:
            m = normals[i - 1] + normals[i]
            m /= np.linalg.norm(m)
            off = m / max(float(m @ normals[i]), 0.2)
        left.append(c[i] + off * t / 2)
        right.append(c[i] - off * t / 2)
    poly = np.array(left + right[::-1])
    bends = []
    for i in range(1, n - 1):
        turn = seg[i - 1, 0] * seg[i, 1] - seg[i - 1, 1] * seg[i, 0]
        li, ri = i, 2 * n - 1 - i
        bends.append((li, ri) if turn > 0 else (ri, li))  # a left turn: the left side is inside
    return poly, bends


def _sheet(rng) -> object:
    """Sheet metal: a strip 1-4 % of the part thick, bent 1-4 times with tangent inner and outer
    radii (smooth bends: hard negatives), extruded, with holes and notches through its flanges."""
    t = rng.uniform(1.0, 4.0)
    width = rng.uniform(30, 100)
    nb = int(rng.integers(1, 5))
    if rng.random() < 0.5:  # short flanges (lips) round one long web: a thin part overall
        width = max(width, 50.0)
        lips = True
    else:
        lips = False
    pts = [np.zeros(2)]
    ang = 0.0
    main = int(rng.integers(0, nb + 1))
    for i in range(nb + 1):
        if lips:
            length = rng.uniform(70, 100) if i == main else rng.uniform(4, 12)
        else:
            length = rng.uniform(20, 70) if i in (0, nb) else rng.uniform(15, 60)
        pts.append(pts[-1] + length * np.array([math.cos(ang), math.sin(ang)]))
        turns = [90, -90] if lips else [90, 90, 90, -90, 60, -60, 120, 45]
        ang += math.radians(float(rng.choice(turns)))
    centre = np.array(pts)
    poly, bends = _thin_profile(centre, t)
    if len(poly) < 4 or not np.all(np.isfinite(poly)):
        raise _Failed("degenerate sheet profile")
    p3 = [(x, 0.0, z) for x, z in poly]
    face = _face([_edge(p3[i], p3[(i + 1) % len(p3)]) for i in range(len(p3))])
    solid = _prism(face, (0, width, 0))
    if rng.random() < 0.85:  # bend radii: inner r, outer r + t, so both faces stay tangent
        r_in = t * rng.uniform(0.5, 2.0)
        inner_pts = [poly[i] for i, _ in bends]
        outer_pts = [poly[o] for _, o in bends]
        near = lambda m, q: abs(m[0] - q[0]) < 1e-6 and abs(m[2] - q[1]) < 1e-6  # noqa: E731
        inner = _lines_along(solid, 1, lambda m: any(near(m, q) for q in inner_pts))
        outer = _lines_along(solid, 1, lambda m: any(near(m, q) for q in outer_pts))
        solid = _fillet(solid, inner, r_in)
        solid = _fillet(solid, outer, r_in + t)
    # holes and slots through the flat flanges, along each flange's normal
    for _ in range(int(rng.integers(1, 7))):
        i = int(rng.integers(0, len(centre) - 1))
        a, b = centre[i], centre[i + 1]
        d = (b - a) / np.linalg.norm(b - a)
        n2 = np.array([-d[1], d[0]])
        seg_len = float(np.linalg.norm(b - a))
        big = 0.2 * min(seg_len, width)
        r = _small_radius(rng, 0.25, 1.2) if rng.random() < 0.6 or big <= 2.0 else rng.uniform(2.0, big)
        margin = r + 3 * t + 2
        if seg_len < 2 * margin or width < 2 * (r + 2):
            continue
        u = rng.uniform(margin, seg_len - margin)
        y = rng.uniform(r + 2, width - r - 2)
        p = a + d * u - n2 * 2 * t
        axis = (float(n2[0]), 0.0, float(n2[1]))
        solid = _cut(solid, _cylinder((p[0], y, p[1]), r, 4 * t, axis=axis))
    if rng.random() < 0.4:  # a notch out of a free edge of the first flange
        a, b = centre[0], centre[1]
        d = (b - a) / np.linalg.norm(b - a)
        w = rng.uniform(0.15, 0.4) * width
        depth = rng.uniform(0.1, 0.3) * float(np.linalg.norm(b - a))
        y0 = rng.uniform(0, width - w)
        lo = np.minimum(a, a + d * depth) - 3 * t
        hi = np.maximum(a, a + d * depth) + 3 * t
        solid = _cut(solid, _box(lo[0], y0, lo[1], hi[0] - lo[0], w, hi[1] - lo[1]))
    return solid


def _turned(rng) -> object:
    """A turned part: stepped diameters with grooves, blended (filleted) and chamfered steps,
    a bore with a counterbore, sometimes cross holes and flats; mostly full revolutions, whose
    cylinder seams are not sharp."""
    n = int(rng.integers(2, 6))
    radii = rng.uniform(8, 40, n)
    heights = rng.uniform(8, 35, n)
    z = np.concatenate([[0.0], np.cumsum(heights)])
    bore = rng.uniform(2.5, 0.6 * radii.min()) if rng.random() < 0.6 else 0.0
    prof = [(bore, 0.0)]
    for i in range(n):
        r0 = radii[i]
        prof.append((r0, z[i]))
        if rng.random() < 0.4 and heights[i] > 10 and r0 - bore > 6:  # a rectangular groove
            g0 = z[i] + heights[i] * rng.uniform(0.25, 0.5)
            gw = min(rng.uniform(1.5, 5.0), 0.3 * heights[i])
            gd = min(rng.uniform(1.0, 4.0), 0.4 * (r0 - bore))
            prof += [(r0, g0), (r0 - gd, g0), (r0 - gd, g0 + gw), (r0, g0 + gw)]
        prof.append((r0, z[i + 1]))
    prof.append((bore, z[-1]))
    face = _profile_face(prof)
    solid = _revolve(face, 360.0 if rng.random() < 0.9 else 180.0)
    circles = [e for e, kind, p0, p1 in _edge_list(solid) if kind in ("circle", "other")]
    if circles and rng.random() < 0.6:  # blended steps: tangent fillets
        solid = _fillet(solid, _pick(rng, circles, int(rng.integers(1, 4))), rng.uniform(0.5, 2.5))
    circles = [e for e, kind, p0, p1 in _edge_list(solid) if kind == "circle"]
    if circles and rng.random() < 0.5:
        solid = _chamfer(solid, _pick(rng, circles, int(rng.integers(1, 3))), rng.uniform(0.4, 1.5))
    if bore > 0 and rng.random() < 0.4:  # counterbore from the top
        solid = _cut(solid, _cylinder((0, 0, z[-1] - rng.uniform(2, 0.5 * heights[-1])),
                                      min(bore * rng.uniform(1.3, 1.8), 0.9 * radii[-1]), heights[-1] + 1))
    for _ in range(int(rng.integers(0, 3))):  # radial cross holes
        i = int(rng.integers(0, n))
        r = _small_radius(rng, 0.3, 1.0) if rng.random() < 0.5 else rng.uniform(1.5, 0.3 * heights[i])
        if 2 * r + 2 > heights[i]:
            continue
        zc = rng.uniform(z[i] + r + 1, z[i + 1] - r - 1)
        solid = _cut(solid, _cylinder((-radii[i] - 2, 0, zc), r, 2 * radii[i] + 4, axis="x"))
    if rng.random() < 0.25:  # a flat on the last step
        w = radii[-1] * rng.uniform(0.1, 0.3)
        solid = _cut(solid, _box(radii[-1] - w, -radii[-1] - 1, z[-2] + 0.3 * heights[-1], 2 * radii[-1], 2 * radii[-1] + 2,
                                 heights[-1]))
    return solid


def _loft(sections: List[list]):
    from OCP.BRepOffsetAPI import BRepOffsetAPI_ThruSections

    maker = BRepOffsetAPI_ThruSections(True, False, 1e-6)
    for edges in sections:
        from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeWire

        wire = BRepBuilderAPI_MakeWire()
        for e in edges:
            wire.Add(e)
        if not wire.IsDone():
            raise _Failed("loft section is not a closed wire")
        maker.AddWire(wire.Wire())
    maker.Build()
    if not maker.IsDone():
        raise _Failed("loft failed")
    return maker.Shape()


def _freeform(rng) -> object:
    """A loft through 2-3 closed free-form sections: smooth B-spline side faces (no seam or
    section line is sharp) meeting flat caps in sharp B-spline edges; holes and cuts through
    the side give B-spline intersection curves."""
    k = int(rng.integers(6, 11))
    n_sec = int(rng.integers(2, 4))
    height = rng.uniform(20, 100)
    base = rng.uniform(30, 50, 2)
    sections = []
    ang = np.linspace(0, 2 * np.pi, k, endpoint=False)
    for j in range(n_sec):
        zz = height * j / (n_sec - 1)
        scale = rng.uniform(0.6, 1.2, 2) * base
        rad = rng.uniform(0.75, 1.0, k)
        shift = rng.uniform(-0.15, 0.15, 2) * base
        pts = [(shift[0] + scale[0] * rad[i] * math.cos(a), shift[1] + scale[1] * rad[i] * math.sin(a), zz)
               for i, a in enumerate(ang)]
        sections.append([_spline(pts, periodic=True)])
    solid = _loft(sections)
    from OCP.Bnd import Bnd_Box
    from OCP.BRepBndLib import BRepBndLib

    box = Bnd_Box()
    BRepBndLib.Add_s(solid, box)
    lo, hi = np.array(box.CornerMin().Coord()), np.array(box.CornerMax().Coord())
    size = float((hi - lo)[:2].min())
    for _ in range(int(rng.integers(0, 4))):  # vertical holes through the caps
        r = _small_radius(rng, 0.3, 1.2) if rng.random() < 0.5 else rng.uniform(2, 0.12 * size)
        c = (lo[:2] + hi[:2]) / 2 + rng.uniform(-0.2, 0.2, 2) * size
        solid = _cut(solid, _cylinder((c[0], c[1], lo[2] - 1), r, hi[2] - lo[2] + 2))
    if rng.random() < 0.5:  # a horizontal hole through the free-form side
        r = rng.uniform(2, 0.15 * (hi[2] - lo[2]))
        zc = rng.uniform(lo[2] + r + 2, max(lo[2] + r + 2.5, hi[2] - r - 2))
        axis = str(rng.choice(["x", "y"]))
        start = (lo[0] - 5, (lo[1] + hi[1]) / 2, zc) if axis == "x" else ((lo[0] + hi[0]) / 2, lo[1] - 5, zc)
        solid = _cut(solid, _cylinder(start, r, float((hi - lo).max()) + 10, axis=axis))
    if rng.random() < 0.3:  # a planar cut across one side
        w = rng.uniform(0.1, 0.3) * (hi[0] - lo[0])
        solid = _cut(solid, _box(hi[0] - w, lo[1] - 1, lo[2] - 1, w + 1, hi[1] - lo[1] + 2, hi[2] - lo[2] + 2))
    return solid


def _blended(rng) -> object:
    """A block or plate with many rounded edges (tangent blends that must not be labelled),
    pins and pillars fused on top (their top edges sharp or rounded) and a few holes."""
    dx, dy = 100.0, rng.uniform(40, 100)
    dz = rng.uniform(5, 20) if rng.random() < 0.5 else rng.uniform(20, 60)
    solid = _box(0, 0, 0, dx, dy, dz)
    verticals = _lines_along(solid, 2)
    solid = _fillet(solid, _pick(rng, verticals, int(rng.integers(2, 5))), min(dx, dy) * rng.uniform(0.05, 0.2))
    if rng.random() < 0.6:  # round the top outline too
        tops = [e for e, kind, p0, p1 in _edge_list(solid) if abs(p0[2] - dz) < 1e-6 and abs(p1[2] - dz) < 1e-6]
        solid = _fillet(solid, _pick(rng, tops, int(rng.integers(1, len(tops) + 1))), min(dz * 0.4, rng.uniform(1, 6)))
    fp = _Footprint(_rect(dx, dy))
    fp.taken.extend([(0, 0, 15), (dx, 0, 15), (0, dy, 15), (dx, dy, 15)])
    for _ in range(int(rng.integers(1, 5))):  # pins and pillars
        r = rng.uniform(1.5, 8.0) if rng.random() < 0.7 else _small_radius(rng, 0.4, 1.0)
        at = fp.place(rng, r, 4.0)
        if at is None:
            continue
        h = rng.uniform(3, 30)
        pin = _cylinder((at[0], at[1], dz - 0.5), r, h + 0.5)
        tops = [e for e, kind, p0, p1 in _edge_list(pin) if kind == "circle" and p0[2] > dz + 1]
        if rng.random() < 0.4:
            pin = _fillet(pin, tops, 0.3 * r)
        elif rng.random() < 0.3:
            pin = _chamfer(pin, tops, 0.2 * r)
        solid = _fuse(solid, pin)
    solid = _holes(solid, fp, rng, 0.0, dz, int(rng.integers(0, 4)), 1.0, 0.06 * min(dx, dy) + 1)
    return solid


def _perforated(rng) -> object:
    """A plate with patterns of small holes: a rectangular grid or a bolt circle of holes of
    0.5-2 cube edges, some counterbored or countersunk, plus a few larger holes."""
    length = 100.0
    width = length * rng.uniform(0.35, 1.0)
    thick = length * rng.uniform(0.015, 0.1)
    edges, poly = _outline(rng, length, width)
    solid = _prism(_face(edges), (0, 0, thick))
    if rng.random() < 0.5:  # small chamfers on the outline corners (before any hole: seams are lines too)
        verticals = _lines_along(solid, 2)
        solid = _chamfer(solid, _pick(rng, verticals, int(rng.integers(1, 4))), rng.uniform(0.5, 2.0))
    fp = _Footprint(poly)
    lo, hi = poly.min(0), poly.max(0)
    for _ in range(int(rng.integers(1, 3))):
        r = _small_radius(rng, 0.25, 1.0, length)
        pitch = r * rng.uniform(3.0, 6.0)
        if rng.random() < 0.5:  # a grid
            nx, ny = int(rng.integers(2, 7)), int(rng.integers(1, 5))
            c0 = rng.uniform(lo, hi)
            centres = [(c0[0] + i * pitch, c0[1] + j * pitch) for i in range(nx) for j in range(ny)]
        else:  # a bolt circle
            m = int(rng.integers(4, 13))
            rc = max(pitch * m / (2 * math.pi), 3 * r)
            c0 = rng.uniform(lo + rc, np.maximum(hi - rc, lo + rc + 1e-3))
            centres = [(c0[0] + rc * math.cos(2 * math.pi * i / m), c0[1] + rc * math.sin(2 * math.pi * i / m))
                       for i in range(m)]
        centres = [c for c in centres if fp.clearance(*c) > 1.6 * r + 1
                   and all(math.hypot(c[0] - u, c[1] - v) > rr + 1.6 * r for u, v, rr in fp.taken)]
        style = rng.random()
        for x, y in centres:
            solid = _cut(solid, _cylinder((x, y, -1), r, thick + 2))
            if style > 0.8:
                solid = _cut(solid, _cylinder((x, y, thick * 0.6), 1.6 * r, thick))
        fp.taken.extend((x, y, 1.6 * r) for x, y in centres)
    solid = _holes(solid, fp, rng, 0.0, thick, int(rng.integers(0, 3)), 2.0, 0.08 * min(length, width) + 1)
    return solid


_BUILDERS = {
    "plate": _plate,
    "bracket": _bracket,
    "block": _block,
    "revolved": _revolved,
    "primitives": _primitives,
    "sketch": _sketch,
    "sheet": _sheet,
    "turned": _turned,
    "freeform": _freeform,
    "blended": _blended,
    "perforated": _perforated,
}
