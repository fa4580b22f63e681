"""Real third-party part designs as training data: the ``bd_warehouse`` parts collection.

``warehouse_shape(seed)`` draws one standard part from `bd_warehouse
<https://github.com/gumyr/bd_warehouse>`_ (parametric build123d models of ISO/DIN/ASME parts:
screws, nuts, washers, bearings, ASME B16.5 flanges, pipes, involute gears, sprockets, DIN 471/472
snap rings, DIN 6885 keys, OpenBuilds hardware) with a size/type from that package's own
catalogue, stands it on one of its axes like the synthetic parts, and labels it with the same
ground-truth rule (:mod:`nervecore.data.brep`). Threads are always the package's ``simple=True``
cylinders: real helical threads are heavy to tessellate and their crests are not the feature
curves wanted.

Everything is drawn from ``numpy.random.default_rng([seed, variation])``: a part the package
cannot build for the drawn size, an invalid result, one too big to label (more than
:data:`MAX_FACES` faces, a deterministic limit, not a time-out) or one without a sharp edge moves
on to the next variation; after :data:`MAX_VARIATIONS` failures a seed falls back to an ISO 7089
M8 washer. So a seed always gives a part and always the same one.

bd_warehouse is optional (``pip install 'nervecore[parts]'``) and imported inside functions.
"""

from __future__ import annotations

import csv
import functools
import inspect
import math
import time
from typing import Callable, Dict, List, Optional, Tuple, get_args

import numpy as np

from .brep import BRepOptions, require_ocp, shape_from_brep
from .shape import Shape

__all__ = ["warehouse_shape", "CATEGORIES", "require_warehouse"]

#: Part categories and how often each is drawn (family ``warehouse-<category>``).
CATEGORIES = {
    "screw": 0.20,
    "nut": 0.13,
    "washer": 0.09,
    "bearing": 0.08,
    "flange": 0.12,
    "pipe": 0.05,
    "gear": 0.13,
    "ring": 0.07,
    "hardware": 0.13,
}

MAX_VARIATIONS = 12
#: Parts with more faces than this are skipped (next variation), a deterministic guard against
#: parts too big to label quickly (the catalogue's largest, 60-tooth gears, have about 400).
MAX_FACES = 3000


class _Skip(Exception):
    """A drawn part that cannot be used; the caller tries the next variation."""


def require_warehouse():
    """Import bd_warehouse or raise an ImportError that says how to install it."""
    try:
        import bd_warehouse  # noqa: F401
    except ImportError as exc:
        raise ImportError(
            "the warehouse source needs the bd_warehouse parts library (build123d); install it with "
            "pip install 'nervecore[parts]'"
        ) from exc
    return bd_warehouse


