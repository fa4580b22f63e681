"""PWL refinement (paper Sec. 3.3 and supplement A.2): repair the graph a grid decodes to.

A predicted grid's PWL graph has gaps (missing cubes or face flags), spurs (stray cubes),
parallel double tracks and tiny cycles around junctions. :func:`refine` runs small steps,
each a function of its own, in rounds until a round changes nothing:

0. :func:`clean` (once, first): coincident vertices, self-loops, duplicate edges, isolated
   vertices;
1. :func:`collapse_small_cycles`: triangles and squares inside one 2x2x2 block of cubes
   become one vertex;
2. :func:`trim_hooks`: a one-cube hook at a dangling end (a stray cube beside a gap) is cut,
   so the gap's real end is seen;
3. :func:`reconnect`: the paper's step 1 - join two degree-1 vertices closer than
   ``delta_r`` whose tangents agree (``t1.t2 + t2.t3 > sqrt(2)``, supplement Fig. 10);
4. :func:`remove_spurs`: the paper's step 2 for short protruding paths (``n_p`` vertices);
5. :func:`bridge`: beyond the paper - a dangling end whose tangent ray meets another end's ray
   (a lost corner) or passes next to a vertex (a lost T-junction) within ``delta_r`` is joined;
6. :func:`close_ends` (``brep=True``, B-Rep: no free ends): the ends still dangling are joined
   to the nearest end or vertex within ``delta_r`` (facing ends up to ``2 delta_r``);
7. :func:`merge_multipaths`: the paper's step 3 - of several paths between the same two
   endpoints closer than ``delta_p`` keep the shortest.

After the rounds, with ``brep=True`` the protruding paths still ending free are removed, once
(the paper's B-Rep option), up to ``protrusion_max`` vertices long. All distances are options in units of the cube edge
``l = 2 / resolution`` (see :data:`DEFAULTS`).

Termination: every step is a single pass over finite arrays (the walks in ``_chain_back``
take at most ``tangent_steps`` steps), and the rounds are capped at ``max_rounds``; in
practice two or three rounds reach the fixed point, as steps that add edges only ever join
dangling vertices (each addition removes a degree-1 vertex) and the others only remove.
"""

from __future__ import annotations

from typing import Any, Callable, Dict, Hashable, List, Tuple

import numpy as np
from scipy.sparse import csr_matrix
from scipy.spatial import cKDTree

from ..grid import PWL, cube_size

__all__ = [
    "DEFAULTS",
    "refine",
    "clean",
    "trim_hooks",
    "reconnect",
    "bridge",
    "close_ends",
    "remove_spurs",
    "merge_multipaths",
    "collapse_small_cycles",
]

#: Default options of :func:`refine` (distances in units of l).
DEFAULTS: Dict[str, float] = {
    "delta_r": 4.0,  # reconnection radius (paper: 4l, supplement Tab. 5)
    "consistency": float(np.sqrt(2.0)),  # t1.t2 + t2.t3 threshold (paper, fixed)
    "n_p": 5,  # protruding paths with fewer vertices are removed (paper: 5)
    # Multi-path distance (paper: 2l). 1l, chosen on the held-out synthetic split with the
    # retrained network (parametric CD 0.0130 -> 0.0119, median 0.0039 -> 0.0028 over 330
    # parts): 2l merged the two sides of thin parallel features (slots, thin walls, two arcs
    # of a ring) into one; on GT grids the post-processing benchmark is the same or better.
    "delta_p": 1.0,
    "brep": True,  # remove long protruding paths too (the paper's experiments)
    # brep: protruding paths still ending free after the repairs are removed when they have
    # fewer vertices than this (twice n_p: spurs and stray branches). A longer one is taken
    # for a real curve whose far junction the grid lost (a few dropped cubes the repairs
    # could not bridge): removing it loses more curve than keeping a stray costs. inf gives
    # the paper's rule (every protruding path).
    "protrusion_max": 10,
    # Tangent of a dangling end: the chord over its last `tangent_steps` edges (3 edges
    # ~ 3l average out a cube point's position noise yet stay local).
    "tangent_steps": 3,
    # Bridging: a ray counts as meeting a point (or another ray) within one cube edge - the
    # largest error of a cube point that still lies in the right cube's neighbourhood.
    "bridge_tol": 1.0,
    # Coincident vertices: closer than this fraction of l (float noise, repeated points).
    "merge_tol": 1e-6,
    # A dangling end whose last edge turns by more than this is a stray cube, not a curve end
    # (a one-cube spur leaves at ~90 degrees; 60 keeps clear of the 45-degree corner test).
    "hook_angle": 60.0,
    # Small cycles: vertices within a ball of radius sqrt(3) l (one 2x2x2 block of cubes).
    "cycle_radius": float(np.sqrt(3.0)),
    # Every step either removes structure or joins two dangling ends, so a few rounds reach
    # the fixed point; the cap is a hard guarantee that `refine` terminates.
    "max_rounds": 8,
}


# ---------------------------------------------------------------------- graph helpers
_OBLIQUE = np.array([0.5773502691896258, 0.5773502691896257, 0.5773502691896259]) + [1e-3, -2e-3, 1e-3]


def _graph(vertices: np.ndarray, edges: np.ndarray) -> PWL:
    """``PWL(vertices, edges)`` for arrays a step built itself, without the validation.

    Only for a finite float64 (V, 3) ``vertices`` and a fresh int64 (E, 2) ``edges`` indexing
    them (E may be 0): on those ``PWL.__post_init__`` checks what holds by construction and
    stores the same values, so the object is identical; it is several microseconds a graph.
    """
    g = object.__new__(PWL)
    object.__setattr__(g, "vertices", vertices)
    object.__setattr__(g, "edges", edges)
    return g


