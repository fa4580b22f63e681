"""Ground truth from a B-Rep (OpenCascade): sharp edges as sampled polylines, surface samples.

Shared by the synthetic parts and the STEP reader so both follow one definition:

* an edge is *sharp* when the angle between the outward normals of its two faces exceeds
  ``sharp_angle`` (degrees) somewhere along it; seams (the same face on both sides),
  degenerate edges (cone apexes) and tangent edges (fillet boundaries) are not;
* the rejected edges are counted by reason (``meta["rejected_edges"]``: ``seam``, ``tangent``
  = dihedral at most ``sharp_angle`` everywhere, ``degenerate``, ``other`` = no face or no
  defined normal), with ``meta["shallow_edges"]`` the tangent ones that still turn by more than
  5 degrees, and the faces by surface type (``meta["faces"]``): the hard negatives a part
  holds, where a network must not draw a curve;
* a sharp edge is sampled at most ``spacing`` apart (in the normalised frame); its kind comes
  from the edge's curve type (line, circle = full turn, arc, ellipse, anything else bspline);
* points are area-weighted uniform samples of a fine tessellation (linear deflection
  ``deflection`` in the normalised frame, so they lie on the true surface within it);
* points and curves are normalised together: bounding-box centre at the origin, largest
  |coordinate| ``extent``.

OpenCascade comes from the optional ``cadquery-ocp-novtk`` wheel (``pip install 'nervecore[cad]'``);
it is imported inside functions so ``import nervecore.data`` works without it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import List, Optional, Tuple

import numpy as np

from .shape import Shape, normalize_together

__all__ = ["BRepOptions", "require_ocp", "shape_from_brep", "sample_surface", "DEFAULT_SHARP_ANGLE",
           "REJECT_REASONS", "FACE_TYPES"]

#: Why an edge of a B-Rep is not a feature curve (the keys of ``meta["rejected_edges"]``).
REJECT_REASONS = ("seam", "tangent", "degenerate", "other")
#: Surface types counted in ``meta["faces"]``.
FACE_TYPES = ("plane", "cylinder", "cone", "sphere", "torus", "bspline", "revolution", "extrusion", "other")
#: Default ``sharp_angle``: 20 degrees, calibrated on the ABC dev set (benchmarks/label_rule.py):
#: its ground truth labels creases of 22 and 27 degrees and leaves none of 15 degrees or more
#: unlabelled, so 30 dropped real labels while 20 keeps them and adds no curve it leaves out.
DEFAULT_SHARP_ANGLE = 20.0
SHALLOW_ANGLE = 5.0  # degrees: a rejected (tangent) edge turning by more than this counts as shallow


def require_ocp():
    """Import OpenCascade (OCP) or raise an ImportError that says how to install it."""
    try:
        import OCP  # noqa: F401
    except ImportError as exc:
        raise ImportError(
            "this needs OpenCascade (the 'cadquery-ocp-novtk' wheel); install it with "
            "pip install 'nervecore[cad]'"
        ) from exc
    return OCP


@dataclass(frozen=True)
class BRepOptions:
    """How a B-Rep becomes a :class:`Shape` (lengths in the normalised frame)."""

    n_points: int = 32768
    sharp_angle: float = DEFAULT_SHARP_ANGLE  # degrees between face normals above which an edge is sharp
    spacing: float = 0.005  # largest distance between consecutive curve samples
    extent: float = 0.95  # largest |coordinate| after normalisation
    deflection: float = 2.5e-4  # tessellation: largest distance of a triangle from the surface
    angular_deflection: float = 0.1  # tessellation: radians
    normal_samples: int = 5  # parameters along an edge where the dihedral angle is measured
    normals: bool = True  # also return per-point outward normals

    def __post_init__(self) -> None:
        if self.n_points < 1:
            raise ValueError(f"n_points must be positive, got {self.n_points}")
        if not 0.0 <= self.sharp_angle < 180.0:
            raise ValueError(f"sharp_angle must be in [0, 180) degrees, got {self.sharp_angle}")
        for name in ("spacing", "extent", "deflection", "angular_deflection"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")


def shape_from_brep(solid, seed: int = 0, options: BRepOptions = BRepOptions(), name: str = "",
                    meta: Optional[dict] = None) -> Shape:
    """A :class:`Shape` (points, sharp curves, kinds, normals) of an OpenCascade ``TopoDS_Shape``."""
    require_ocp()
    half, center = _bbox(solid)
    if not half > 0:
        raise ValueError(f"{name or 'B-Rep'}: the shape is empty or degenerate (zero-size bounding box)")
    scale0 = options.extent / half  # provisional: the final normalisation uses the sampled data
    vertices, triangles, tri_normals = _tessellate(
        solid, options.deflection / scale0, options.angular_deflection
    )
    if len(triangles) == 0:
        raise ValueError(f"{name or 'B-Rep'}: the shape has no faces to sample")
    # Slightly finer than asked, so the final (tighter, hence larger) scale keeps spacing <= asked.
    edges, rejected, shallow = _sharp_edges(solid, options.sharp_angle, options.normal_samples)
    curves, kinds = [], []
    for edge, kind in edges:
        pts = _sample_edge(edge, 0.98 * options.spacing / scale0)
        if pts is not None:
            curves.append(pts)
            kinds.append(kind)
    rng = np.random.default_rng(seed)
    points, normals = sample_surface(vertices, triangles, options.n_points, rng, tri_normals)
    norm = normalize_together(points, curves, options.extent, extra=vertices)
    curves = [norm.to_grid(c) for c in curves]
    curves = [c if _max_step(c) <= options.spacing else _resample(c, options.spacing) for c in curves]
    return Shape(
        points=norm.to_grid(points).astype(np.float32),
        curves=curves,
        kinds=kinds,
        normals=normals.astype(np.float32) if options.normals else None,
        transform=norm,
        name=name,
        meta={**(meta or {}), "rejected_edges": rejected, "shallow_edges": shallow, "faces": _face_types(solid)},
    )


def _max_step(polyline: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(polyline, axis=0), axis=1).max())


def _resample(polyline: np.ndarray, spacing: float) -> np.ndarray:
    """Guard: the provisional scale was too small (a loose bounding box); resample by arc length."""
    from ..metrics import resample

    return resample(polyline, 0.999 * spacing)


def sample_surface(vertices: np.ndarray, triangles: np.ndarray, n: int, rng: np.random.Generator,
                   tri_normals: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray]:
    """``n`` area-weighted uniform samples of a triangle mesh and their triangles' unit normals."""
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    cross = np.cross(b - a, c - a)
    area2 = np.linalg.norm(cross, axis=1)
    total = area2.sum()
    if not total > 0:
        raise ValueError("the mesh has zero surface area")
    which = rng.choice(len(t), size=n, p=area2 / total)
    r1 = np.sqrt(rng.random(n))
    r2 = rng.random(n)
    w_a, w_b, w_c = 1.0 - r1, r1 * (1.0 - r2), r1 * r2
    pts = w_a[:, None] * a[which] + w_b[:, None] * b[which] + w_c[:, None] * c[which]
    if tri_normals is None:
        with np.errstate(invalid="ignore", divide="ignore"):
            tri_normals = cross / area2[:, None]
    nrm = np.nan_to_num(np.asarray(tri_normals)[which])
    return pts, nrm