def warehouse_shape(seed: int, n_points: int = 32768, options: Optional[BRepOptions] = None,
                    category: Optional[str] = None) -> Shape:
    """One standard part: points (n_points, 3) float32, sharp curves, kinds, normals, transform.

    Deterministic per ``seed`` (and ``category``, which forces one of :data:`CATEGORIES`; the
    draw still consumes the same random numbers). ``options`` overrides the ground-truth
    settings; its ``n_points`` is replaced by ``n_points``.
    """
    from .synthetic import _check_seed, _orient

    require_ocp()
    require_warehouse()
    seed = _check_seed(seed)
    if category is not None and category not in CATEGORIES:
        raise ValueError(f"unknown category {category!r}; known: {', '.join(CATEGORIES)}")
    opts = BRepOptions() if options is None else options
    if opts.n_points != n_points:
        opts = BRepOptions(**{**opts.__dict__, "n_points": int(n_points)})
    start = time.perf_counter()
    names = list(CATEGORIES)
    weights = np.array([CATEGORIES[n] for n in names])
    weights = weights / weights.sum()
    skipped: List[str] = []
    for variation in range(MAX_VARIATIONS):
        rng = np.random.default_rng([seed, variation])
        drawn = names[int(rng.choice(len(names), p=weights))]
        drawn = category or drawn
        try:
            part, desc = _draw(drawn, rng)
            solid = _orient(part, rng)
            _check_part(solid)
            shape = shape_from_brep(solid, seed=_sample_seed(seed, variation), options=opts,
                                    name=f"warehouse_{seed:07d}",
                                    meta=_meta(seed, drawn, desc, variation))
            if shape.num_curves == 0:
                raise _Skip("no sharp edges")
        except Exception as exc:  # noqa: BLE001 - any failure of a drawn part: the next variation
            if isinstance(exc, (KeyboardInterrupt, SystemExit, ImportError, MemoryError)):
                raise
            skipped.append(f"{drawn}: {type(exc).__name__}: {exc}"[:200])
            continue
        shape.meta["skipped"] = skipped
        shape.meta["seconds"] = round(time.perf_counter() - start, 4)
        return shape
    part, desc = _fallback()
    shape = shape_from_brep(part, seed=_sample_seed(seed, 0), options=opts, name=f"warehouse_{seed:07d}",
                            meta=_meta(seed, "washer", desc, -1))
    shape.meta["skipped"] = skipped
    shape.meta["seconds"] = round(time.perf_counter() - start, 4)
    return shape


def _meta(seed: int, category: str, desc: str, variation: int) -> dict:
    return {"source": "warehouse", "family": f"warehouse-{category}", "part": desc, "seed": seed,
            "variation": variation}


def _sample_seed(seed: int, variation: int) -> int:
    return int(np.random.SeedSequence([seed, max(variation, 0), 2]).generate_state(1)[0])


def _draw(category: str, rng: np.random.Generator) -> Tuple[object, str]:
    """(TopoDS shape, description) of a random part of ``category``."""
    makers = _makers()[category]
    maker = makers[int(rng.integers(len(makers)))]
    part, desc = maker(rng)
    shape = getattr(part, "wrapped", part)
    if shape is None or shape.IsNull():
        raise _Skip(f"{desc}: empty shape")
    return shape, desc


def _check_part(shape) -> None:
    """At least one solid, valid, positive volume, not too many faces."""
    from OCP.BRepCheck import BRepCheck_Analyzer
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps
    from OCP.TopAbs import TopAbs_FACE, TopAbs_SOLID

    if _count(shape, TopAbs_SOLID) < 1:
        raise _Skip("no solid")
    faces = _count(shape, TopAbs_FACE)
    if faces > MAX_FACES:
        raise _Skip(f"{faces} faces (more than {MAX_FACES})")
    if not BRepCheck_Analyzer(shape).IsValid():
        raise _Skip("invalid shape")
    props = GProp_GProps()
    BRepGProp.VolumeProperties_s(shape, props)
    if not props.Mass() > 0:
        raise _Skip("zero volume")


def _count(shape, kind) -> int:
    from OCP.TopExp import TopExp_Explorer

    n, explorer = 0, TopExp_Explorer(shape, kind)
    while explorer.More():
        n += 1
        explorer.Next()
    return n


def _fallback() -> Tuple[object, str]:
    from bd_warehouse.fastener import PlainWasher

    return PlainWasher("M8", "iso7089").wrapped, "PlainWasher iso7089 M8"


def _choice(rng: np.random.Generator, items):
    items = list(items)
    if not items:
        raise _Skip("empty catalogue")
    return items[int(rng.integers(len(items)))]


def _kwargs(cls) -> dict:
    """``simple=True`` where the class has it (threads as plain cylinders)."""
    return {"simple": True} if "simple" in inspect.signature(cls.__init__).parameters else {}


def _catalogue(cls, rng: np.random.Generator) -> Tuple[str, str]:
    """A (type, size) from a class's own ``types()``/``sizes(type)`` catalogue."""
    kind = _choice(rng, sorted(cls.types()))
    return kind, _choice(rng, cls.sizes(kind))