def _row_norms(x: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(x, axis=1)`` of a real 2-D array: the very operations it runs
    (squares, ``add.reduce`` over the rows, square root), without its Python overhead."""
    return np.sqrt(np.add.reduce(x * x, axis=1))


def _unique(a: np.ndarray) -> np.ndarray:
    """``np.unique`` of a 1-D integer array: sort and drop repeats (several times faster on
    the small arrays here)."""
    a = np.sort(a)
    return a[np.concatenate([[True], a[1:] != a[:-1]])] if len(a) else a


def _group(a: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """``np.unique(a, return_inverse=True, return_counts=True)[1:]`` of a 1-D integer array."""
    if len(a) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    order = a.argsort(kind="stable")
    s = a[order]
    new = np.concatenate([[True], s[1:] != s[:-1]])
    inv = np.empty(len(a), dtype=np.int64)
    inv[order] = new.cumsum() - 1
    return inv, np.diff(np.concatenate([new, [True]]).nonzero()[0])


def _simple_edges(edges: np.ndarray) -> np.ndarray:
    """Edges without self-loops and duplicates, each stored as (min, max), sorted."""
    if len(edges) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    a = np.minimum(edges[:, 0], edges[:, 1]).astype(np.int64)  # row sort, without np.sort's per-row calls
    b = np.maximum(edges[:, 0], edges[:, 1]).astype(np.int64)
    loop = a == b
    if loop.any():
        a, b = a[~loop], b[~loop]
    if len(a) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    n = int(b.max()) + 1
    key = _unique(a * n + b)  # 1-D keys: much faster than axis=0
    out = np.empty((len(key), 2), dtype=np.int64)
    np.divmod(key, n, out=(out[:, 0], out[:, 1]))  # (key // n, key % n) in one pass
    return out


def _with_edges(pwl: PWL, new: np.ndarray, n: int) -> np.ndarray:
    """``_simple_edges(np.concatenate([pwl.edges, new]))`` for int64 ``new`` rows whose ids,
    like the graph's, are below ``n``.

    On a graph refine tracks the old edges already are sorted (min, max) rows without loops
    or repeats (see :func:`_tracked`), so only the new rows are put in that form; the keys
    ``a * n + b`` (``0 <= a <= b < n``) sort as the rows (a, b) do for any such ``n``, so the
    sorted, deduplicated rows are the same.
    """
    e = pwl.edges
    if not _tracked(pwl) or len(e) == 0 or len(new) == 0:
        return _simple_edges(np.concatenate([e, new]))
    a, b = np.minimum(new[:, 0], new[:, 1]), np.maximum(new[:, 0], new[:, 1])
    key = np.concatenate([e[:, 0] * n + e[:, 1], (a * n + b)[a != b]])
    key.sort()
    key = key[np.concatenate([[True], key[1:] != key[:-1]])]
    out = np.empty((len(key), 2), dtype=np.int64)
    np.divmod(key, n, out=(out[:, 0], out[:, 1]))
    return out


def _compact(vertices: np.ndarray, edges: np.ndarray, validate: bool = False) -> PWL:
    """Drop vertices without edges, renumbering the rest in order. ``vertices`` come from a
    valid graph unless ``validate`` (then the graph is built by ``PWL``, which checks them)."""
    keep = np.zeros(len(vertices), dtype=bool)
    keep[edges.ravel()] = True
    new = keep.cumsum() - 1
    make = PWL if validate else _graph
    # compress / take: the rows fancy indexing gives, several times faster on these arrays
    return make(vertices.compress(keep, axis=0), new.take(edges) if len(edges) else np.zeros((0, 2), dtype=np.int64))


# Steps that find nothing to do return their input object, so the steps after them would
# recompute the same degrees, adjacency, dangling ends and paths. refine() attaches a memo
# dict to every graph it passes between steps (a private attribute: PWL is frozen and its
# arrays are never changed after construction); these graphs live only inside refine(),
# which drops the memo from the graph it returns, so no memo can go stale. Any other graph
# gets a throwaway dict (nothing is cached across calls of a public step). Tracked graphs are
# simple (see _tracked), which lets some steps take shortcuts that hold only there.
_MEMO = "_refine_memo"


def _memo(pwl: PWL) -> Dict:
    """The memo dict refine() attached to ``pwl``, or a throwaway one."""
    m = pwl.__dict__.get(_MEMO)
    return {} if m is None else m


def _track(pwl: PWL) -> PWL:
    """Attach a memo to a graph refine() is about to pass to its steps (once)."""
    if _MEMO not in pwl.__dict__:
        object.__setattr__(pwl, _MEMO, {})
    return pwl


def _untrack(pwl: PWL) -> PWL:
    """Drop the memo of the graph refine() returns (the caller owns it from now on)."""
    pwl.__dict__.pop(_MEMO, None)
    return pwl


def _cached(pwl: PWL, key: Hashable, make: Callable[[], Any]) -> Any:
    """``make()``, memoised under ``key`` for this graph."""
    memo = _memo(pwl)
    if key not in memo:
        memo[key] = make()
    return memo[key]


def _tracked(pwl: PWL) -> bool:
    """Whether refine() passes ``pwl`` between its steps. Such a graph is simple, its edges
    sorted (min, max) rows in increasing order: clean's output is, and every step keeps it so
    (``_simple_edges``, or a subset of the edges renumbered in order)."""
    return _MEMO in pwl.__dict__


def _frozen(a: np.ndarray) -> np.ndarray:
    """``a`` made read-only: memoised arrays are shared between steps."""
    a.setflags(write=False)
    return a


def _degrees(pwl: PWL) -> np.ndarray:
    """:meth:`PWL.degrees`, memoised."""
    return _cached(pwl, "deg", lambda: _frozen(pwl.degrees()))


def _slot_order(pwl: PWL) -> np.ndarray:
    """The edge-end slots (slot 2k + s: end s of edge k) sorted by vertex, stable; memoised."""
    return _cached(pwl, "slots", lambda: _frozen(pwl.edges.ravel().argsort(kind="stable")))


def _adjacency_of(pwl: PWL) -> Tuple[np.ndarray, np.ndarray]:
    """CSR neighbour lists (indptr, indices) of ``pwl``, memoised; built from the slot order
    :func:`_path_summary` shares. Its users (the walks of :func:`_chain_back`, the hooks of
    :func:`trim_hooks`) look at vertices of degree 1 or 2 whose neighbours they tell apart by
    value, so the order within a list does not matter."""
    def make() -> Tuple[np.ndarray, np.ndarray]:
        deg = _degrees(pwl)
        ptr = np.concatenate([[0], deg.cumsum()])
        return _frozen(ptr), _frozen(pwl.edges.ravel()[_slot_order(pwl) ^ 1])
    return _cached(pwl, "adj", make)


def _neighbour_sums(pwl: PWL) -> np.ndarray:
    """Each vertex's sum of neighbours, memoised. In a simple graph that is a degree-1
    vertex's neighbour, and a degree-2 vertex's other neighbour plus the one it is entered
    from, with no sorting (the float sums of vertex ids are exact integers)."""
    e, n = pwl.edges, pwl.num_vertices
    return _cached(pwl, "nsum", lambda: _frozen(np.bincount(e.ravel(), weights=e[:, ::-1].ravel(),
                                                            minlength=n).astype(np.int64)))


def _end_pairs(pwl: PWL, ends: np.ndarray, radius: float) -> np.ndarray:
    """``cKDTree(v[ends]).query_pairs(radius)`` for the degree-1 vertices ``ends``, memoised."""
    tree = _cached(pwl, "end_tree", lambda: cKDTree(pwl.vertices.take(ends, axis=0)))
    return _cached(pwl, ("end_pairs", radius),
                   lambda: _frozen(tree.query_pairs(radius, output_type="ndarray")))


def _vertex_tree(pwl: PWL) -> cKDTree:
    """A KD-tree of all vertices, memoised (bridge and close_ends often query the same graph)."""
    return _cached(pwl, "tree", lambda: cKDTree(pwl.vertices))


def _chain_back(ends: np.ndarray, ptr: np.ndarray, nbr: np.ndarray, deg: np.ndarray,
                steps: int) -> Tuple[np.ndarray, np.ndarray]:
    """Walk from each degree-1 vertex into the graph through degree-2 vertices (all at once).

    Returns the vertex each walk reached and its tail, the vertices it visited (its end first;
    rows padded with -1). A walk takes the first neighbour it did not come from and stops
    after ``steps`` edges, at a vertex of degree != 2, or where it cannot go on (no such
    neighbour, or back at its end), so there are at most ``steps`` vectorised moves.
    """
    tails = np.full((len(ends), max(steps, 0) + 1), -1, dtype=np.int64)
    tails[:, 0] = ends
    cur, prev = ends.copy(), np.full(len(ends), -1, dtype=np.int64)
    live = np.arange(len(ends))  # walks still going; their vertex has degree 1 (ends) or 2
    for s in range(1, steps + 1):
        if len(live) == 0:
            break
        c, p = cur[live], prev[live]
        n0 = nbr[ptr[c]]
        n1 = nbr[ptr[c] + deg[c] - 1]  # the second neighbour (the first again at degree 1)
        nxt = np.where(n0 != p, n0, np.where(n1 != p, n1, -1))
        go = (nxt >= 0) & (nxt != ends[live])
        live, nxt = live[go], nxt[go]
        prev[live] = cur[live]
        cur[live] = nxt
        tails[live, s] = nxt
        live = live[deg[nxt] == 2]
    return cur, tails


def _chain_back_simple(ends: np.ndarray, nsum: np.ndarray, deg: np.ndarray,
                       steps: int) -> Tuple[np.ndarray, np.ndarray]:
    """:func:`_chain_back` in a simple graph, from its :func:`_neighbour_sums`.

    There a degree-1 vertex has one neighbour and a degree-2 vertex one besides the vertex a
    walk came from (``nsum - prev``); a walk from a degree-1 end never comes back to it (that
    would take a third edge at the end's neighbour), so walks stop only after ``steps`` edges
    or at a vertex of degree != 2, as there: the same moves, at most ``steps`` of them.
    """
    tails = np.full((len(ends), max(steps, 0) + 1), -1, dtype=np.int64)
    tails[:, 0] = ends
    if steps < 1 or len(ends) == 0:
        return ends.copy(), tails
    prev, cur = ends.copy(), nsum[ends]  # the first move: to the end's only neighbour
    tails[:, 1] = cur
    live = (deg[cur] == 2).nonzero()[0]
    for s in range(2, steps + 1):
        if len(live) == 0:
            break
        c = cur[live]
        nxt = nsum[c] - prev[live]
        prev[live] = c
        cur[live] = nxt
        tails[live, s] = nxt
        live = live[deg[nxt] == 2]
    return cur, tails


def _dangling(pwl: PWL, steps: int) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Degree-1 vertices, their outward unit tangents (pointing out of the curve) and tails
    (see :func:`_chain_back`; memoised: shared, not to be modified)."""
    return _cached(pwl, ("dangling", steps), lambda: _dangling_uncached(pwl, steps))


def _walks(pwl: PWL, steps: int) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Degree-1 vertices with the vertex their :func:`_chain_back` walk of ``steps`` edges
    reached and its tail; memoised (shared by the tangents and the spur test)."""
    def make() -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        deg = _degrees(pwl)
        ends = _frozen((deg == 1).nonzero()[0])
        if len(ends) == 0:
            return ends, ends, _frozen(np.zeros((0, max(steps, 0) + 1), dtype=np.int64))
        if _tracked(pwl):
            back, tails = _chain_back_simple(ends, _neighbour_sums(pwl), deg, steps)
        else:
            ptr, nbr = _adjacency_of(pwl)
            back, tails = _chain_back(ends, ptr, nbr, deg, steps)
        return ends, _frozen(back), _frozen(tails)
    return _cached(pwl, ("walks", steps), make)


def _dangling_uncached(pwl: PWL, steps: int) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    ends, back, tails = _walks(pwl, steps)
    if len(ends) == 0:
        return ends, _frozen(np.zeros((0, 3))), tails
    t = pwl.vertices.take(ends, axis=0) - pwl.vertices.take(back, axis=0)
    norm = _row_norms(t)[:, None]
    t = np.divide(t, norm, out=np.zeros_like(t), where=norm > 0)
    return ends, _frozen(t), _frozen(tails)


# ---------------------------------------------------------------------- steps
def clean(pwl: PWL, resolution: int, merge_tol: float = DEFAULTS["merge_tol"]) -> PWL:
    """Merge coincident vertices (within ``merge_tol * l`` of a neighbour in a sort along a
    fixed oblique axis: exact duplicates always), drop self-loops, duplicate edges and
    isolated vertices."""
    v, e = pwl.vertices, pwl.edges
    if len(v) > 1 and merge_tol > 0:
        # Sort along a fixed oblique direction; coincident vertices have (nearly) equal keys,
        # so checking sorted neighbours finds them without a KD-tree (several times faster).
        tol = merge_tol * cube_size(resolution)
        order = (v @ _OBLIQUE).argsort(kind="stable")
        w = v.take(order, axis=0)
        same = _row_norms(np.diff(w, axis=0)) <= tol
        if same.any():
            cluster = np.concatenate([[0], (~same).cumsum()])  # runs of linked neighbours
            head = np.concatenate([[True], ~same]).nonzero()[0]
            rep = np.empty(len(v), dtype=np.int64)
            rep[order] = order[head[cluster]]
            e = rep[e]
    return _compact(v, _simple_edges(e))


def trim_hooks(pwl: PWL, resolution: int, hook_angle: float = DEFAULTS["hook_angle"]) -> PWL:
    """Drop end vertices that hook off their curve: a degree-1 vertex whose edge turns by
    more than ``hook_angle`` degrees from the direction of the two vertices before it.

    A stray cube next to a gap's end (a one-cube spur) makes the gap's end look like a curve
    interior and points the end's tangent sideways, so neither the tangent test nor the spur
    rule applies; without the hook the end is found and reconnected. One pass: each hook
    costs at most one cube of curve.
    """
    deg = _degrees(pwl)
    ends = (deg == 1).nonzero()[0]
    if len(ends) == 0:
        return pwl
    if _tracked(pwl):  # simple: an end's neighbour u, and u's other neighbour w, from sums
        nsum = _neighbour_sums(pwl)
        u = nsum[ends]
        ok = deg[u] == 2
        ends, u = ends[ok], u[ok]
        if len(ends) == 0:
            return pwl
        w = nsum[u] - ends
    else:
        ptr, nbr = _adjacency_of(pwl)
        u = nbr[ptr[ends]]
        ok = deg[u] == 2
        ends, u = ends[ok], u[ok]
        if len(ends) == 0:
            return pwl
        two = nbr[ptr[u][:, None] + np.arange(2)]  # u's two neighbours; w is the one that is not v
        w = np.where(two[:, 0] == ends, two[:, 1], two[:, 0])
    v = pwl.vertices
    vu = v.take(u, axis=0)
    d1 = vu - v.take(w, axis=0)
    d2 = v.take(ends, axis=0) - vu
    n1 = _row_norms(d1)
    n2 = _row_norms(d2)
    cosang = np.einsum("ij,ij->i", d1, d2) / np.maximum(n1 * n2, 1e-300)
    hook = (cosang < np.cos(np.radians(hook_angle))) & (n1 > 0) & (n2 > 0) & (deg[w] >= 1)
    if not hook.any():
        return pwl
    drop = np.zeros(pwl.num_vertices, dtype=bool)
    drop[ends[hook]] = True
    keep = ~drop.take(pwl.edges).any(axis=1)
    return _compact(v, pwl.edges.compress(keep, axis=0))


def reconnect(
    pwl: PWL,
    resolution: int,
    delta_r: float = DEFAULTS["delta_r"],
    consistency: float = DEFAULTS["consistency"],
    tangent_steps: int = DEFAULTS["tangent_steps"],
) -> PWL:
    """Paper step 1: join degree-1 vertices p1, p2 with |p1 p2| < delta_r l and
    t1.t2 + t2.t3 > consistency, where t1 / t3 are the curve tangents at p1 / p2 and t2 the
    unit vector p1 -> p2. Pairs are taken best-consistency first, each vertex at most once."""
    ends, out, _ = _dangling(pwl, tangent_steps)
    if len(ends) < 2:
        return pwl
    pos = pwl.vertices.take(ends, axis=0)
    pairs = _end_pairs(pwl, ends, delta_r * cube_size(resolution))
    if len(pairs) == 0:
        return pwl
    i, j = pairs[:, 0], pairs[:, 1]
    d = pos.take(j, axis=0) - pos.take(i, axis=0)
    dist = _row_norms(d)
    t2 = np.divide(d, dist[:, None], out=np.zeros_like(d), where=dist[:, None] > 0)
    # t1 = outward tangent at p1; t3 = tangent at p2 in the travel direction = -outward(p2).
    score = np.einsum("ij,ij->i", out.take(i, axis=0), t2) - np.einsum("ij,ij->i", out.take(j, axis=0), t2)
    ok = score > consistency
    new = _greedy_pairs(i[ok], j[ok], -score[ok], len(ends))
    if not new:
        return pwl
    return _graph(pwl.vertices, _with_edges(pwl, ends[np.asarray(new)], pwl.num_vertices))


def _greedy_pairs(i: np.ndarray, j: np.ndarray, cost: np.ndarray, n: int) -> List[Tuple[int, int]]:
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


def bridge(
    pwl: PWL,
    resolution: int,
    delta_r: float = DEFAULTS["delta_r"],
    bridge_tol: float = DEFAULTS["bridge_tol"],
    tangent_steps: int = DEFAULTS["tangent_steps"],
) -> PWL:
    """Close gaps the paper's tangent test cannot: lost corners and lost T-junctions.

    - Corner: two dangling ends whose tangent rays pass within ``bridge_tol * l`` of each
      other at most ``delta_r * l`` ahead of both (and are not parallel) are joined through a
      new vertex at the meeting point.
    - T-junction: a dangling end whose ray passes within ``bridge_tol * l`` of a vertex at
      most ``delta_r * l`` ahead (not on its own tail) is joined to the nearest such vertex.
    """
    ends, out, tails = _dangling(pwl, tangent_steps)
    if len(ends) == 0:
        return pwl
    l = cube_size(resolution)
    reach, tol = delta_r * l, bridge_tol * l
    v = pwl.vertices
    pos = v.take(ends, axis=0)
    new_v: List[np.ndarray] = []
    new_e: List[Tuple[int, int]] = []
    used = np.zeros(len(ends), dtype=bool)

    # Corners: closest approach of two rays p_a + s o_a, p_b + u o_b with s, u in (0, reach].
    if len(ends) >= 2:
        pairs = _end_pairs(pwl, ends, 2.0 * reach)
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
        owner, q = _ray_candidates(pwl, pos.take(free, axis=0), out.take(free, axis=0), reach, tol)
        if len(q):
            a = free[owner]
            d = v.take(q, axis=0) - pos.take(a, axis=0)
            oa = out.take(a, axis=0)
            s_ = np.einsum("ij,ij->i", d, oa)
            perp = _row_norms(d - s_[:, None] * oa)
            ok = (s_ > 0.0) & (s_ <= reach) & (perp <= tol)
            ok &= ~(tails.take(a, axis=0) == q[:, None]).any(axis=1)  # off the end's own tail
            if ok.any():
                a, q, dist = a[ok], q[ok], _row_norms(d.compress(ok, axis=0))
                order = np.lexsort((dist, a))  # per end, nearest first
                a, q = a[order], q[order]
                first = np.concatenate([[True], a[1:] != a[:-1]])
                new_e += [(int(ends[x]), int(y)) for x, y in zip(a[first].tolist(), q[first].tolist())]
    if not new_e:
        return pwl
    edges = _with_edges(pwl, np.asarray(new_e, dtype=np.int64), len(v) + len(new_v))
    if not new_v:
        return _graph(v, edges)
    extra = np.asarray(new_v).reshape(-1, 3)
    verts = np.concatenate([v, extra])
    # Meeting points of rays from finite points are finite but for float overflow; PWL
    # validates (and raises) in that case as it always did.
    return _graph(verts, edges) if np.isfinite(extra).all() else PWL(verts, edges)


def _ray_candidates(pwl: PWL, p: np.ndarray, o: np.ndarray, reach: float,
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
    v = pwl.vertices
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
    near = _vertex_tree(pwl).query_ball_point(p + 0.5 * reach * o, 0.5 * reach + tol)
    k = np.repeat(np.arange(len(p)), [len(x) for x in near])
    q = np.fromiter((i for x in near for i in x), dtype=np.int64, count=len(k))
    return k, q


def close_ends(
    pwl: PWL,
    resolution: int,
    delta_r: float = DEFAULTS["delta_r"],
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
    """
    ends, out, tails = _dangling(pwl, tangent_steps)
    if len(ends) == 0:
        return pwl
    reach = delta_r * cube_size(resolution)
    tol = bridge_tol * cube_size(resolution)
    v = pwl.vertices
    pos = v.take(ends, axis=0)
    new_e: List[Tuple[int, int]] = []
    used = np.zeros(len(ends), dtype=bool)
    if len(ends) >= 2:
        pairs = _end_pairs(pwl, ends, 2.0 * reach)
        if len(pairs):
            keep = ~(tails.take(pairs[:, 0], axis=0) == ends[pairs[:, 1]][:, None]).any(axis=1)
            pairs = pairs.compress(keep, axis=0).reshape(-1, 2)
            d = pos.take(pairs[:, 1], axis=0) - pos.take(pairs[:, 0], axis=0)
            dist = _row_norms(d)
            t2 = d / np.maximum(dist, 1e-300)[:, None]
            score = (np.einsum("ij,ij->i", out.take(pairs[:, 0], axis=0), t2)
                     - np.einsum("ij,ij->i", out.take(pairs[:, 1], axis=0), t2))
            # Any two ends within delta_r; ends facing each other (the paper's tangent test)
            # up to 2 delta_r - a gap of several lost cubes on one curve.
            ok = (dist < reach) | (score > consistency)
            pairs, dist = pairs.compress(ok, axis=0), dist[ok]
            for a, b in _greedy_pairs(pairs[:, 0], pairs[:, 1], dist, len(ends)):
                used[a] = used[b] = True
                new_e.append((int(ends[a]), int(ends[b])))
    rest = (~used).nonzero()[0]
    if len(rest):
        tree = _vertex_tree(pwl)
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
        return pwl
    return _graph(v, _with_edges(pwl, np.asarray(new_e, dtype=np.int64), len(v)))


def _path_summary(pwl: PWL) -> Tuple[np.ndarray, int, np.ndarray, np.ndarray]:
    """The paths of a simple graph without walking it (vectorised; memoised).

    Two edges belong to the same path exactly when they share a degree-2 vertex. Paths are
    numbered 0.. in order of their smallest edge index. Returns the path label of every edge,
    the number of paths, each path's two end vertices (P, 2) (-1 for loops of degree-2
    vertices) and each path's edge count.
    """
    return _cached(pwl, "paths", lambda: tuple(_frozen(a) if isinstance(a, np.ndarray) else a
                                                for a in _path_summary_uncached(pwl)))


def _path_summary_uncached(pwl: PWL) -> Tuple[np.ndarray, int, np.ndarray, np.ndarray]:
    e = pwl.edges
    m = len(e)
    deg = _degrees(pwl)
    ends = e.ravel()  # slot 2k + s is end s of edge k
    order = _slot_order(pwl)
    start = deg.cumsum() - deg  # each vertex's first place in `order`
    # Half-edge h = 2k + s runs along edge k from its end s to its end 1 - s, arriving
    # through slot h ^ 1. At a degree-2 vertex it goes on along the half-edge leaving from
    # the vertex's other slot; elsewhere it stops (points to itself). A path is the union of
    # the forward orbits of its edges' two half-edges (a loop: the whole cycle either way).
    h = np.arange(2 * m)
    first = start[(deg == 2).nonzero()[0]]
    sa, sb = order[first], order[first + 1]
    jump = h.copy()
    jump[sa ^ 1] = sb
    jump[sb ^ 1] = sa
    # Pointer doubling: after step k, low[h] is the smallest edge index within 2^k steps
    # ahead of h. Once a step changes nothing, no later one can (the minimum ahead is
    # already no larger than the one 2^k further), so low holds each whole orbit's minimum;
    # an orbit has at most 2m half-edges, so log2(2m) + 1 steps always suffice.
    low = h >> 1
    for _ in range(int(np.log2(max(2 * m, 1))) + 2):
        nxt = np.minimum(low, low[jump])
        if (nxt == low).all():
            break
        low, jump = nxt, jump[jump]
    low = np.minimum(low[0::2], low[1::2])  # smallest edge index of each edge's path
    rank = (low == h[:m]).cumsum()
    n_paths = int(rank[-1]) if m else 0
    label = rank[low] - 1
    # Path ends: edge ends at vertices of degree != 2, two per open path (none on a loop),
    # in slot order by vertex.
    inc_v = ends[order]
    term = (deg[inc_v] != 2).nonzero()[0]
    t_lab, t_v = label[order[term] >> 1], inc_v[term]
    o = t_lab.argsort(kind="stable")
    t_lab, t_v = t_lab[o], t_v[o]
    end_v = np.full((n_paths, 2), -1, dtype=np.int64)
    end_v[t_lab[0::2], 0] = t_v[0::2]
    end_v[t_lab[0::2], 1] = t_v[1::2]
    return label, n_paths, end_v, np.bincount(label, minlength=n_paths)


def _junction_paths(pwl: PWL) -> Tuple[np.ndarray, np.ndarray]:
    """The paths of :func:`_path_summary` that run between junctions (both end vertices of
    degree > 2; open, possibly from a junction back to itself), renumbered 0.. in their order
    there (by smallest edge index): each edge's number (their count for the other edges) and
    each path's end vertices (P, 2). Memoised.

    On a graph refine tracks (simple) without the whole decomposition: pointer doubling on
    the half-edges (as there) finds where each half-edge's path ends, without the minima;
    an open path's two last half-edges name it.
    """
    def make() -> Tuple[np.ndarray, np.ndarray]:
        deg = _degrees(pwl)
        if not _tracked(pwl):
            label, n_paths, end_v, _ = _path_summary(pwl)
            e0, e1 = end_v[:, 0], end_v[:, 1]
            cand = ((e0 >= 0) & (deg[e0] > 2) & (deg[e1] > 2)).nonzero()[0]  # loops (-1) masked off
            renum = np.full(n_paths, len(cand), dtype=np.int64)
            renum[cand] = np.arange(len(cand))
            return _frozen(renum[label]), _frozen(end_v[cand])
        e = pwl.edges
        m = len(e)
        ends = e.ravel()  # slot 2k + s is end s of edge k
        order = _slot_order(pwl)
        start = deg.cumsum() - deg  # each vertex's first place in `order`
        # Half-edge h = 2k + s runs along edge k from its end s, arriving through slot h ^ 1;
        # at a degree-2 vertex it goes on along the half-edge leaving from the other slot,
        # elsewhere it stops (points to itself), as in _path_summary.
        first = start[(deg == 2).nonzero()[0]]
        sa, sb = order[first], order[first + 1]
        jump = np.arange(2 * m)
        jump[sa ^ 1] = sb
        jump[sb ^ 1] = sa
        # After k doublings jump[h] is 2^k half-edges ahead or the last one; an open path has
        # at most m edges, so 2^k >= m - 1 reaches every path's last half-edge.
        for _ in range(int(m - 1).bit_length()):
            jump = jump[jump]
        far = ends[jump ^ 1]  # where each half-edge's path ends (on a closed loop: degree 2)
        cand = ((deg[far[0::2]] > 2) & (deg[far[1::2]] > 2)).nonzero()[0]
        if len(cand) == 0:
            return _frozen(np.zeros(m, dtype=np.int64)), _frozen(np.zeros((0, 2), dtype=np.int64))
        key = np.minimum(jump[2 * cand], jump[2 * cand + 1])  # one of its last half-edges: the path's name
        o = key.argsort(kind="stable")
        sk = key[o]
        new = np.concatenate([[True], sk[1:] != sk[:-1]])
        first_c = o[new]  # each path's first candidate edge (the smallest index), by key
        rank = np.empty(len(first_c), dtype=np.int64)
        rank[first_c.argsort()] = np.arange(len(first_c))  # paths by smallest edge index
        label = np.full(m, len(first_c), dtype=np.int64)
        label[cand[o]] = rank[new.cumsum() - 1]
        fe = cand[first_c]
        end_v = np.empty((len(first_c), 2), dtype=np.int64)
        end_v[rank, 0] = far[2 * fe + 1]  # beyond the edge's end 0 ...
        end_v[rank, 1] = far[2 * fe]  # ... and beyond its end 1
        return _frozen(label), _frozen(end_v)
    return _cached(pwl, "jpaths", make)


def remove_spurs(pwl: PWL, resolution: int, n_p: int = DEFAULTS["n_p"], brep: bool = False,
                 isolated: bool = True, brep_max: float = np.inf) -> PWL:
    """Paper step 2: remove paths from a degree-1 vertex to a vertex of degree != 2 (through
    degree-2 vertices) with fewer than ``n_p`` vertices; with ``brep`` also the longer paths
    from a degree-1 vertex to a junction (degree > 2) with fewer than ``brep_max`` vertices
    (default: all of them, the paper's B-Rep rule). Isolated open paths with at least ``n_p``
    vertices are kept either way (a curve whose ends were lost is still a curve); shorter
    isolated paths only with ``isolated`` (refine keeps them until the gap closure had its
    chance: a piece between two gaps is a curve's middle)."""
    deg = _degrees(pwl)
    if pwl.num_edges == 0 or not (deg == 1).any():
        return pwl  # no dangling vertex, no protruding path
    if not brep and _tracked(pwl) and isinstance(n_p, (int, np.integer)) and 3 <= n_p <= 16:
        return _remove_short_spurs(pwl, int(n_p), bool(isolated))
    label, n_paths, end_v, n_edges = _path_summary(pwl)
    open_ = end_v[:, 0] >= 0
    d0 = np.where(open_, deg[np.maximum(end_v[:, 0], 0)], 2)
    d1 = np.where(open_, deg[np.maximum(end_v[:, 1], 0)], 2)
    dangling = open_ & ((d0 == 1) | (d1 == 1))
    short = n_edges + 1 < n_p
    junction = np.maximum(d0, d1) > 2
    protruding = bool(brep) & junction & (n_edges + 1 < brep_max)
    drop_path = dangling & ((short & (junction | bool(isolated))) | protruding)
    if not drop_path.any():
        return pwl
    return _compact(pwl.vertices, pwl.edges.compress(~drop_path[label], axis=0))


def _remove_short_spurs(pwl: PWL, n_p: int, isolated: bool) -> PWL:
    """:func:`remove_spurs` without ``brep`` on a graph refine tracks (a simple graph: see
    :func:`_tracked`), by walks instead of the whole path decomposition.

    A protruding path has fewer than ``n_p`` vertices exactly when the walk of
    :func:`_chain_back` from its degree-1 end reaches a vertex of degree != 2 within
    ``n_p - 2`` edges (in a simple graph such a walk never stops early or turns back), and
    that vertex is the path's other end: a junction (degree > 2) or, for an isolated path,
    another degree-1 vertex. The edges dropped are the ones those walks crossed, which are
    the edges of the paths :func:`remove_spurs` drops.
    """
    deg = _degrees(pwl)
    ends, reached, tails = _walks(pwl, n_p - 2)
    d = deg[reached]
    drop = (d > 2) | (d == 1) if isolated else d > 2
    if not drop.any():
        return pwl
    rows = tails.compress(drop, axis=0)
    x, y = rows[:, :-1].ravel(), rows[:, 1:].ravel()
    step = y >= 0  # the walks' moves x -> y, each along an edge
    x, y = x[step], y[step]
    # The edges are sorted (min, max) rows (see _tracked): find the moves' among their keys.
    e, n = pwl.edges, pwl.num_vertices
    keep = np.ones(len(e), dtype=bool)
    keep[(e[:, 0] * n + e[:, 1]).searchsorted(np.minimum(x, y) * n + np.maximum(x, y))] = False
    return _compact(pwl.vertices, e.compress(keep, axis=0))


def merge_multipaths(pwl: PWL, resolution: int, delta_p: float = DEFAULTS["delta_p"]) -> PWL:
    """Paper step 3: of several paths joining the same two endpoints (degree > 2) whose
    symmetric mean vertex distance is below ``delta_p * l``, keep the shortest. A path from
    a junction back to itself that stays within ``delta_p * l`` of it is removed as well."""
    lim = delta_p * cube_size(resolution)
    if _memo(pwl).get(("merge_fixed", lim)):
        return pwl  # this step's own output, known to be its fixed point (see below)
    deg = _degrees(pwl)
    if pwl.num_edges == 0 or not (deg > 2).any():
        return pwl  # multi-paths need junctions
    # The candidates: paths between junctions (the same order as by _path_summary); label
    # n_paths marks the other edges.
    label, end_v = _junction_paths(pwl)
    n_paths = len(end_v)
    if n_paths == 0:
        return pwl
    v = pwl.vertices
    lo, hi = np.minimum(end_v[:, 0], end_v[:, 1]), np.maximum(end_v[:, 0], end_v[:, 1])
    inv, counts = _group(lo * (int(pwl.num_vertices) + 1) + hi)  # 1-D keys: fast grouping
    is_loop = lo == hi
    grouped = (counts[inv] > 1) & ~is_loop
    loops, multi = is_loop.nonzero()[0], grouped.nonzero()[0]
    if len(loops) == 0 and len(multi) == 0:
        return pwl
    # The edges (increasing index), edge lengths and sorted vertex ids of just the paths
    # compared below, all at once rather than path by path.
    need = np.zeros(n_paths + 1, dtype=bool)
    need[loops] = True
    need[multi] = True
    e_need = need[label].nonzero()[0]
    e_need = e_need[label[e_need].argsort(kind="stable")]  # by path, then edge index
    lab = label[e_need]
    ends = pwl.edges.take(e_need, axis=0)
    lengths_need = _row_norms(v.take(ends[:, 1], axis=0) - v.take(ends[:, 0], axis=0))  # as PWL.edge_lengths
    n_v = int(pwl.num_vertices)
    vkey = _unique(np.repeat(lab, 2) * n_v + ends.ravel())
    vids = vkey % n_v
    p_need = need.nonzero()[0].tolist()
    e_cut = np.concatenate([[0], np.diff(lab).nonzero()[0] + 1, [len(lab)]]).tolist()
    v_cut = np.concatenate([[0], np.diff(vkey // n_v).nonzero()[0] + 1, [len(vkey)]]).tolist()
    length = {p: float(lengths_need[i:j].sum()) for p, i, j in zip(p_need, e_cut, e_cut[1:])}
    pts = {p: v.take(vids[i:j], axis=0) for p, i, j in zip(p_need, v_cut, v_cut[1:])}  # each path's vertices, once

    drop = np.zeros(n_paths + 1, dtype=bool)
    for p in loops.tolist():
        if np.max(_row_norms(pts[p] - v[end_v[p, 0]])) < lim:
            drop[p] = True
    groups: Dict[int, List[int]] = {}
    for p, g in zip(multi.tolist(), inv[grouped].tolist()):
        groups.setdefault(g, []).append(p)
    for paths in groups.values():
        kept: List[int] = []
        for p in sorted(paths, key=length.__getitem__):  # shortest first (stable: ties by path)
            if any(_closer_than(pts[p], pts[q], lim) for q in kept):
                drop[p] = True
            else:
                kept.append(p)
    if not drop.any():
        return pwl
    out = _compact(v, pwl.edges.compress(~drop[label], axis=0))
    # The dropped paths end at junctions; where each keeps degree > 2, the other paths stay
    # as they were (same ends, edges and vertices in the same order), so a second pass finds
    # the same groups less the dropped paths: the kept ones, which it keeps again (each was
    # compared with the same shorter kept paths), and the same far loops. It would return
    # its input, so refine's next round need not run it on this output.
    hit = end_v[drop[:n_paths]].ravel()
    if _tracked(pwl) and bool(np.all(deg[hit] - np.bincount(hit, minlength=len(deg))[hit] > 2)):
        _memo(_track(out))[("merge_fixed", lim)] = True
    return out


def _closer_than(a: np.ndarray, b: np.ndarray, lim: float) -> bool:
    """``_mean_distance(a, b) < lim``, without the |a| x |b| distances where a lower bound
    already reaches ``lim``.

    Each point's nearest point of the other set is at least as far as that set's bounding
    box, so half the mean distance from the larger set to the smaller set's box bounds the
    symmetric mean from below. Both are sums of a few hundred rounded terms at most (relative
    error far below 1e-12), so a bound above ``lim`` by the 1e-9 margin decides exactly what
    the full computation would; far-apart long paths are the common case it saves.
    """
    if len(a) * len(b) > 256:
        if len(a) < len(b):
            a, b = b, a
        gap = np.maximum(np.maximum(b.min(axis=0) - a, a - b.max(axis=0)), 0.0)
        bound = 0.5 * float(np.add.reduce(np.sqrt(np.add.reduce(gap * gap, axis=1)))) / len(a)
        if bound >= lim * (1.0 + 1e-9):
            return False
    return _mean_distance(a, b) < lim


def _mean_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric mean nearest-vertex distance between two small point sets."""
    # Squared distances summed as np.linalg.norm does; the square root only of the minima
    # (monotone, so the same values), not of the whole matrix.
    d = a[:, None, :] - b[None, :, :]
    sq = np.add.reduce(d * d, axis=2)
    # np.add.reduce(x) / len(x) is what ndarray.mean computes, without its Python wrapper.
    ra, rb = np.sqrt(sq.min(axis=1)), np.sqrt(sq.min(axis=0))
    return 0.5 * float(np.add.reduce(ra) / len(ra) + np.add.reduce(rb) / len(rb))


def _components(k: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Connected components of nodes 0..k-1 joined by edges (a, b): each node's label is the
    smallest node of its component.

    Vectorised label propagation (with pointer jumping) instead of scipy's csgraph, whose
    set-up costs far more than these few small clusters. After t passes a node's label is
    at most the smallest node within t edges, and labels only ever name nodes of their own
    component, so k passes reach the fixed point (in practice two or three).
    """
    lab = np.arange(k)
    for _ in range(k + 1):
        low = np.minimum(lab[a], lab[b])
        new = lab.copy()
        np.minimum.at(new, a, low)
        np.minimum.at(new, b, low)
        new = new[new]  # pointer jumping: a label's own label is no larger and in the same component
        if np.array_equal(new, lab):
            break
        lab = new
    return lab


def _on_short_cycle(n: int, e: np.ndarray) -> np.ndarray:
    """Which edges (u, w) of a simple graph lie on a triangle or a square.

    Enumerates the pairs (x, y) with x ~ u, y ~ w, x != w, y != u: x == y closes a triangle,
    an edge x ~ y a square. Vectorised; graphs too dense for that (more than 2e6 pairs) use
    walk counts instead: (A^2)_uw > 0, or (A^3)_uw above the deg(u) + deg(w) - 1
    back-and-forth walks.
    """
    # Neighbour lists (their order does not matter here: only which pairs exist).
    flat = e.ravel()
    deg = np.bincount(flat, minlength=n)
    ptr = deg.cumsum() - deg
    nbr = flat[flat.argsort(kind="stable") ^ 1]
    u, w = e[:, 0], e[:, 1]
    pairs = deg[u] * deg[w]
    total = int(pairs.sum())
    if total > 2_000_000:
        a = csr_matrix((np.ones(len(e)), (u, w)), shape=(n, n))
        a = a + a.T
        a2 = a @ a
        a3 = a2 @ a
        return (np.asarray(a2[u, w]).ravel() > 0) | (np.asarray(a3[u, w]).ravel() - (deg[u] + deg[w] - 1) > 0)
    eid = np.repeat(np.arange(len(e)), pairs)
    k = np.arange(total) - np.repeat(pairs.cumsum() - pairs, pairs)
    cw = deg[w][eid]
    kx, ky = np.divmod(k, cw)
    x = nbr[ptr[u][eid] + kx]
    y = nbr[ptr[w][eid] + ky]
    valid = (x != w[eid]) & (y != u[eid])
    tri = valid & (x == y)
    keys = np.sort(np.minimum(u, w) * n + np.maximum(u, w))
    q = np.minimum(x, y) * n + np.maximum(x, y)
    pos = np.minimum(keys.searchsorted(q), max(len(keys) - 1, 0))  # searchsorted is >= 0
    sq = valid & (x != y) & (keys[pos] == q)
    return np.bincount(eid[tri | sq], minlength=len(e)) > 0


def _junction_on_short_cycle(pwl: PWL) -> bool:
    """Whether a triangle or square of the simple graph ``pwl`` passes through a vertex of
    degree > 2 (memoised).

    For a junction j with neighbours x_1..x_d, list the x_i and, for each i, the neighbours
    of x_i other than j. Each part has no repeats (simple graph, no loops: x_i is not its own
    neighbour), so a value listed twice is an x_k beside some x_i (k != i: the triangle
    j x_i x_k) or a vertex y != j beside two x_i (the square j x_i y x_k); conversely such a
    triangle or square lists that vertex twice. All junctions at once, as keys j * n + vertex:
    the neighbours of junctions from their edges, a degree-2 x's other neighbour from the
    :func:`_neighbour_sums`, a junction x's from the junctions' own lists.
    """
    def make() -> bool:
        deg = _degrees(pwl)
        flat = pwl.edges.ravel()  # slot 2k + s is end s of edge k
        slot = (deg > 2)[flat].nonzero()[0]  # the edge ends at junctions
        j1, x = flat[slot], flat[slot ^ 1]  # (junction, neighbour) pairs
        dx = deg[x]
        two = dx == 2
        j2 = j1[two]
        n = int(pwl.num_vertices)
        parts = [j1 * n + x, j2 * n + (_neighbour_sums(pwl)[x[two]] - j2)]
        jx = (dx > 2).nonzero()[0]
        if len(jx):  # x a junction too: its neighbours are the pairs (x, z), z != j
            order = j1.argsort(kind="stable")
            by_j, nb = j1[order], x[order]
            lo, hi = by_j.searchsorted(x[jx]), by_j.searchsorted(x[jx], side="right")
            cnt = hi - lo
            own = np.repeat(jx, cnt)
            z = nb[np.repeat(lo - (cnt.cumsum() - cnt), cnt) + np.arange(int(cnt.sum()))]
            jj = j1[own]
            parts.append((jj * n + z)[z != jj])
        keys = np.concatenate(parts)
        keys.sort()
        return bool((keys[1:] == keys[:-1]).any())
    return _cached(pwl, "junction_cycle", make)


def collapse_small_cycles(pwl: PWL, resolution: int, cycle_radius: float = DEFAULTS["cycle_radius"]) -> PWL:
    """Contract triangles and squares lying in one 2x2x2 block of cubes to a single vertex.

    Edges on a triangle or a square are found by :func:`_on_short_cycle` (on a graph refine
    tracks, only once :func:`_junction_on_short_cycle` says there is one to find). Clusters
    of such edges whose vertices all lie within ``cycle_radius * l`` of their centroid become
    one vertex at that centroid; larger clusters (parallel double tracks) are left to
    :func:`merge_multipaths`.
    """
    n, e_all = pwl.num_vertices, pwl.edges
    if len(e_all) < 3:
        return pwl
    # A short cycle is a component of its own (all degree 2: a loop smaller than a cube,
    # left alone) or passes through a junction and lies within two edges of it: count walks
    # on that neighbourhood only (a few percent of a grid's graph).
    near = _degrees(pwl) >= 3
    if not near.any():
        return pwl
    # Every short cycle among the edges `e` below passes through a junction of pwl (an
    # all-degree-2 cycle is a component without one, so none of its vertices is near), and
    # is one of pwl (a subgraph's cycle): with none through a junction, `on` is all False.
    if _tracked(pwl) and not _junction_on_short_cycle(pwl):
        return pwl
    a, b = e_all[:, 0], e_all[:, 1]
    for _ in range(2):  # two hops: the far end of every edge with a near end
        hit = near.copy()
        hit[b[near[a]]] = True
        hit[a[near[b]]] = True
        near = hit
    e = e_all.compress(near[a] & near[b], axis=0)
    if len(e) < 3:
        return pwl
    on = _on_short_cycle(n, e)
    if not on.any():
        return pwl
    # Clusters: the components of the short-cycle edges, each as its sorted vertex ids (they
    # are disjoint, so the order they are taken in does not matter).
    cu, cw = e[on, 0], e[on, 1]
    nodes = _unique(np.concatenate([cu, cw]))
    lab = _components(len(nodes), nodes.searchsorted(cu), nodes.searchsorted(cw))
    order = lab.argsort(kind="stable")
    members, lab = nodes[order], lab[order]
    cut = np.concatenate([[0], np.diff(lab).nonzero()[0] + 1, [len(lab)]]).tolist()
    clusters = [members[i:j] for i, j in zip(cut, cut[1:])]
    v = pwl.vertices.copy()
    rep = np.arange(n)
    lim = cycle_radius * cube_size(resolution)
    changed = False
    for idx in clusters:
        centre = v[idx].mean(axis=0)
        if np.max(_row_norms(v[idx] - centre)) > lim:
            continue
        rep[idx] = idx[0]
        v[idx[0]] = centre
        changed = True
    if not changed:
        return pwl
    return _compact(v, _simple_edges(rep[e_all]), validate=True)  # centroids: see PWL's checks


# ---------------------------------------------------------------------- driver
def refine(pwl: PWL, resolution: int, **options) -> PWL:
    """Refine a PWL graph to a fixed point of the steps in the module docstring.

    ``options`` override :data:`DEFAULTS` (unknown names raise ``ValueError``). Never raises
    on a valid :class:`PWL` and always terminates: every step is a finite pass, and the
    rounds stop when a round changes nothing or after ``max_rounds``.
    """
    if not isinstance(pwl, PWL):
        raise TypeError(f"refine expects a PWL, got {type(pwl).__name__}")
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) or resolution < 1:
        raise ValueError(f"resolution must be a positive int, got {resolution!r}")
    unknown = set(options) - set(DEFAULTS)
    if unknown:
        raise ValueError(f"unknown refine option(s): {sorted(unknown)}; known: {sorted(DEFAULTS)}")
    o = {**DEFAULTS, **options}
    r = int(resolution)
    g = _track(clean(pwl, r, o["merge_tol"]))
    steps = [
        lambda g: collapse_small_cycles(g, r, o["cycle_radius"]),
        lambda g: trim_hooks(g, r, o["hook_angle"]),
        lambda g: reconnect(g, r, o["delta_r"], o["consistency"], o["tangent_steps"]),
        lambda g: remove_spurs(g, r, o["n_p"], brep=False, isolated=False),
        lambda g: bridge(g, r, o["delta_r"], o["bridge_tol"], o["tangent_steps"]),
        lambda g: remove_spurs(g, r, o["n_p"], brep=False, isolated=False),
    ]
    if o["brep"]:
        steps.append(lambda g: close_ends(g, r, o["delta_r"], o["tangent_steps"], o["consistency"], o["bridge_tol"]))
    steps += [lambda g: remove_spurs(g, r, o["n_p"], brep=False), lambda g: merge_multipaths(g, r, o["delta_p"])]
    # Rounds of repairs until a round changes nothing. They terminate: each step is a finite
    # pass, and the loop is capped at max_rounds anyway. Steps return their input object
    # unchanged when they have nothing to do, which is how changes are detected. A step is
    # a deterministic function of its input graph: given the very graph it had last round
    # (the steps after a round's last change, in the round that confirms the fixed point),
    # its last result is reused instead of recomputed.
    last: List[Tuple[PWL, PWL]] = [None] * len(steps)  # type: ignore[list-item]
    for _ in range(int(o["max_rounds"])):
        start = g
        for i, step in enumerate(steps):
            if last[i] is not None and last[i][0] is g:
                g = last[i][1]
                continue
            out = _track(step(g))
            last[i] = (g, out)
            g = out
        if g is start:
            break
    if o["brep"]:
        # Long protruding paths go once, after the repairs: removing two at one junction can
        # leave a new free end there, and peeling again would eat the real curve behind it.
        h = remove_spurs(g, r, o["n_p"], brep=True, brep_max=o["protrusion_max"])
        if h is not g:
            g = merge_multipaths(_track(h), r, o["delta_p"])
    return _untrack(g)
