"""Ground-truth encoding: polylines -> NerVE grid, by exact segment/grid traversal.

Paper Sec. 3.1.1 and supplement B. Every segment is cut at the grid planes it crosses (a 3D
DDA done for all segments at once), so segments of any length are handled exactly and no
dense sampling or random offset is needed. Then, per curve:

1. the cut pieces, in curve order, form *runs*: maximal stretches inside one cube;
   a closed curve whose first and last runs share a cube has them merged into one;
2. occupancy = every cube a run lies in; consecutive runs of different cubes are one face
   apart, except where the curve passes exactly through a cube edge or corner - there the
   chain is completed with intermediate cubes chosen by a fixed rule (walk x, then y, then
   z from the lexicographically smaller cube), so the 6-connected chain never breaks and
   reversing the curve chooses the same cubes;
3. orientation = every face between consecutive cubes of the chain;
4. cube point = arc-length midpoint of each run, averaged over the runs in the cube (of all
   curves); cubes touched only at an edge/corner point take that point; a cube holding an
   end point of an open curve (a B-Rep vertex) takes the vertex (the mean of the distinct
   vertices if several).

All work is in grid units ``g = (p + 1) * r / 2`` (cube ``floor(g)``), vectorised over
segments; the only Python loop is over curves, for input checks.
"""

from __future__ import annotations

from typing import Sequence, Tuple

import numpy as np

from .nervegrid import NerveGrid

__all__ = ["encode", "check_curves", "check_finite_polylines", "as_polylines"]

# Pieces shorter than this (grid units) carry no direction or length worth keeping: they are
# numerical slivers at plane crossings, or zero-length segments (repeated points).
_SLIVER = 1e-9
# First and last point closer than this (grid-frame units) make a closed curve.
_CLOSED_TOL = 1e-7
# Coordinates this far outside [-1, 1] are treated as on the boundary (float noise), not errors.
_BOUNDS_TOL = 1e-9


def as_polylines(curves) -> list[np.ndarray]:
    """Polylines as float64 copies, each an (n, 3) array with n >= 1, in any frame.

    Accepts a sequence of arrays or one (C, n, 3) array; raises ``ValueError`` naming the
    curve and the problem (shape, emptiness, non-numbers). Values are checked by the callers.
    """
    if isinstance(curves, np.ndarray):
        if curves.ndim == 3 and curves.shape[-1] == 3:
            curves = list(curves)  # (C, n, 3): C curves of n samples each
        elif curves.ndim == 2:
            raise ValueError(
                f"curves must be a sequence of (n, 3) polylines; got one array of shape {curves.shape} "
                "- wrap a single polyline in a list"
            )
        else:
            raise ValueError(f"curves must be a sequence of (n, 3) polylines, got an array of shape {curves.shape}")
    try:
        items = list(curves)
    except TypeError:
        raise ValueError(f"curves must be a sequence of (n, 3) polylines, got {type(curves).__name__}") from None
    out = []
    for i, c in enumerate(items):
        try:
            arr = np.array(c, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"curve {i}: cannot be read as numbers ({exc})") from None
        if arr.ndim != 2 or arr.shape[1] != 3:
            raise ValueError(f"curve {i}: must have shape (n, 3), got {arr.shape}")
        if len(arr) == 0:
            raise ValueError(f"curve {i}: is empty (needs at least one point)")
        out.append(arr)
    return out


def _first_nonfinite(polys: list[np.ndarray]) -> None:
    for i, arr in enumerate(polys):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"curve {i}: contains NaN or inf")


def check_finite_polylines(curves) -> list[np.ndarray]:
    """:func:`as_polylines`, and no NaN/inf anywhere (``ValueError`` naming the curve)."""
    out = as_polylines(curves)
    if out and not np.all(np.isfinite(np.concatenate(out))):
        _first_nonfinite(out)
    return out


def check_curves(curves) -> list[np.ndarray]:
    """Validate grid-frame polylines: each a finite (n, 3) array with n >= 1 inside [-1, 1]^3.

    Returns float64 copies (coordinates within float noise of the boundary are clipped onto it).
    Raises ``ValueError`` naming the curve and the problem.
    """
    out = as_polylines(curves)
    if not out:
        return out
    # Value checks on all curves at once; find the culprit only when something is wrong.
    allp = np.concatenate(out)
    worst = np.abs(allp).max()  # NaN propagates, inf is large: one reduction catches both
    if not worst <= 1.0 + _BOUNDS_TOL:
        _first_nonfinite(out)
        for i, arr in enumerate(out):
            w = float(np.abs(arr).max())
            if w > 1.0 + _BOUNDS_TOL:
                raise ValueError(
                    f"curve {i}: leaves the grid [-1, 1]^3 (largest |coordinate| {w:.6g}); "
                    "normalise it first, e.g. with nervecore.normalization_for"
                )
    if worst > 1.0:
        out = [np.clip(arr, -1.0, 1.0) for arr in out]
    return out