# ----------------------------------------------------------------------------- fasteners


def _screw_diameter(size: str) -> float:
    from bd_warehouse.fastener import decode_imperial_size

    head = size.split("-")[0]
    if head.startswith("M"):
        return float(head[1:])
    return float(decode_imperial_size(size)[0])


def _screw(cls):
    def make(rng):
        from bd_warehouse.fastener import Screw

        kind, size = _catalogue(cls, rng)
        d = _screw_diameter(size)
        lengths = sorted(set(Screw.nominal_length_range.get(kind, [])))
        fit = [x for x in lengths if 1.5 * d <= x <= 8 * d]
        if not fit:  # the nominal list misses this size: its nearest lengths
            fit = sorted(lengths, key=lambda x: abs(x - 3 * d))[:3] or [3 * d]
        length = float(_choice(rng, fit))
        return cls(size, length, kind, **_kwargs(cls)), f"{cls.__name__} {kind} {size} x {length:g}"

    return make


def _nut(cls):
    def make(rng):
        kind, size = _catalogue(cls, rng)
        return cls(size, kind, **_kwargs(cls)), f"{cls.__name__} {kind} {size}"

    return make


_washer = _nut


# ----------------------------------------------------------------------------- bearings, flanges, pipes


def _bearing(cls):
    def make(rng):
        kind, size = _catalogue(cls, rng)
        return cls(size, kind), f"{cls.__name__} {kind} {size}"

    return make


@functools.lru_cache(maxsize=None)
def _flange_catalogue() -> Tuple[Tuple[str, int, str], ...]:
    """(nps, class, face type) for which the package has ASME B16.5 data."""
    from bd_warehouse.flange import Flange, FaceType, FlangeClass, Nps

    out = []
    for cls_ in get_args(FlangeClass):
        for nps in get_args(Nps):
            for face in get_args(FaceType):
                try:
                    Flange.get_flange_data(nps, cls_, face)
                    Flange.get_face_section_data(nps, cls_, face)
                except Exception:  # noqa: BLE001 - no data for this combination
                    continue
                out.append((nps, int(cls_), face))
    return tuple(out)


def _flange(cls):
    def make(rng):
        error = None
        for _ in range(8):  # some flange kinds lack a table column for some sizes: draw again
            nps, klass, face = _choice(rng, _flange_catalogue())
            try:
                if cls.__name__ == "LappedFlange":  # no face-type argument
                    return cls(nps, klass), f"{cls.__name__} NPS {nps} class {klass}"
                return cls(nps, klass, face), f"{cls.__name__} NPS {nps} class {klass} {face}"
            except ValueError as exc:
                if "unavailable" not in str(exc):
                    raise
                error = exc
        raise _Skip(f"{cls.__name__}: {error}")

    return make