# ----------------------------------------------------------------------------- OCP helpers


def _bbox(solid) -> Tuple[float, np.ndarray]:
    from OCP.Bnd import Bnd_Box
    from OCP.BRepBndLib import BRepBndLib

    box = Bnd_Box()
    BRepBndLib.AddOptimal_s(solid, box, False, False)
    if box.IsVoid():
        return 0.0, np.zeros(3)
    lo, hi = np.array(box.CornerMin().Coord()), np.array(box.CornerMax().Coord())
    return float((hi - lo).max()) / 2.0, (lo + hi) / 2.0


def _tessellate(solid, deflection: float, angular: float) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices (V, 3), triangles (T, 3) wound outward, and unit triangle normals (T, 3)."""
    from OCP.BRep import BRep_Tool
    from OCP.BRepMesh import BRepMesh_IncrementalMesh
    from OCP.TopAbs import TopAbs_FACE, TopAbs_REVERSED
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopLoc import TopLoc_Location
    from OCP.TopoDS import TopoDS

    mesher = BRepMesh_IncrementalMesh(solid, deflection, False, angular, False)
    mesher.Perform()
    verts: List[np.ndarray] = []
    tris: List[np.ndarray] = []
    offset = 0
    explorer = TopExp_Explorer(solid, TopAbs_FACE)
    while explorer.More():
        face = TopoDS.Face(explorer.Current())
        explorer.Next()
        loc = TopLoc_Location()
        tri = BRep_Tool.Triangulation_s(face, loc)
        if tri is None or tri.NbTriangles() == 0:
            continue
        trsf = loc.Transformation()
        nodes = np.array([tri.Node(i).Transformed(trsf).Coord() for i in range(1, tri.NbNodes() + 1)])
        idx = np.array([tri.Triangle(i).Get() for i in range(1, tri.NbTriangles() + 1)], dtype=np.int64) - 1
        if face.Orientation() == TopAbs_REVERSED:
            idx = idx[:, [0, 2, 1]]
        verts.append(nodes)
        tris.append(idx + offset)
        offset += len(nodes)
    if not tris:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros((0, 3))
    v = np.concatenate(verts)
    t = np.concatenate(tris)
    cross = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    length = np.linalg.norm(cross, axis=1, keepdims=True)
    normals = np.divide(cross, length, out=np.zeros_like(cross), where=length > 0)
    return v, t, normals


def _face_normals(edge, face, params: np.ndarray) -> List[Optional[np.ndarray]]:
    """Outward unit normals of ``face`` at the edge's parameters (None where undefined)."""
    from OCP.BRepAdaptor import BRepAdaptor_Curve2d, BRepAdaptor_Surface
    from OCP.BRepLProp import BRepLProp_SLProps
    from OCP.TopAbs import TopAbs_REVERSED

    surface = BRepAdaptor_Surface(face, True)
    flip = -1.0 if face.Orientation() == TopAbs_REVERSED else 1.0
    try:
        pcurve = BRepAdaptor_Curve2d(edge, face)
        uvs = [pcurve.Value(float(t)).Coord() for t in params]
    except Exception:  # no curve on this face (imperfect STEP data): project the 3D points
        uvs = _project_uv(edge, face, params)
    out: List[Optional[np.ndarray]] = []
    for uv in uvs:
        if uv is None:
            out.append(None)
            continue
        props = BRepLProp_SLProps(surface, uv[0], uv[1], 1, 1e-9)
        if not props.IsNormalDefined():
            out.append(None)
            continue
        n = props.Normal()
        out.append(flip * np.array([n.X(), n.Y(), n.Z()]))
    return out