def encode(curves: Sequence, resolution: int = 32) -> NerveGrid:
    """Encode polylines (grid frame, inside [-1, 1]^3) into a ground-truth :class:`NerveGrid`.

    ``curves``: sequence of (n_i, 3) arrays (or one (C, n, 3) array); a curve whose first and
    last points coincide is closed; a curve of one point (or of zero length) marks the cube of
    its point. See the module docstring for the exact rules.
    """
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) or resolution < 1:
        raise ValueError(f"resolution must be a positive int, got {resolution!r}")
    r = int(resolution)
    polys = check_curves(curves)
    grid = NerveGrid.empty(r)
    if not polys:
        return grid

    counts = np.array([len(p) for p in polys])
    world = np.concatenate(polys)
    starts = np.cumsum(counts) - counts
    gap = np.abs(world[starts] - world[starts + counts - 1]).max(axis=1)
    closed = (counts > 1) & (gap <= _CLOSED_TOL)
    pts = (world + 1.0) * (r / 2.0)  # grid units: cube = floor

    pieces = _cut_segments(pts, counts, r)
    runs = _runs(pieces, closed, len(polys))
    steps_cube, steps_axis, fill_cube, fill_point = _chain(runs, r)

    # Per-cube point contributions: run midpoints (weight class 1) and touch points (class 0).
    contrib_cube = np.concatenate([runs.cube[runs.keep], fill_cube])
    contrib_point = np.concatenate([runs.midpoint[runs.keep], fill_point])
    contrib_pos = np.concatenate([np.ones(np.count_nonzero(runs.keep), bool), np.zeros(len(fill_cube), bool)])

    # Curves with no piece longer than a sliver are points: they mark their cube like a vertex.
    point_curves = np.flatnonzero(~np.isin(np.arange(len(polys)), runs.curve))
    vert_cube, vert_point = [runs.end_cube], [runs.end_point]
    if len(point_curves):
        p = pts[starts[point_curves]]
        vert_cube.append(np.clip(np.floor(p), 0, r - 1).astype(np.int64))
        vert_point.append(p)
    vert_cube = np.concatenate(vert_cube)
    vert_point = np.concatenate(vert_point)

    flat = lambda c: (c[:, 0] * r + c[:, 1]) * r + c[:, 2]  # noqa: E731
    occ_flat = np.concatenate([flat(contrib_cube), flat(vert_cube)])
    cells, inverse = np.unique(occ_flat, return_inverse=True)
    n_cells = len(cells)
    ci = inverse[: len(contrib_cube)]
    vi = inverse[len(contrib_cube) :]

    point = _mean_by(ci[contrib_pos], contrib_point[contrib_pos], n_cells)
    touch = _mean_by(ci[~contrib_pos], contrib_point[~contrib_pos], n_cells)
    has_run = np.bincount(ci[contrib_pos], minlength=n_cells) > 0
    point = np.where(has_run[:, None], point, touch)
    if len(vi):
        # Distinct vertices only, so a corner shared by three curves counts once.
        key = np.concatenate([vi[:, None].astype(np.float64), vert_point], axis=1)
        key = np.unique(key, axis=0)
        vpoint = _mean_by(key[:, 0].astype(np.int64), key[:, 1:], n_cells)
        has_vertex = np.bincount(key[:, 0].astype(np.int64), minlength=n_cells) > 0
        point = np.where(has_vertex[:, None], vpoint, point)

    idx = np.stack(np.unravel_index(cells, (r, r, r)), axis=1)
    point = np.clip(point, idx, idx + 1)  # float noise only: every point is in its closed cube
    grid.occupancy.reshape(-1)[cells] = True
    grid.points.reshape(-1, 3)[cells] = point * (2.0 / r) - 1.0
    if len(steps_cube):
        grid.orientation[steps_cube[:, 0], steps_cube[:, 1], steps_cube[:, 2], steps_axis] = True
    return grid


# ---------------------------------------------------------------------- traversal
class _Pieces:
    """Curve pieces between consecutive breakpoints that are longer than a sliver, in curve order."""

    __slots__ = ("start", "end", "length", "curve", "cube")

    def __init__(self, start, end, length, curve, cube):
        self.start, self.end, self.length, self.curve, self.cube = start, end, length, curve, cube


