"""Parametric feature curves: lines, circles, arcs and B-splines (paper Sec. 3.3).

A :class:`Curve` is a small immutable object that evaluates itself, in the style of
``scipy.interpolate.BSpline``: ``kind`` names the primitive, ``params`` holds its numbers
(NumPy arrays / floats), ``closed`` says whether it returns to its start.

Parameters by kind:

- ``"line"``: ``start`` (3,), ``end`` (3,).
- ``"circle"`` / ``"arc"``: ``center`` (3,), ``normal`` (3,) unit, ``x_axis`` (3,) unit and
  orthogonal to the normal, ``radius`` float, ``angles`` (2,) = [theta0, theta1] with
  ``point(theta) = center + radius * (cos(theta) x_axis + sin(theta) (normal x x_axis))``;
  a circle spans theta1 = theta0 + 2 pi, an arc less.
- ``"bspline"``: ``degree`` int, ``knots`` (n + degree + 1,), ``control_points`` (n, 3);
  evaluated on [knots[degree], knots[n]]. A closed (periodic) spline repeats its first
  ``degree`` control points at the end, so the plain B-spline formula evaluates it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Dict

import numpy as np
from scipy.interpolate import BSpline

__all__ = ["Curve", "KINDS"]

KINDS = ("line", "circle", "arc", "bspline")
# Dense parameter samples per B-spline control point, for arc length and arc-length sampling.
_BSPLINE_DENSITY = 24


def _vec(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (3,):
        a = a.reshape(-1)
    if a.shape != (3,) or not all(math.isfinite(v) for v in a.tolist()):
        raise ValueError(f"Curve parameter {name!r} must be a finite 3-vector, got {x!r}")
    return a


def _unit(x, name: str) -> np.ndarray:
    a = _vec(x, name)
    v0, v1, v2 = a.tolist()
    n = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    if not n > 0:
        raise ValueError(f"Curve parameter {name!r} must be non-zero")
    return a / n


@dataclass(frozen=True, eq=False)
class Curve:
    """One parametric feature curve; build it with :meth:`line`, :meth:`circle`, :meth:`arc`,
    :meth:`bspline` or :meth:`from_dict` (the constructor checks and normalises ``params``)."""

    kind: str
    params: Dict[str, Any]
    closed: bool = False
    _cache: Dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"Curve kind must be one of {KINDS}, got {self.kind!r}")
        p = dict(self.params)
        if self.kind == "line":
            p = {"start": _vec(p.get("start"), "start"), "end": _vec(p.get("end"), "end")}
            closed = False
        elif self.kind in ("circle", "arc"):
            normal = _unit(p.get("normal"), "normal")
            x_axis = _vec(p.get("x_axis"), "x_axis")
            x_axis = x_axis - normal * float(x_axis @ normal)  # make it exactly orthogonal
            x_axis = _unit(x_axis, "x_axis (orthogonal to normal)")
            radius = float(p.get("radius", np.nan))
            if not (math.isfinite(radius) and radius > 0):
                raise ValueError(f"Curve radius must be finite and positive, got {p.get('radius')!r}")
            angles = np.asarray(p.get("angles"), dtype=np.float64).reshape(-1)
            a01 = angles.tolist()
            if len(a01) != 2 or not (math.isfinite(a01[0]) and math.isfinite(a01[1])):
                raise ValueError(f"Curve angles must be two finite numbers, got {p.get('angles')!r}")
            if self.kind == "circle":
                angles = np.array([a01[0], a01[0] + 2.0 * np.pi])
            elif not abs(a01[1] - a01[0]) < 2.0 * np.pi + 1e-9:
                raise ValueError(f"arc angle range must be below 2 pi, got {a01}")
            p = {"center": _vec(p.get("center"), "center"), "normal": normal, "x_axis": x_axis,
                 "radius": radius, "angles": angles}
            closed = self.kind == "circle"
        else:
            k = int(p.get("degree", -1))
            t = np.asarray(p.get("knots"), dtype=np.float64).reshape(-1)
            c = np.asarray(p.get("control_points"), dtype=np.float64)
            if k < 1 or c.ndim != 2 or c.shape[1] != 3 or len(c) < k + 1:
                raise ValueError(
                    f"bspline needs degree >= 1 and at least degree + 1 control points (n, 3); "
                    f"got degree {k}, control points of shape {c.shape}"
                )
            if len(t) != len(c) + k + 1 or np.any(np.diff(t) < 0) or not t[len(c)] > t[k]:
                raise ValueError("bspline knots must be non-decreasing, len(control_points) + degree + 1 long")
            if not (np.all(np.isfinite(t)) and np.all(np.isfinite(c))):
                raise ValueError("bspline knots and control points must be finite")
            p = {"degree": k, "knots": t, "control_points": c}
            closed = bool(self.closed)
        object.__setattr__(self, "params", p)
        object.__setattr__(self, "closed", closed)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def _trusted(cls, kind: str, params: Dict[str, Any], closed: bool = False) -> "Curve":
        """A curve from parameters already in the form the checks produce (float64 arrays,
        unit and orthogonal ``normal`` / ``x_axis``, float ``radius``, (2,) ``angles``,
        ``closed`` as the kind implies) - the fitting code's own results, hundreds per part.
        Skips the checks; everything from outside goes through the constructor."""
        c = object.__new__(cls)
        object.__setattr__(c, "kind", kind)
        object.__setattr__(c, "params", params)
        object.__setattr__(c, "closed", closed)
        object.__setattr__(c, "_cache", {})
        return c

    @classmethod
    def line(cls, start, end) -> "Curve":
        return cls("line", {"start": start, "end": end})

    @classmethod
    def circle(cls, center, normal, radius: float, x_axis, theta0: float = 0.0) -> "Curve":
        return cls("circle", {"center": center, "normal": normal, "radius": radius, "x_axis": x_axis,
                              "angles": [theta0, theta0 + 2 * np.pi]})

    @classmethod
    def arc(cls, center, normal, radius: float, x_axis, theta0: float, theta1: float) -> "Curve":
        return cls("arc", {"center": center, "normal": normal, "radius": radius, "x_axis": x_axis,
                           "angles": [theta0, theta1]})

    @classmethod
    def bspline(cls, degree: int, knots, control_points, closed: bool = False) -> "Curve":
        return cls("bspline", {"degree": degree, "knots": knots, "control_points": control_points}, closed)

    # ------------------------------------------------------------------ evaluation
    def _eval(self, u: np.ndarray) -> np.ndarray:
        """Points at normalised parameters u in [0, 1] (not arc length for B-splines)."""
        p = self.params
        if self.kind == "line":
            return p["start"] + u[:, None] * (p["end"] - p["start"])
        if self.kind in ("circle", "arc"):
            th = p["angles"][0] + u * (p["angles"][1] - p["angles"][0])
            y_axis = np.cross(p["normal"], p["x_axis"])
            return p["center"] + p["radius"] * (np.cos(th)[:, None] * p["x_axis"] + np.sin(th)[:, None] * y_axis)
        k, t, c = p["degree"], p["knots"], p["control_points"]
        lo, hi = t[k], t[len(c)]
        return BSpline(t, c, k, extrapolate=False)(np.clip(lo + u * (hi - lo), lo, hi))

    def _dense(self) -> tuple[np.ndarray, np.ndarray]:
        """B-spline only: dense points and their cumulative arc length (cached)."""
        if "dense" not in self._cache:
            n = max(64, _BSPLINE_DENSITY * len(self.params["control_points"]))
            pts = self._eval(np.linspace(0.0, 1.0, n))
            s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
            self._cache["dense"] = (pts, s)
        return self._cache["dense"]

    @property
    def length(self) -> float:
        """Arc length (exact for lines and arcs, dense-polyline for B-splines)."""
        p = self.params
        if self.kind == "line":
            return float(np.linalg.norm(p["end"] - p["start"]))
        if self.kind in ("circle", "arc"):
            return float(p["radius"] * abs(p["angles"][1] - p["angles"][0]))
        return float(self._dense()[1][-1])

    @property
    def start(self) -> np.ndarray:
        return self._eval(np.zeros(1))[0]

    @property
    def end(self) -> np.ndarray:
        return self._eval(np.ones(1))[0]

    def sample(self, n: int) -> np.ndarray:
        """``n`` >= 2 points equally spaced along the arc length, (n, 3).

        Closed curves repeat the first point last (exactly), open ones end on their end point.
        """
        n = int(n)
        if n < 2:
            raise ValueError(f"Curve.sample needs n >= 2, got {n}")
        u = np.linspace(0.0, 1.0, n)
        if self.kind != "bspline":
            out = self._eval(u)
        else:
            pts, s = self._dense()
            if s[-1] > 0:
                target = u * s[-1]
                idx = np.clip(np.searchsorted(s, target, side="right") - 1, 0, len(s) - 2)
                seg = s[idx + 1] - s[idx]
                frac = np.divide(target - s[idx], seg, out=np.zeros(n), where=seg > 0)
                out = pts[idx] + frac[:, None] * (pts[idx + 1] - pts[idx])
            else:
                out = np.repeat(pts[:1], n, axis=0)
            out[0], out[-1] = pts[0], pts[-1]
        if self.closed:
            out[-1] = out[0]
        return out

    def sample_spacing(self, spacing: float) -> np.ndarray:
        """Samples no more than ``spacing`` apart along the curve (at least 2)."""
        if not spacing > 0:
            raise ValueError(f"spacing must be positive, got {spacing!r}")
        return self.sample(max(2, int(np.ceil(self.length / spacing)) + 1))

    def transformed(self, fn_point, scale: float) -> "Curve":
        """This curve under the similarity ``x -> fn_point(x)`` that scales lengths by ``scale``.

        Used to map curves between the grid frame and a user's frame
        (e.g. ``curve.transformed(norm.to_input, 1 / norm.scale)``).
        """
        p = self.params
        if self.kind == "line":
            return Curve.line(fn_point(p["start"]), fn_point(p["end"]))
        if self.kind in ("circle", "arc"):
            q = dict(p, center=fn_point(p["center"]), radius=p["radius"] * scale)
            return Curve(self.kind, q)
        return Curve.bspline(p["degree"], p["knots"], fn_point(p["control_points"]), self.closed)

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict:
        """JSON-ready dict ``{"kind", "closed", "params"}`` (lists and floats only)."""
        params = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.params.items()}
        return {"kind": self.kind, "closed": bool(self.closed), "params": params}

    @classmethod
    def from_dict(cls, d: dict) -> "Curve":
        """Inverse of :meth:`to_dict`; raises ``ValueError`` on a malformed record."""
        if not isinstance(d, dict) or "kind" not in d or not isinstance(d.get("params"), dict):
            raise ValueError(f"a curve record needs 'kind' and a 'params' object, got {d!r:.200}")
        try:
            return cls(str(d["kind"]), d["params"], bool(d.get("closed", False)))
        except (TypeError, KeyError) as exc:
            raise ValueError(f"malformed {d.get('kind')!r} curve record: {exc}") from None

    def __repr__(self) -> str:
        return f"Curve({self.kind!r}, closed={self.closed}, length={self.length:.4g})"