def _project_uv(edge, face, params: np.ndarray) -> List[Optional[Tuple[float, float]]]:
    """Surface parameters of the edge's points, by projection (None where it fails)."""
    from OCP.BRep import BRep_Tool
    from OCP.BRepAdaptor import BRepAdaptor_Curve
    from OCP.GeomAPI import GeomAPI_ProjectPointOnSurf
    from OCP.TopLoc import TopLoc_Location

    curve = BRepAdaptor_Curve(edge)
    loc = TopLoc_Location()
    surf = BRep_Tool.Surface_s(face, loc)
    inverse = loc.Transformation().Inverted()
    out: List[Optional[Tuple[float, float]]] = []
    for t in params:
        try:
            proj = GeomAPI_ProjectPointOnSurf(curve.Value(float(t)).Transformed(inverse), surf)
            out.append(proj.LowerDistanceParameters() if proj.NbPoints() > 0 else None)
        except Exception:
            out.append(None)
    return out


def _edge_kind(curve) -> str:
    from OCP.GeomAbs import GeomAbs_Circle, GeomAbs_Ellipse, GeomAbs_Line

    kind = curve.GetType()
    if kind == GeomAbs_Line:
        return "line"
    if kind == GeomAbs_Circle:
        span = curve.LastParameter() - curve.FirstParameter()
        return "circle" if span >= 2.0 * math.pi - 1e-6 else "arc"
    if kind == GeomAbs_Ellipse:
        return "ellipse"
    return "bspline"  # B-spline, Bezier, offset and other free-form curves


def _face_types(solid) -> dict:
    """How many faces of each surface type (:data:`FACE_TYPES`) the shape has."""
    from OCP.BRepAdaptor import BRepAdaptor_Surface
    from OCP import GeomAbs
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS
    from OCP.collections import IndexedMap_TopoDS_Shape_TopTools_ShapeMapHasher as ShapeMap

    names = {GeomAbs.GeomAbs_Plane: "plane", GeomAbs.GeomAbs_Cylinder: "cylinder", GeomAbs.GeomAbs_Cone: "cone",
             GeomAbs.GeomAbs_Sphere: "sphere", GeomAbs.GeomAbs_Torus: "torus",
             GeomAbs.GeomAbs_BSplineSurface: "bspline", GeomAbs.GeomAbs_BezierSurface: "bspline",
             GeomAbs.GeomAbs_SurfaceOfRevolution: "revolution", GeomAbs.GeomAbs_SurfaceOfExtrusion: "extrusion"}
    faces = ShapeMap()
    TopExp.MapShapes_s(solid, TopAbs_FACE, faces)
    counts = dict.fromkeys(FACE_TYPES, 0)
    for i in range(1, faces.Extent() + 1):
        kind = BRepAdaptor_Surface(TopoDS.Face(faces.FindKey(i)), False).GetType()
        counts[names.get(kind, "other")] += 1
    return counts