@functools.lru_cache(maxsize=None)
def _pipe_catalogue() -> Tuple[Tuple[str, str, str, float], ...]:
    """(nps, material, identifier, outside diameter in mm) rows of the package's pipe table whose
    size and material the package can build (0.4.0's table also lists sizes its ``Pipe`` refuses
    and iron, pvc and steel pipes whose material it cannot resolve)."""
    import importlib.resources

    import bd_warehouse
    from bd_warehouse.pipe import Nps, resolve_material

    usable = {}
    rows = []
    with importlib.resources.files(bd_warehouse).joinpath("pipe.csv").open("r", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        next(reader, None)
        for row in reader:
            if len(row) != 5:
                continue
            if row[1] not in usable:
                try:
                    resolve_material(row[1])
                    usable[row[1]] = True
                except ValueError:
                    usable[row[1]] = False
            if usable[row[1]] and row[0] in get_args(Nps):
                rows.append((row[0], row[1], row[2], float(row[3]) * 25.4))
    return tuple(rows)


def _pipe(rng):
    """A standard pipe along a straight run, a 45/90/180-degree long-radius bend or an S-bend."""
    from bd_warehouse.pipe import Pipe
    from build123d import Edge, FilletPolyline

    nps, material, ident, od = _choice(rng, _pipe_catalogue())
    shape = _choice(rng, ["straight", "elbow90", "elbow45", "return", "offset"])
    bend = 1.5 * od  # long-radius elbow (ASME B16.9): centre-line radius 1.5 x OD
    leg = float(rng.uniform(0.5, 2.5)) * od
    if shape == "straight":
        path = Edge.make_line((0, 0, 0), (0, 0, float(rng.uniform(1.0, 4.0)) * od))
    else:
        lead = bend + leg
        if shape == "elbow90":
            pts = [(0, 0, 0), (0, 0, lead), (lead, 0, lead)]
        elif shape == "elbow45":
            a = math.radians(45)
            pts = [(0, 0, 0), (0, 0, lead), (lead * math.sin(a), 0, lead * (1 + math.cos(a)))]
        elif shape == "return":
            width = 2 * bend + float(rng.uniform(0.2, 1.0)) * od  # a straight piece between the bends
            pts = [(0, 0, 0), (0, 0, lead), (width, 0, lead), (width, 0, 0)]
        else:
            pts = [(0, 0, 0), (0, 0, lead), (2 * lead, 0, 2 * lead), (2 * lead, 0, 3 * lead)]
        path = FilletPolyline(*pts, radius=bend)
    return Pipe(nps, material, ident, path), f"Pipe NPS {nps} {material} {ident} {shape}"


# ----------------------------------------------------------------------------- gears

_MODULES = (0.5, 0.8, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0)  # ISO 54 first choice


def _bore(part, rng, diameter_max: float, thickness: float, desc: str):
    """Maybe cut a DIN 6885 keyed bore (or a plain one) through a part centred on the z axis."""
    from bd_warehouse.shaft_key import Keyway, ShaftKey
    from build123d import Cylinder

    fit = [d for d in ShaftKey.sizes() if d <= diameter_max]
    style = _choice(rng, ["none", "plain", "keyed", "keyed"]) if fit else "none"
    if style == "none":
        return part, desc
    d = float(_choice(rng, fit))
    part = part - Cylinder(d / 2, 3 * thickness)
    if style == "keyed":
        key = ShaftKey(int(d), 3 * thickness, "B")
        part = part - Keyway(key, "hub")
        return part, f"{desc}, bore {d:g} with DIN 6885 keyway"
    return part, f"{desc}, bore {d:g}"


def _spur(rng):
    from bd_warehouse.gear import SpurGear

    m = float(_choice(rng, _MODULES))
    z = int(rng.integers(12, 61))
    pa = float(_choice(rng, (20.0, 20.0, 14.5, 25.0)))
    t = round(float(rng.uniform(3, 10)) * m, 2)
    gear = SpurGear(m, z, pa, t)
    root = m * (z - 2.5) / 2
    return _bore(gear, rng, 0.6 * root, t, f"SpurGear m{m:g} z{z} pa{pa:g} b{t:g}")


def _helical(rng):
    from bd_warehouse.gear import HelicalGear

    m = float(_choice(rng, _MODULES))
    z = int(rng.integers(12, 41))
    beta = float(_choice(rng, (-30.0, -20.0, -15.0, 15.0, 20.0, 30.0)))
    t = round(float(rng.uniform(3, 8)) * m, 2)
    gear = HelicalGear(m, z, 20.0, beta, t)
    root = m * (z / math.cos(math.radians(beta)) - 2.5) / 2
    return _bore(gear, rng, 0.6 * root, t, f"HelicalGear m{m:g} z{z} beta{beta:g} b{t:g}")


def _rack(rng):
    from bd_warehouse.gear import RackGear

    m = float(_choice(rng, _MODULES))
    z = int(rng.integers(6, 25))
    t = round(float(rng.uniform(3, 10)) * m, 2)
    return RackGear(m, z, 20.0, t), f"RackGear m{m:g} z{z} b{t:g}"


#: ISO 606 / ANSI roller chains: (name, pitch, roller diameter, inner width) in mm.
_CHAINS = (("04B", 6.0, 4.0, 2.8), ("05B", 8.0, 5.0, 3.0), ("06B", 9.525, 6.35, 5.72),
           ("08B", 12.7, 8.51, 7.75), ("10B", 15.875, 10.16, 9.65), ("ANSI 25", 6.35, 3.30, 3.18),
           ("ANSI 35", 9.525, 5.08, 4.77), ("ANSI 40", 12.7, 7.92, 7.85), ("ANSI 50", 15.875, 10.16, 9.40),
           ("bicycle", 12.7, 7.9375, 3.3))


def _sprocket(rng):
    from bd_warehouse.sprocket import Sprocket

    name, pitch, roller, width = _choice(rng, _CHAINS)
    z = int(rng.integers(9, 49))
    thickness = round(0.9 * width, 2)
    pitch_d = pitch / math.sin(math.pi / z)
    root_d = pitch_d - roller
    bore = round(float(rng.uniform(0.15, 0.4)) * root_d, 1)
    bolts = int(_choice(rng, (0, 0, 3, 4, 5, 6)))
    kw = {}
    if bolts and root_d > 2.5 * bore:
        bcd = round(0.5 * (bore + 0.8 * root_d), 1)
        kw = {"bolt_circle_diameter": bcd, "num_mount_bolts": bolts,
              "mount_bolt_diameter": round(min(0.12 * root_d, 0.25 * (bcd - bore)), 1)}
    part = Sprocket(z, chain_pitch=pitch, roller_diameter=roller, thickness=thickness, bore_diameter=bore, **kw)
    return part, f"Sprocket {name} z{z} bore {bore:g}" + (f" {bolts} bolts" if kw else "")


# ----------------------------------------------------------------------------- rings, keys, hardware


def _snap_ring(cls):
    def make(rng):
        size = _choice(rng, list(cls.ring_data))
        return cls(size), f"{cls.__name__} {cls.standard} {size}"

    return make


def _shaft_key(rng):
    from bd_warehouse.shaft_key import ShaftKey

    d = int(_choice(rng, ShaftKey.sizes()))
    b = ShaftKey.parameters(d)["b"]
    length = float(round(float(rng.uniform(2.0, 8.0)) * b))
    form = _choice(rng, ("A", "B"))
    return ShaftKey(d, max(length, 2.0 * b), form), f"ShaftKey DIN 6885 form {form} d{d} x {max(length, 2.0 * b):g}"


def _bushing(rng):
    from bd_warehouse.bushing import HexFlangedEccentricBushing

    bore = float(_choice(rng, (3, 4, 5, 6, 8, 10, 12)))
    body = round(bore * float(rng.uniform(1.5, 2.5)), 1)
    ecc = round(float(rng.uniform(0.0, 0.9)) * (body - bore) / 2, 2)
    hex_size = round(body * float(rng.uniform(1.2, 1.6)), 1)
    length = round(body * float(rng.uniform(0.5, 2.0)), 1)
    flange = round(hex_size * float(rng.uniform(0.2, 0.5)), 1)
    part = HexFlangedEccentricBushing(bore, body, length, flange, hex_size, ecc)
    return part, f"HexFlangedEccentricBushing bore {bore:g} body {body:g} ecc {ecc:g}"


def _openbuilds(rng):
    """One of the OpenBuilds CNC machine parts (plates, brackets, spacers, rails, T-nuts, wheels).

    RouterSpindleMount is built whole: its ``parts="base"`` and ``"faceplate"`` fail in 0.4.0."""
    import bd_warehouse.open_builds as ob

    name = _choice(rng, ("AcmeAntiBacklashNutBlock8mm", "AluminumSpacer", "CBeamEndMount", "CBeamGantryPlate",
                         "CBeamGantryPlateXLarge", "CBeamRiserPlate", "CBeamLinearRail", "EccentricSpacer",
                         "FlexibleCoupler", "LBracket", "RouterSpindleMount", "ShimWasher", "SpacerBlock", "TNut",
                         "VSlotLinearRail", "XtremeSolidVWheel"))
    cls = getattr(ob, name)
    args: tuple = ()
    if name == "AluminumSpacer":
        args = (_choice(rng, ("3mm", "1/8in", "6mm", "1/4in", "9mm", "10mm", "13.2mm", "20mm", "35mm", "1-1/2in",
                              "40mm")),)
    elif name == "EccentricSpacer":
        args = (_choice(rng, ("6mm", "1/4in")),)
    elif name == "FlexibleCoupler":
        args = (_choice(rng, ("8mm", "1/4in")),)
    elif name == "ShimWasher":
        args = (_choice(rng, ("MiniVWheel", "10x5x1", "12x8x1", "SlotWasher", "FlatWasher")),)
    elif name == "CBeamLinearRail":
        args = (float(_choice(rng, (40, 60, 80, 100, 150))),)
    elif name == "VSlotLinearRail":
        args = (_choice(rng, ("20x20", "20x40", "20x60", "20x80", "40x40")), float(_choice(rng, (20, 40, 60, 80, 120))))
    return cls(*args), f"OpenBuilds {name}" + (f" {' '.join(str(a) for a in args)}" if args else "")


@functools.lru_cache(maxsize=None)
def _makers() -> Dict[str, Tuple[Callable, ...]]:
    """Category -> part makers (built on first use: the classes live in bd_warehouse)."""
    from bd_warehouse import bearing as br
    from bd_warehouse import fastener as fa
    from bd_warehouse import flange as fl
    from bd_warehouse import retaining_ring as rr

    screws = [fa.SocketHeadCapScrew, fa.HexHeadScrew, fa.HexHeadWithFlangeScrew, fa.ButtonHeadScrew,
              fa.ButtonHeadWithCollarScrew, fa.CheeseHeadScrew, fa.CounterSunkScrew, fa.PanHeadScrew,
              fa.PanHeadWithCollarScrew, fa.RaisedCheeseHeadScrew, fa.RaisedCounterSunkOvalHeadScrew,
              fa.SetScrew, fa.ShoulderScrew, fa.LowProfileScrew]
    nuts = [fa.HexNut, fa.HexNutWithFlange, fa.UnchamferedHexagonNut, fa.SquareNut, fa.DomedCapNut, fa.HeatSetNut]
    washers = [fa.PlainWasher, fa.ChamferedWasher, fa.CheeseHeadWasher, fa.InternalToothLockWasher]
    # The open deep-groove ball bearing is left out: its races are rounded all round (tangent
    # edges only), so it has no sharp edge at all.
    bearings = [br.SingleRowCappedDeepGrooveBallBearing,
                br.SingleRowAngularContactBallBearing, br.SingleRowCylindricalRollerBearing,
                br.SingleRowTaperedRollerBearing]
    flanges = [fl.BlindFlange, fl.SlipOnFlange, fl.WeldNeckFlange, fl.SocketWeldFlange, fl.LappedFlange]
    return {
        "screw": [_screw(c) for c in screws],
        "nut": [_nut(c) for c in nuts],
        "washer": [_washer(c) for c in washers],
        "bearing": [_bearing(c) for c in bearings],
        "flange": [_flange(c) for c in flanges],
        "pipe": [_pipe],
        "gear": [_spur, _spur, _helical, _rack, _sprocket],
        "ring": [_snap_ring(rr.ExternalSnapRing), _snap_ring(rr.InternalSnapRing), _shaft_key],
        "hardware": [_openbuilds, _openbuilds, _openbuilds, _bushing],
    }

