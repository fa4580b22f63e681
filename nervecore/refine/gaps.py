"""Gap repairs at dangling ends: hooks trimmed, the paper's reconnection, lost corners and
T-junctions bridged, and the B-Rep closure of the ends left."""

from __future__ import annotations

from typing import Callable, List, Optional, Sequence, Tuple

import numpy as np

from ..grid import PWL, cube_size
from .graph import SimpleGraph, public_result, row_norms
from .options import DEFAULTS, defaults_for

__all__ = [
    "trim_hooks",
    "trim_end_hooks",
    "reconnect",
    "reconnect_ends",
    "bridge",
    "bridge_ends",
    "close_ends",
    "close_free_ends",
    "greedy_pairs",
    "Gate",
]

#: A veto on repairs: given the candidate joins as polylines (each (k, 3), grid units, from a
#: dangling end to what it would join), the (n,) bools of those allowed. The repairs know only
#: the graph; a gate can bring other evidence (``nervecore.fitting.cloud_check.repair_gate``:
#: the cloud says a join crosses a flat face).
Gate = Callable[[Sequence[np.ndarray]], np.ndarray]


def _allowed(gate: Gate, paths: List[np.ndarray]) -> np.ndarray:
    """(len(paths),) bool: the gate's answer, checked for shape."""
    ok = np.asarray(gate(paths), dtype=bool).reshape(-1)
    if len(ok) != len(paths):
        raise ValueError(f"gate answered {len(ok)} values for {len(paths)} joins")
    return ok


def greedy_pairs(i: np.ndarray, j: np.ndarray, cost: np.ndarray, n: int) -> List[Tuple[int, int]]:
    """Pairs (i, j) in increasing cost, skipping any that reuses an index (one pass: terminates)."""
    used = [False] * n  # lists: element access is several times cheaper than an array's
    il, jl = i.tolist(), j.tolist()
    out = []
    for k in cost.argsort(kind="stable").tolist():
        a, b = il[k], jl[k]
        if not used[a] and not used[b]:
            used[a] = used[b] = True
            out.append((a, b))
    return out


def _delta_r(resolution: int, delta_r: Optional[float]) -> float:
    """``delta_r``, or the resolution's default when None (:func:`~nervecore.refine.options.defaults_for`)."""
    return defaults_for(resolution)["delta_r"] if delta_r is None else delta_r


# ---------------------------------------------------------------------- hooks
def trim_end_hooks(g: SimpleGraph, hook_angle: float) -> SimpleGraph:
    """:func:`trim_hooks` on a simple graph; ``g`` itself when no hook is found."""
    deg = g.degrees()
    ends = (deg == 1).nonzero()[0]
    if len(ends) == 0:
        return g
    nsum = g.neighbour_sums()  # an end's neighbour u, and u's other neighbour w, from sums
    u = nsum[ends]
    ok = deg[u] == 2
    ends, u = ends[ok], u[ok]
    if len(ends) == 0:
        return g
    w = nsum[u] - ends
    v = g.vertices
    vu = v.take(u, axis=0)
    d1 = vu - v.take(w, axis=0)
    d2 = v.take(ends, axis=0) - vu
    n1 = row_norms(d1)
    n2 = row_norms(d2)
    cosang = np.einsum("ij,ij->i", d1, d2) / np.maximum(n1 * n2, 1e-300)
    hook = (cosang < np.cos(np.radians(hook_angle))) & (n1 > 0) & (n2 > 0) & (deg[w] >= 1)
    if not hook.any():
        return g
    drop = np.zeros(g.num_vertices, dtype=bool)
    drop[ends[hook]] = True
    keep = ~drop.take(g.edges).any(axis=1)
    return SimpleGraph.compact(v, g.edges.compress(keep, axis=0))


def trim_hooks(pwl: PWL, resolution: int, hook_angle: float = DEFAULTS["hook_angle"]) -> PWL:
    """Drop end vertices that hook off their curve: a degree-1 vertex whose edge turns by
    more than ``hook_angle`` degrees from the direction of the two vertices before it.

    A stray cube next to a gap's end (a one-cube spur) makes the gap's end look like a curve
    interior and points the end's tangent sideways, so neither the tangent test nor the spur
    rule applies; without the hook the end is found and reconnected. One pass: each hook
    costs at most one cube of curve. ``pwl`` is first made simple (:meth:`SimpleGraph.from_pwl`).
    """
    g = SimpleGraph.from_pwl(pwl)
    return public_result(pwl, g, trim_end_hooks(g, hook_angle))