def _sharp_edges(solid, sharp_angle: float, n_samples: int) -> Tuple[list, dict, int]:
    """(edge, kind) of every sharp edge, in the shape's deterministic edge order; the rejected
    edges counted by reason (:data:`REJECT_REASONS`); how many tangent ones turn by more than
    :data:`SHALLOW_ANGLE` somewhere (a lower ``sharp_angle`` would keep those)."""
    from OCP.BRep import BRep_Tool
    from OCP.BRepAdaptor import BRepAdaptor_Curve
    from OCP.collections import IndexedDataMap_TopoDS_Shape_List_TopoDS_Shape_TopTools_ShapeMapHasher as EdgeFaces
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE
    from OCP.TopExp import TopExp
    from OCP.TopoDS import TopoDS

    cos_limit = math.cos(math.radians(sharp_angle))
    cos_shallow = math.cos(math.radians(SHALLOW_ANGLE))
    rejected = dict.fromkeys(REJECT_REASONS, 0)
    shallow = 0
    edge_faces = EdgeFaces()
    TopExp.MapShapesAndAncestors_s(solid, TopAbs_EDGE, TopAbs_FACE, edge_faces)
    result = []
    for i in range(1, edge_faces.Extent() + 1):
        edge = TopoDS.Edge(edge_faces.FindKey(i))
        if BRep_Tool.Degenerated_s(edge) or not BRep_Tool.IsGeometric_s(edge):
            rejected["degenerate"] += 1
            continue
        faces = []
        for f in edge_faces.FindFromIndex(i):
            face = TopoDS.Face(f)
            if not any(face.IsSame(g) for g in faces):
                faces.append(face)
        if any(BRep_Tool.IsClosed_s(edge, face) for face in faces):
            rejected["seam"] += 1
            continue  # a seam: the same periodic face on both sides
        curve = BRepAdaptor_Curve(edge)
        if len(faces) == 2:
            t0, t1 = curve.FirstParameter(), curve.LastParameter()
            params = t0 + (np.arange(n_samples) + 0.5) / n_samples * (t1 - t0)
            n0 = _face_normals(edge, faces[0], params)
            n1 = _face_normals(edge, faces[1], params)
            cosines = [float(a @ b) for a, b in zip(n0, n1) if a is not None and b is not None]
            if not cosines:
                rejected["other"] += 1
                continue  # no normal defined anywhere along it
            if min(cosines) >= cos_limit:
                rejected["tangent"] += 1
                shallow += min(cosines) < cos_shallow
                continue  # tangent (or smooth) along the whole edge
        elif len(faces) < 1:
            rejected["other"] += 1
            continue
        # one face (a free boundary of an open shell) or more than two (non-manifold): sharp
        result.append((edge, _edge_kind(curve)))
    return result, rejected, int(shallow)


def _sample_edge(edge, spacing: float) -> Optional[np.ndarray]:
    """Points along an edge at most ``spacing`` apart, uniform in arc length, both ends kept."""
    from OCP.BRepAdaptor import BRepAdaptor_Curve
    from OCP.GCPnts import GCPnts_AbscissaPoint, GCPnts_UniformAbscissa
    from OCP.GeomAbs import GeomAbs_Circle, GeomAbs_Line

    curve = BRepAdaptor_Curve(edge)
    t0, t1 = curve.FirstParameter(), curve.LastParameter()
    length = GCPnts_AbscissaPoint.Length_s(curve)
    if not length > 0:
        return None
    n = max(2, int(math.ceil(length / spacing)) + 1)
    if curve.GetType() in (GeomAbs_Line, GeomAbs_Circle):
        params = np.linspace(t0, t1, n)  # uniform in parameter = uniform in arc length
    else:
        ua = GCPnts_UniformAbscissa(curve, n, t0, t1, -1.0)
        if ua.IsDone() and ua.NbPoints() == n:
            params = np.array([ua.Parameter(i) for i in range(1, n + 1)])
        else:
            params = None
    if params is None:  # fall back: dense parameter samples resampled by arc length
        from ..metrics import resample

        dense = np.array([curve.Value(float(t)).Coord() for t in np.linspace(t0, t1, 8 * n)])
        return resample(dense, spacing)
    return np.array([curve.Value(float(t)).Coord() for t in params])