def _cut_segments(pts: np.ndarray, counts: np.ndarray, r: int) -> _Pieces:
    """Cut every segment at the grid planes strictly between its end coordinates (3D DDA, vectorised)."""
    n_curves = len(counts)
    ends = np.cumsum(counts)
    # Segment i joins point i and i+1 of the concatenation, except across curve boundaries.
    is_seg = np.ones(len(pts), dtype=bool)
    is_seg[ends - 1] = False
    seg_a = np.flatnonzero(is_seg)
    a, b = pts[seg_a], pts[seg_a + 1]
    seg_curve = np.repeat(np.arange(n_curves), np.maximum(counts - 1, 0))
    n_seg = len(seg_a)
    d = b - a
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    first_plane = np.floor(lo) + 1.0
    n_cross = np.maximum(np.ceil(hi) - first_plane, 0).astype(np.int64)  # integers strictly in (lo, hi)

    # Breakpoints: t = 0 and 1 of each segment plus one per plane crossing.
    total = n_cross.ravel()
    cross_seg = np.repeat(np.repeat(np.arange(n_seg), 3), total)
    cross_axis = np.repeat(np.tile(np.arange(3), n_seg), total)
    offset = np.arange(len(cross_seg)) - np.repeat(np.cumsum(total) - total, total)
    plane = first_plane.ravel()[cross_seg * 3 + cross_axis] + offset
    t_cross = (plane - a[cross_seg, cross_axis]) / d[cross_seg, cross_axis]

    bp_seg = np.concatenate([np.arange(n_seg), np.arange(n_seg), cross_seg])
    bp_t = np.concatenate([np.zeros(n_seg), np.ones(n_seg), t_cross])
    order = np.lexsort((bp_t, bp_seg))
    bp_seg, bp_t = bp_seg[order], bp_t[order]
    bp = a[bp_seg] + bp_t[:, None] * d[bp_seg]
    # Exact values where they are known: segment ends, and the crossed coordinate on its plane.
    kind = np.concatenate([np.full(n_seg, -1), np.full(n_seg, -2), cross_axis])[order]
    at_a, at_b = kind == -1, kind == -2
    bp[at_a] = a[bp_seg[at_a]]
    bp[at_b] = b[bp_seg[at_b]]
    on_plane = kind >= 0
    bp[on_plane, kind[on_plane]] = np.concatenate([np.zeros(2 * n_seg), plane])[order][on_plane]

    same = bp_seg[1:] == bp_seg[:-1]
    p0, p1 = bp[:-1][same], bp[1:][same]
    length = np.linalg.norm(p1 - p0, axis=1)
    keep = length > _SLIVER
    p0, p1, length = p0[keep], p1[keep], length[keep]
    curve = seg_curve[bp_seg[:-1][same][keep]]
    cube = np.clip(np.floor((p0 + p1) * 0.5), 0, r - 1).astype(np.int64)
    return _Pieces(p0, p1, length, curve, cube)


class _Runs:
    """Maximal stretches of a curve inside one cube; see :func:`_runs`."""

    __slots__ = ("cube", "curve", "midpoint", "exit_point", "keep", "end_cube", "end_point", "wrap")

    def __init__(self, **kw):
        for k, v in kw.items():
            setattr(self, k, v)