# ---------------------------------------------------------------------- reconnection
def reconnect_ends(g: SimpleGraph, reach: float, consistency: float, tangent_steps: int,
                   gate: Optional[Gate] = None) -> SimpleGraph:
    """:func:`reconnect` on a simple graph, ``reach`` = delta_r l in grid units; ``gate``
    (see :data:`Gate`) may refuse joins before they are paired."""
    ends, out, _ = g.dangling(tangent_steps)
    if len(ends) < 2:
        return g
    pos = g.vertices.take(ends, axis=0)
    pairs = g.end_pairs(ends, reach)
    if len(pairs) == 0:
        return g
    i, j = pairs[:, 0], pairs[:, 1]
    d = pos.take(j, axis=0) - pos.take(i, axis=0)
    dist = row_norms(d)
    t2 = np.divide(d, dist[:, None], out=np.zeros_like(d), where=dist[:, None] > 0)
    # t1 = outward tangent at p1; t3 = tangent at p2 in the travel direction = -outward(p2).
    score = np.einsum("ij,ij->i", out.take(i, axis=0), t2) - np.einsum("ij,ij->i", out.take(j, axis=0), t2)
    ok = score > consistency
    if gate is not None and ok.any():
        at = ok.nonzero()[0]
        ok[at] = _allowed(gate, [np.stack([pos[x], pos[y]]) for x, y in zip(i[at].tolist(), j[at].tolist())])
    new = greedy_pairs(i[ok], j[ok], -score[ok], len(ends))
    if not new:
        return g
    return SimpleGraph(g.vertices, g.with_edges(ends[np.asarray(new)], g.num_vertices))


def reconnect(
    pwl: PWL,
    resolution: int,
    delta_r: Optional[float] = None,
    consistency: float = DEFAULTS["consistency"],
    tangent_steps: int = DEFAULTS["tangent_steps"],
) -> PWL:
    """Paper step 1: join degree-1 vertices p1, p2 with |p1 p2| < delta_r l and
    t1.t2 + t2.t3 > consistency, where t1 / t3 are the curve tangents at p1 / p2 and t2 the
    unit vector p1 -> p2. Pairs are taken best-consistency first, each vertex at most once.
    ``delta_r`` None: the resolution's default (:func:`~nervecore.refine.options.defaults_for`)."""
    g = SimpleGraph.from_pwl(pwl)
    delta_r = _delta_r(resolution, delta_r)
    return public_result(pwl, g, reconnect_ends(g, delta_r * cube_size(resolution), consistency, tangent_steps))


# ---------------------------------------------------------------------- bridging
def bridge_ends(g: SimpleGraph, reach: float, tol: float, tangent_steps: int,
                gate: Optional[Gate] = None) -> SimpleGraph:
    """:func:`bridge` on a simple graph, ``reach`` = delta_r l and ``tol`` = bridge_tol l;
    ``gate`` (see :data:`Gate`) may refuse candidate bridges before the nearest are taken."""
    ends, out, tails = g.dangling(tangent_steps)
    if len(ends) == 0:
        return g
    v = g.vertices
    pos = v.take(ends, axis=0)
    new_v: List[np.ndarray] = []
    new_e: List[Tuple[int, int]] = []
    used = np.zeros(len(ends), dtype=bool)

    # Corners: closest approach of two rays p_a + s o_a, p_b + u o_b with s, u in (0, reach].
    if len(ends) >= 2:
        pairs = g.end_pairs(ends, 2.0 * reach)
        cand = []
        for a, b in pairs.tolist():
            oa, ob = out[a], out[b]
            c = float(oa @ ob)
            if abs(c) > np.cos(np.radians(15.0)):  # near-parallel: the tangent test's business
                continue
            w = pos[a] - pos[b]
            den = 1.0 - c * c
            s = (c * float(ob @ w) - float(oa @ w)) / den
            u = (float(ob @ w) - c * float(oa @ w)) / den
            if not (0.0 < s <= reach and 0.0 < u <= reach):
                continue
            qa, qb = pos[a] + s * oa, pos[b] + u * ob
            gap = float(np.linalg.norm(qa - qb))
            if gap <= tol:
                cand.append((s + u + gap, a, b, 0.5 * (qa + qb)))
        if gate is not None and cand:
            allowed = _allowed(gate, [np.stack([pos[a], m, pos[b]]) for _, a, b, m in cand])
            cand = [c for c, ok in zip(cand, allowed.tolist()) if ok]
        cand.sort(key=lambda x: x[0])
        for _, a, b, m in cand:  # one pass over a finite list
            if used[a] or used[b]:
                continue
            used[a] = used[b] = True
            idx = len(v) + len(new_v)
            new_v.append(m)
            new_e += [(int(ends[a]), idx), (idx, int(ends[b]))]

    # T-junctions: nearest vertex ahead of the ray, off the end's own tail. Candidates from a
    # box around each end (or a batched ball query around the ray's midpoint), then the ray
    # tests on all candidates at once.
    free = (~used & (out != 0).any(axis=1)).nonzero()[0]
    if len(free):
        owner, q = _ray_candidates(g, pos.take(free, axis=0), out.take(free, axis=0), reach, tol)
        if len(q):
            a = free[owner]
            d = v.take(q, axis=0) - pos.take(a, axis=0)
            oa = out.take(a, axis=0)
            s_ = np.einsum("ij,ij->i", d, oa)
            perp = row_norms(d - s_[:, None] * oa)
            ok = (s_ > 0.0) & (s_ <= reach) & (perp <= tol)
            ok &= ~(tails.take(a, axis=0) == q[:, None]).any(axis=1)  # off the end's own tail
            if gate is not None and ok.any():
                at = ok.nonzero()[0]
                ok[at] = _allowed(gate, [np.stack([pos[x], v[y]]) for x, y in zip(a[at].tolist(), q[at].tolist())])
            if ok.any():
                a, q, dist = a[ok], q[ok], row_norms(d.compress(ok, axis=0))
                order = np.lexsort((dist, a))  # per end, nearest first
                a, q = a[order], q[order]
                first = np.concatenate([[True], a[1:] != a[:-1]])
                new_e += [(int(ends[x]), int(y)) for x, y in zip(a[first].tolist(), q[first].tolist())]
    if not new_e:
        return g
    edges = g.with_edges(np.asarray(new_e, dtype=np.int64), len(v) + len(new_v))
    if not new_v:
        return SimpleGraph(v, edges)
    extra = np.asarray(new_v).reshape(-1, 3)
    verts = np.concatenate([v, extra])
    # Meeting points of rays from finite points are finite but for float overflow; PWL
    # validates (and raises) in that case as it always did.
    if not np.isfinite(extra).all():
        PWL(verts, edges)
    return SimpleGraph(verts, edges)


