"""PWL refinement (paper Sec. 3.3 and supplement A.2): repair the graph a grid decodes to.

A predicted grid's PWL graph has gaps (missing cubes or face flags), spurs (stray cubes),
parallel double tracks and tiny cycles around junctions. :func:`refine` runs small steps,
each a function of its own, in rounds until a round changes nothing:

0. :func:`clean` (once, first): coincident vertices, self-loops, duplicate edges, isolated
   vertices;
1. :func:`collapse_small_cycles`: triangles and squares inside one 2x2x2 block of cubes
   become one vertex (unless at most one edge leaves them: a small hole keeps its loop);
2. :func:`trim_hooks` (``hooks=True``; off by default since it cut more true curve ends than
   it revealed gaps): a one-cube hook at a dangling end (a stray cube beside a gap) is cut,
   so the gap's real end is seen;
3. :func:`reconnect`: the paper's step 1 - join two degree-1 vertices closer than
   ``delta_r`` whose tangents agree (``t1.t2 + t2.t3 > sqrt(2)``, supplement Fig. 10);
4. :func:`remove_spurs`: the paper's step 2 for short protruding paths (``n_p`` vertices);
5. :func:`bridge`: beyond the paper - a dangling end whose tangent ray meets another end's ray
   (a lost corner) or passes next to a vertex (a lost T-junction) within ``delta_r`` is joined;
6. :func:`close_ends` (``brep=True``, the paper's B-Rep option, off by default: no free ends): the ends still dangling are joined
   to the nearest end or vertex within ``delta_r`` (facing ends up to ``2 delta_r``);
7. :func:`merge_multipaths`: the paper's step 3 - of several paths between the same two
   endpoints closer than ``delta_p`` keep the shortest (with crease evidence from the
   caller, two that both lie on creases and are not one track stay).

After the rounds, with ``brep=True`` the protruding paths still ending free are removed, once
(the paper's B-Rep option), up to ``protrusion_max`` vertices long. Last, with ``restore``
(:func:`~nervecore.refine.restore.restore_lost_components`), components of the cleaned input
that the repairs removed entirely are put back whole (small holes, short isolated curves). All distances are options in units of the cube edge
``l = 2 / resolution`` (see :data:`DEFAULTS`, and :data:`RESOLUTION_DEFAULTS` for the values one
resolution measured differently), held in grid units by :class:`RefineOptions`.

The steps pass a :class:`SimpleGraph` between them, built once by the clean-up, whose
degrees, neighbour sums, walks and path summaries are cached on it (``graph``); each step is
also public on any :class:`PWL` (``cleanup``, ``gaps``, ``prune``).

Termination: every step is a single pass over finite arrays (the walks of
:meth:`SimpleGraph.walks` take at most ``tangent_steps`` steps), and the rounds are capped at ``max_rounds``; in
practice two or three rounds reach the fixed point, as steps that add edges only ever join
dangling vertices (each addition removes a degree-1 vertex) and the others only remove.
"""

from __future__ import annotations

from typing import List, Optional, Tuple

import numpy as np

from ..grid import PWL
from .cleanup import clean_graph, collapse_cycles
from .gaps import Gate, bridge_ends, close_free_ends, reconnect_ends, trim_end_hooks
from .graph import SimpleGraph
from .options import RefineOptions
from .prune import Creased, merge_paths, remove_protrusions
from .restore import restore_lost_components

__all__ = ["refine"]


def refine(pwl: PWL, resolution: int, gate: Optional[Gate] = None, creased: Optional[Creased] = None,
           **options) -> PWL:
    """Refine a PWL graph to a fixed point of the steps in the module docstring.

    ``options`` override :data:`DEFAULTS` (unknown names raise ``ValueError``). ``gate`` (a
    :data:`~nervecore.refine.gaps.Gate`) may veto the joins of reconnection and bridging,
    e.g. those the cloud shows crossing a flat face; ``creased`` (a
    :data:`~nervecore.refine.prune.Creased`) lets the multi-path merge keep two close paths
    that both lie on creases (a counterbore's two rims). Never raises
    on a valid :class:`PWL` and always terminates: every step is a finite pass, and the
    rounds stop when a round changes nothing or after ``max_rounds``.
    """
    if not isinstance(pwl, PWL):
        raise TypeError(f"refine expects a PWL, got {type(pwl).__name__}")
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) or resolution < 1:
        raise ValueError(f"resolution must be a positive int, got {resolution!r}")
    o = RefineOptions.build(int(resolution), **options)
    cleaned = clean_graph(pwl, o.merge_tol_len)
    out = refine_graph(cleaned, o, gate, creased).to_pwl()
    if o.restore:
        out = restore_lost_components(cleaned.to_pwl(), out, o.restore_near_len, o.restore_min_vertices)
    return out


def refine_graph(g: SimpleGraph, o: RefineOptions, gate: Optional[Gate] = None,
                 creased: Optional[Creased] = None) -> SimpleGraph:
    """The rounds of repairs of :func:`refine` on a clean graph ``g`` with options ``o`` (and
    the joins' ``gate`` and the merge's ``creased``; None: the graph's own rules)."""
    steps = [lambda g: collapse_cycles(g, o.cycle_radius_len)]
    if o.hooks:
        steps.append(lambda g: trim_end_hooks(g, o.hook_angle))
    steps += [
        lambda g: reconnect_ends(g, o.delta_r_len, o.consistency, o.tangent_steps, gate),
        lambda g: remove_protrusions(g, o.n_p, brep=False, isolated=False),
        lambda g: bridge_ends(g, o.delta_r_len, o.bridge_tol_len, o.tangent_steps, gate),
        lambda g: remove_protrusions(g, o.n_p, brep=False, isolated=False),
    ]
    if o.brep:
        steps.append(lambda g: close_free_ends(g, o.delta_r_len, o.tangent_steps, o.consistency, o.bridge_tol_len))
    steps += [lambda g: remove_protrusions(g, o.n_p, brep=False), lambda g: merge_paths(g, o.delta_p_len, creased)]
    # Rounds of repairs until a round changes nothing. They terminate: each step is a finite
    # pass, and the loop is capped at max_rounds anyway. Steps return their input object
    # unchanged when they have nothing to do, which is how changes are detected. A step is
    # a deterministic function of its input graph: given the very graph it had last round
    # (the steps after a round's last change, in the round that confirms the fixed point),
    # its last result is reused instead of recomputed.
    last: List[Tuple[SimpleGraph, SimpleGraph]] = [None] * len(steps)  # type: ignore[list-item]
    for _ in range(o.max_rounds):
        start = g
        for i, step in enumerate(steps):
            if last[i] is not None and last[i][0] is g:
                g = last[i][1]
                continue
            out = step(g)
            last[i] = (g, out)
            g = out
        if g is start:
            break
    if o.brep:
        # Long protruding paths go once, after the repairs: removing two at one junction can
        # leave a new free end there, and peeling again would eat the real curve behind it.
        h = remove_protrusions(g, o.n_p, brep=True, brep_max=o.protrusion_max)
        if h is not g:
            g = merge_paths(h, o.delta_p_len, creased)
    return g