def _runs(pc: _Pieces, closed: np.ndarray, n_curves: int) -> _Runs:
    """Group pieces into runs, merge the wrap-around run of closed curves, find arc-length midpoints."""
    n = len(pc.length)
    if n == 0:
        z3, zi = np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
        return _Runs(cube=np.zeros((0, 3), np.int64), curve=zi, midpoint=z3, exit_point=z3,
                     keep=np.zeros(0, bool), end_cube=np.zeros((0, 3), np.int64), end_point=z3,
                     wrap=np.zeros(0, bool))
    new = np.ones(n, dtype=bool)
    new[1:] = (pc.curve[1:] != pc.curve[:-1]) | np.any(pc.cube[1:] != pc.cube[:-1], axis=1)
    first = np.flatnonzero(new)
    last = np.concatenate([first[1:] - 1, [n - 1]])
    cube = pc.cube[first]
    curve = pc.curve[first]
    cum_end = np.cumsum(pc.length)
    cum_start = cum_end - pc.length
    run_len = cum_end[last] - cum_start[first]

    # First/last run of each curve that has pieces.
    curve_new = np.ones(len(first), dtype=bool)
    curve_new[1:] = curve[1:] != curve[:-1]
    c_first = np.flatnonzero(curve_new)
    c_last = np.concatenate([c_first[1:] - 1, [len(first) - 1]])
    c_id = curve[c_first]

    # Closed curves whose first and last runs share a cube: the last run absorbs the first.
    merge = closed[c_id] & (c_last > c_first) & np.all(cube[c_first] == cube[c_last], axis=1)
    keep = np.ones(len(first), dtype=bool)
    keep[c_first[merge]] = False

    # Arc-length target of each run's midpoint, and the piece range to search it in.
    target = cum_start[first] + run_len / 2.0
    lo_piece, hi_piece = first.copy(), last.copy()
    ml, mf = c_last[merge], c_first[merge]
    half = (run_len[ml] + run_len[mf]) / 2.0
    in_last = half <= run_len[ml]
    target[ml] = np.where(in_last, cum_start[first[ml]] + half, cum_start[first[mf]] + (half - run_len[ml]))
    lo_piece[ml] = np.where(in_last, first[ml], first[mf])
    hi_piece[ml] = np.where(in_last, last[ml], last[mf])
    piece = np.clip(np.searchsorted(cum_end, target, side="left"), lo_piece, hi_piece)
    frac = np.clip((target - cum_start[piece]) / pc.length[piece], 0.0, 1.0)
    midpoint = pc.start[piece] + frac[:, None] * (pc.end[piece] - pc.start[piece])

    # Open curves: their two end points are vertices, in the cubes of their first/last runs.
    open_ = ~closed[c_id]
    end_runs = np.concatenate([c_first[open_], c_last[open_]])
    end_point = np.concatenate([pc.start[first[c_first[open_]]], pc.end[last[c_last[open_]]]])

    # Closed curves that were not merged step from their last run back to their first.
    wrap = np.zeros(len(first), dtype=bool)
    wrap[c_last[closed[c_id] & ~merge & (c_last > c_first)]] = True
    return _Runs(cube=cube, curve=curve, midpoint=midpoint, exit_point=pc.end[last], keep=keep,
                 end_cube=cube[end_runs], end_point=end_point, wrap=wrap)


def _chain(runs: _Runs, r: int) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Face steps between consecutive runs (filling edge/corner crossings) and the touched cubes.

    Returns (upper cube of each crossed face (S, 3), its axis (S,), intermediate cubes (F, 3),
    their touch points (F, 3)).
    """
    m = len(runs.cube)
    if m == 0:
        z = np.zeros((0, 3), np.int64)
        return z, np.zeros(0, np.int64), z, np.zeros((0, 3))
    nxt = np.arange(1, m + 1)
    same_curve = np.zeros(m, dtype=bool)
    same_curve[:-1] = runs.curve[1:] == runs.curve[:-1]
    # The wrap transition goes from a closed curve's last run to its first run.
    curve_first = np.flatnonzero(np.concatenate([[True], runs.curve[1:] != runs.curve[:-1]]))
    first_of = curve_first[np.searchsorted(curve_first, np.arange(m), side="right") - 1]
    src = np.flatnonzero(same_curve | runs.wrap)
    dst = np.where(runs.wrap[src], first_of[src], nxt[src])
    u, v = runs.cube[src], runs.cube[dst]
    touch = runs.exit_point[src]  # where the curve leaves run src: on the shared edge/corner

    key = lambda c: (c[:, 0] * (r + 1) + c[:, 1]) * (r + 1) + c[:, 2]  # noqa: E731
    swap = key(v) < key(u)
    lo = np.where(swap[:, None], v, u)
    hi = np.where(swap[:, None], u, v)
    delta = hi - lo
    absd = np.abs(delta)
    n = absd.sum(axis=1)
    tr = np.repeat(np.arange(len(src)), n)
    k = np.arange(len(tr)) - np.repeat(np.cumsum(n) - n, n)
    ax = (k >= absd[tr, 0]).astype(np.int64) + (k >= absd[tr, 0] + absd[tr, 1])
    step = np.zeros((len(tr), 3), dtype=np.int64)
    step[np.arange(len(tr)), ax] = np.sign(delta[tr, ax])
    # Cube after each step = lo + cumulative steps within the transition.
    cum = np.cumsum(step, axis=0)
    base = np.repeat(cum[np.cumsum(n) - n] - step[np.cumsum(n) - n], n, axis=0) if len(tr) else cum
    after = lo[tr] + cum - base
    before = after - step
    upper = np.maximum(after, before)
    inner = k < n[tr] - 1
    return upper, ax, after[inner], touch[tr[inner]]


def _mean_by(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Mean of ``values`` rows grouped by ``index`` into ``n`` groups (zeros for empty groups)."""
    count = np.bincount(index, minlength=n).astype(np.float64)
    out = np.zeros((n, values.shape[1]))
    for j in range(values.shape[1]):
        out[:, j] = np.bincount(index, weights=values[:, j], minlength=n)
    return out / np.maximum(count, 1.0)[:, None]