def bridge(
    pwl: PWL,
    resolution: int,
    delta_r: Optional[float] = None,
    bridge_tol: float = DEFAULTS["bridge_tol"],
    tangent_steps: int = DEFAULTS["tangent_steps"],
) -> PWL:
    """Close gaps the paper's tangent test cannot: lost corners and lost T-junctions.

    - Corner: two dangling ends whose tangent rays pass within ``bridge_tol * l`` of each
      other at most ``delta_r * l`` ahead of both (and are not parallel) are joined through a
      new vertex at the meeting point.
    - T-junction: a dangling end whose ray passes within ``bridge_tol * l`` of a vertex at
      most ``delta_r * l`` ahead (not on its own tail) is joined to the nearest such vertex.

    ``delta_r`` None: the resolution's default (:func:`~nervecore.refine.options.defaults_for`).
    """
    l = cube_size(resolution)
    delta_r = _delta_r(resolution, delta_r)
    g = SimpleGraph.from_pwl(pwl)
    return public_result(pwl, g, bridge_ends(g, delta_r * l, bridge_tol * l, tangent_steps))


def _ray_candidates(g: SimpleGraph, p: np.ndarray, o: np.ndarray, reach: float,
                    tol: float) -> Tuple[np.ndarray, np.ndarray]:
    """Pairs (k, q), k by k and q increasing, of the vertices q that may lie at most ``tol``
    from the ray ``p[k] + s o[k]``, ``0 < s <= reach`` (``o`` unit): all that do, and more.

    Every vertex within ``0.5 reach + tol`` of the ray's midpoint, from the KD-tree; or, for
    the usual unit tangents and sane distances, every vertex in the box of half-width
    ``(reach + tol) (1 + 1e-6)`` around ``p[k]``: a vertex at ``s <= reach`` within ``tol``
    of the ray is within ``sqrt(reach^2 + tol^2)`` of ``p[k]``, well inside both (the
    margins dwarf rounding). Either way the callers' ray tests keep exactly the vertices that
    pass them, in this order; the box needs no tree of the whole graph.
    """
    v = g.vertices
    unit = bool(np.all(np.abs(np.add.reduce(o * o, axis=1) - 1.0) < 1e-9))
    if unit and np.isfinite(reach) and np.isfinite(tol) and reach > 0 and tol >= 0:
        half = (reach + tol) * (1.0 + 1e-6)
        dx = v[:, 0] - p[:, 0:1]  # (k, V): the vertices' x offsets from each end
        k, q = np.nonzero((dx <= half) & (dx >= -half))  # row by row, q increasing
        if len(q):
            d = np.abs(v.take(q, axis=0)[:, 1:] - p.take(k, axis=0)[:, 1:])
            box = (d[:, 0] <= half) & (d[:, 1] <= half)
            k, q = k[box], q[box]
        return k, q
    near = g.vertex_tree().query_ball_point(p + 0.5 * reach * o, 0.5 * reach + tol)
    k = np.repeat(np.arange(len(p)), [len(x) for x in near])
    q = np.fromiter((i for x in near for i in x), dtype=np.int64, count=len(k))
    return k, q


