"""Memoised line / arc tests on the vertex ranges of one chain (the segmentation's hot path).

Splitting a chain into primitives asks again and again whether the vertices a..b fit a line
or an arc within tolerance: the greedy growth's doubling and bisection probes, then the
merging of neighbours, the search for hidden lines and the moving of cuts, which revisit
many of the same ranges. :class:`ChainFits` answers each range once and remembers it.
(Answering many ranges in one vectorised batch was measured too: on the tens-of-vertices
chains of a CAD part it costs more than the single tests it replaces.)
"""

from __future__ import annotations

import math
from typing import Dict, List, Optional, Tuple

import numpy as np

from .arcs import arc_fit, flat_arc, with_arrays
from .fit import Fit
from .lines import SMALL_LINE, line_ok_array, line_ok_floats, line_samples

__all__ = ["ChainFits"]

_UNTESTED = object()  # a range the arc memo has no answer for yet


class ChainFits:
    """Line / arc tests on the ranges [a, b] of one chain's vertices ``pts``, each computed once.

    The tests are :func:`nervecore.fitting.lines.line_ok` and
    :func:`nervecore.fitting.arcs.arc_fit` with tolerances ``tol`` (RMS) and ``mx`` (every
    vertex); the line test reads a list copy of the chain's points (the same floats as the
    ranges' own ``tolist``: the same answers, without a slice to convert per test; a chain
    takes hundreds), and the arc fits are kept (accepted pieces are not refitted) with their
    3-vectors as float tuples inside the memo, handed out as arrays by :meth:`fit`.
    ``flat_turn_deg`` and ``mx`` define the flat-arc rule of
    :func:`nervecore.fitting.primitives.prim`.
    """

    def __init__(self, pts: np.ndarray, tol: float, mx: float, flat_turn_deg: float) -> None:
        self.pts, self.n = pts, len(pts)
        self.tol, self.mx = tol, mx
        self.flat_turn = math.radians(flat_turn_deg)
        self._rows: List[List[float]] = pts.tolist()
        self._line: Dict[Tuple[int, int], bool] = {}
        self._arc: Dict[Tuple[int, int], Optional[Fit]] = {}
        #: other per-chain results, keyed by what they depend on (e.g. a circle's centre)
        self.memo: Dict[tuple, object] = {}

    def no_primitive(self, a: int, b: int) -> None:
        """Record that pts[a..b] fit neither a line nor an arc (already tested by the caller
        with the same single tests, so the memo answers as they would)."""
        self._line[(a, b)] = False
        self._arc[(a, b)] = None

    def line(self, a: int, b: int) -> bool:
        """Do pts[a..b] fit the segment pts[a] -> pts[b]?"""
        key = (a, b)
        got = self._line.get(key)
        if got is None:
            got = self._line[key] = self._test_line(a, b)
        return got

    def _test_line(self, a: int, b: int) -> bool:
        """``line_ok(pts[a..b], tol, mx)`` (version "auto"), from the rows."""
        rows, n = self._rows, b - a + 1
        if n <= SMALL_LINE:
            return line_ok_floats(rows[a : b + 1], self.tol, self.mx)
        if not line_ok_floats([rows[i] for i in line_samples(a, n)], np.inf, self.mx):
            return False
        return line_ok_array(self.pts[a : b + 1], self.tol, self.mx)

    def arc_fit(self, a: int, b: int) -> Optional[Fit]:
        """The arc (or circle) fit of pts[a..b] through both ends, or None when it misses
        (its 3-vectors may be float tuples: see :meth:`fit`)."""
        key = (a, b)
        fit = self._arc.get(key, _UNTESTED)
        if fit is _UNTESTED:
            fit = arc_fit(self.pts[a : b + 1], self.tol, self.mx, arrays=False) if b - a >= 2 else None
            if fit is not None and fit.kind == "arc" and self._flat(fit.params) is False:
                fit = None  # too flat for an arc, bowing too far for a line
            self._arc[key] = fit
        return fit

    def fit(self, a: int, b: int) -> Optional[Fit]:
        """:meth:`arc_fit` with array parameters."""
        fit = self.arc_fit(a, b)
        return None if fit is None else with_arrays(fit)

    def arc(self, a: int, b: int) -> bool:
        """Do pts[a..b] fit an arc through pts[a] and pts[b] (or a circle back to pts[a])?"""
        return self.arc_fit(a, b) is not None

    def ok(self, kind: str, a: int, b: int) -> bool:
        return self.line(a, b) if kind == "line" else self.arc(a, b)

    def prim_kind(self, a: int, b: int) -> Optional[str]:
        """The kind :func:`nervecore.fitting.primitives.prim` picks for pts[a..b]: "line",
        "arc", "circle" or None; a flat arc (turning less than flat_turn, bowing less than
        mx) counts as a line."""
        if self.line(a, b):
            return "line"
        fit = self.arc_fit(a, b)
        if fit is None:
            return None
        if fit.kind != "arc":
            return fit.kind
        return "line" if self._flat(fit.params) else "arc"

    def _flat(self, params: dict) -> Optional[bool]:
        """:func:`nervecore.fitting.arcs.flat_arc` with this chain's mx and flat_turn."""
        return flat_arc(params, self.mx, self.flat_turn)

    def longest(self, kind: str, s: int, lo: int, step: int = 1) -> int:
        """A largest e (<= n - 1) with pts[s..e] passing the ``kind`` test: pts[s..e] passes
        and pts[s..e + 1] does not (or e is the chain's end). Assumes pts[s..lo] passes.

        Doubling (from ``step``) brackets the end between a passing and a failing probe. The
        primitive fitted to the passing range, extended, then says where the vertices leave
        it (:meth:`_guess`): that vertex and its neighbour are probed first, which settles
        the end of a clean line or arc in two fits where bisection takes log2(bracket); any
        bracket left is bisected. The doubling stops at the chain's end and every later
        probe shrinks a finite bracket, so the search terminates."""
        n = self.n
        if lo >= n - 1:
            return n - 1
        step = max(1, int(step))
        good, bad = lo, n
        test = self.line if kind == "line" else self.arc  # (self.ok, without its dispatch)
        while True:
            e = min(n - 1, lo + step)
            if test(s, e):
                good = e
                if e == n - 1:
                    return e
                step *= 2
            else:
                bad = e
                break
        if bad - good > 2:
            m = min(bad - 1, max(good + 1, self._guess(kind, s, good, bad)))
            if test(s, m):  # then its successor usually fails
                good = m
                if m + 1 < bad:
                    if test(s, m + 1):
                        good = m + 1
                    else:
                        bad = m + 1
            else:  # then its predecessor usually passes
                bad = m
                if m - 1 > good:
                    if test(s, m - 1):
                        good = m - 1
                    else:
                        bad = m - 1
        while bad - good > 1:
            mid = (good + bad) // 2
            if test(s, mid):
                good = mid
            else:
                bad = mid
        return good

    def _guess(self, kind: str, s: int, good: int, bad: int) -> int:
        """The last vertex in (good, bad) before the vertices stray more than ``mx`` from the
        primitive fitted to pts[s..good] extended past its end (the line through its ends,
        the arc's circle); ``good`` when the first one already strays. Python floats, walking
        out from ``good`` and stopping at the first stray vertex (usually a few steps)."""
        mx2 = self.mx * self.mx
        q = self.pts[good + 1 : bad].tolist()
        if kind == "line":
            ax, ay, az = self.pts[s].tolist()
            bx, by, bz = self.pts[good].tolist()
            dx, dy, dz = bx - ax, by - ay, bz - az
            L2 = dx * dx + dy * dy + dz * dz
            if not L2 > 0:
                return (good + bad) // 2
            for i, (x, y, z) in enumerate(q):
                px, py, pz = x - ax, y - ay, z - az
                t = (px * dx + py * dy + pz * dz) / L2
                rx, ry, rz = px - t * dx, py - t * dy, pz - t * dz
                if rx * rx + ry * ry + rz * rz > mx2:
                    return good + i
            return good + len(q)
        fit = self.arc_fit(s, good)
        if fit is None or fit.kind != "arc":
            return (good + bad) // 2
        p = fit.params
        cx, cy, cz = np.asarray(p["center"], dtype=np.float64).tolist()
        nx, ny, nz = np.asarray(p["normal"], dtype=np.float64).tolist()
        radius = float(p["radius"])
        for i, (x, y, z) in enumerate(q):
            wx, wy, wz = x - cx, y - cy, z - cz
            h = wx * nx + wy * ny + wz * nz
            wx, wy, wz = wx - h * nx, wy - h * ny, wz - h * nz
            t = math.sqrt(wx * wx + wy * wy + wz * wz) - radius
            if h * h + t * t > mx2:
                return good + i
        return good + len(q)