# ---------------------------------------------------------------------- B-Rep closure
def close_free_ends(g: SimpleGraph, reach: float, tangent_steps: int, consistency: float,
                    tol: float) -> SimpleGraph:
    """:func:`close_ends` on a simple graph, ``reach`` = delta_r l, ``tol`` = bridge_tol l."""
    ends, out, tails = g.dangling(tangent_steps)
    if len(ends) == 0:
        return g
    v = g.vertices
    pos = v.take(ends, axis=0)
    new_e: List[Tuple[int, int]] = []
    used = np.zeros(len(ends), dtype=bool)
    if len(ends) >= 2:
        pairs = g.end_pairs(ends, 2.0 * reach)
        if len(pairs):
            keep = ~(tails.take(pairs[:, 0], axis=0) == ends[pairs[:, 1]][:, None]).any(axis=1)
            pairs = pairs.compress(keep, axis=0).reshape(-1, 2)
            d = pos.take(pairs[:, 1], axis=0) - pos.take(pairs[:, 0], axis=0)
            dist = row_norms(d)
            t2 = d / np.maximum(dist, 1e-300)[:, None]
            score = (np.einsum("ij,ij->i", out.take(pairs[:, 0], axis=0), t2)
                     - np.einsum("ij,ij->i", out.take(pairs[:, 1], axis=0), t2))
            # Any two ends within delta_r; ends facing each other (the paper's tangent test)
            # up to 2 delta_r - a gap of several lost cubes on one curve.
            ok = (dist < reach) | (score > consistency)
            pairs, dist = pairs.compress(ok, axis=0), dist[ok]
            for a, b in greedy_pairs(pairs[:, 0], pairs[:, 1], dist, len(ends)):
                used[a] = used[b] = True
                new_e.append((int(ends[a]), int(ends[b])))
    rest = (~used).nonzero()[0]
    if len(rest):
        tree = g.vertex_tree()
        for a, near in zip(rest.tolist(), tree.query_ball_point(pos.take(rest, axis=0), 2.0 * reach)):
            if not near:
                continue
            q = np.array(near, dtype=np.int64)
            q = q[~(q[:, None] == tails[a]).any(axis=1)]  # off its own tail
            if len(q) == 0:
                continue
            d = v.take(q, axis=0) - pos[a]
            dist = np.sqrt(np.add.reduce(d * d, axis=1))
            along = d @ out[a]
            # Within delta_r: anything not back along its own curve (within 120 degrees of
            # the tangent; an end on a lost corner continues sideways). Up to 2 delta_r:
            # only straight ahead (within bridge_tol of the tangent ray), as for end pairs.
            ok = np.where(dist < reach, along > -0.5 * dist,
                          (along > 0) & (dist * dist - along * along <= tol * tol))
            if ok.any():
                k = np.flatnonzero(ok)
                new_e.append((int(ends[a]), int(q[k[dist[k].argmin()]])))  # nearest; ties: first
    if not new_e:
        return g
    return SimpleGraph(v, g.with_edges(np.asarray(new_e, dtype=np.int64), len(v)))


def close_ends(
    pwl: PWL,
    resolution: int,
    delta_r: Optional[float] = None,
    tangent_steps: int = DEFAULTS["tangent_steps"],
    consistency: float = DEFAULTS["consistency"],
    bridge_tol: float = DEFAULTS["bridge_tol"],
) -> PWL:
    """B-Rep closure of the dangling ends the tangent tests left (run before the ``brep``
    removal of long protruding paths, which would otherwise delete a real curve behind a gap).

    A B-Rep has no free ends, and short spurs are gone by now, so a remaining end is a broken
    curve: two ends closer than ``delta_r * l`` are joined, and so are two ends up to
    ``2 delta_r * l`` apart that pass the paper's tangent test (nearest pairs first); an end left
    over is joined to the nearest vertex within ``delta_r * l`` not back along its own curve
    (within 120 degrees of its tangent, off its own tail), or up to ``2 delta_r * l`` straight
    ahead (within ``bridge_tol * l`` of its tangent ray). Ends with nothing near are left to the removal step.
    ``delta_r`` None: the resolution's default (:func:`~nervecore.refine.options.defaults_for`).
    """
    g = SimpleGraph.from_pwl(pwl)
    delta_r = _delta_r(resolution, delta_r)
    out = close_free_ends(g, delta_r * cube_size(resolution), tangent_steps, consistency,
                          bridge_tol * cube_size(resolution))
    return public_result(pwl, g, out)
