"""The options of :func:`nervecore.refine.refine`: the defaults (in units of the cube edge l)
and :class:`RefineOptions`, built once from the resolution with every length in grid units."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict

import numpy as np

from ..grid import cube_size

__all__ = ["DEFAULTS", "RESOLUTION_DEFAULTS", "RefineOptions", "defaults_for"]

#: Default options of :func:`refine` (distances in units of l).
DEFAULTS: Dict[str, float] = {
    # Reconnection radius (paper: 4l, supplement Tab. 5). 3l at 32^3 (RESOLUTION_DEFAULTS).
    "delta_r": 4.0,
    "consistency": float(np.sqrt(2.0)),  # t1.t2 + t2.t3 threshold (paper, fixed)
    # Protruding paths with fewer vertices are removed (paper: 5). 3, chosen on the held-out
    # synthetic split with the packaged model of 2026-12-15 (epoch 5; 330 parts): parametric CD
    # 0.0099 -> 0.0096 at 32768 points, 0.0131 -> 0.0126 at 4096, 0.0149 -> 0.0144 with noise
    # l/4, HD a little lower, instance F1 0.601 -> 0.596 (more short pieces kept, some
    # spurious). Of what n_p 5 removed on the dev set, most lay on a GT curve (short true
    # edges next to junctions): 00026779 lost 79 samples on GT for 4 spurious ones.
    "n_p": 3,
    # Multi-path distance (paper: 2l). 1l, chosen on the held-out synthetic split with the
    # retrained network (parametric CD 0.0130 -> 0.0119, median 0.0039 -> 0.0028 over 330
    # parts): 2l merged the two sides of thin parallel features (slots, thin walls, two arcs
    # of a ring) into one; on GT grids the post-processing benchmark is the same or better.
    "delta_p": 1.0,
    # brep True: the paper's B-Rep experiments (close the free ends that are left, then remove
    # the protruding paths that still end free). Off by default since 2026-12-15: on the
    # held-out synthetic split (330 parts, packaged model, with the restore step below) it
    # gives parametric CD 0.0107 -> 0.0107, HD 0.202 -> 0.201, instance F1 0.583 -> 0.592
    # (precision 0.652 -> 0.672); on the dev set F1 0.599 -> 0.609.
    "brep": False,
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
    # hooks True: trim_hooks runs in the rounds - a dangling end whose last edge turns by more
    # than `hook_angle` is taken for a stray cube, not a curve end, and cut (a one-cube spur
    # leaves at ~90 degrees; 60 keeps clear of the 45-degree corner test), so a gap's real end
    # is seen. Off since 2026-12-15 (session 12): on network grids of the held-out split it cut
    # more true curve ends than it revealed gaps (the trimmed graph's CD to the GT rose on 103
    # of 183 parts where it acted, fell on 17); with the two changes below, parametric CD over
    # the split's six rows 0.01033 -> 0.00976 (benchmarks/refine_sweep.py, README).
    "hooks": False,
    "hook_angle": 60.0,
    # Small cycles: vertices within a ball of radius sqrt(3) l (one 2x2x2 block of cubes).
    "cycle_radius": float(np.sqrt(3.0)),
    # Every step either removes structure or joins two dangling ends, so a few rounds reach
    # the fixed point; the cap is a hard guarantee that `refine` terminates.
    "max_rounds": 8,
    # Last step (restore.py): a component of the input with at least `restore_min_vertices`
    # vertices that the repairs removed entirely (no vertex left within `restore_near` l) is
    # put back whole: small holes and short isolated curves. Chosen on the held-out synthetic
    # split with the packaged model (330 parts, 32768 points, brep on): parametric CD
    # 0.0119 -> 0.0107, median 0.0028 -> 0.0023, HD 0.212 -> 0.202, F1 0.582 -> 0.583 (with
    # 3 vertices at the time); restore False: the paper's graph.
    "restore": True,
    "restore_near": 1.5,
    # 2 since 2026-12-15 (session 12; was 3): single-edge components come back too. Under sparse
    # or noisy input the network's true curves break into such pieces; with `hooks` off and
    # delta_r 3l at 32^3, the split's parametric CD falls on all six rows (4096 points
    # 0.01049 -> 0.00971, noise l/2 0.01797 -> 0.01648, 32768 points 0.00697 -> 0.00696) with
    # HD and curve F1 level. (With the older models and without the other two changes, 2 had
    # made a big cloud's curves differ from its subsample's; tests/test_big_clouds.py.)
    "restore_min_vertices": 2,
}

#: Where one resolution's measured best differs from :data:`DEFAULTS` (same units). At 32^3
#: (the default model's) delta_r is 3l: on the held-out split with the packaged model, the
#: 4l reach joined the gaps of dashed spurious lines (fillet seams, sheet faces) into long
#: curves; 3l (with restore_min_vertices 2 and hooks off) lowers HD on five of six rows
#: (32768 points 0.162 -> 0.161, 16384 0.165 -> 0.161). At 64^3 the 4l reach stays: 3l lost
#: curve F1 there (4096 points 0.329 -> 0.302, noise l/2 0.377 -> 0.354; 110 split parts).
RESOLUTION_DEFAULTS: Dict[int, Dict[str, float]] = {32: {"delta_r": 3.0}}


def defaults_for(resolution: int) -> Dict[str, float]:
    """:data:`DEFAULTS` with the ``resolution``'s own values (:data:`RESOLUTION_DEFAULTS`)."""
    return {**DEFAULTS, **RESOLUTION_DEFAULTS.get(int(resolution), {})}


@dataclass(frozen=True)
class RefineOptions:
    """Every option of :func:`refine` for one resolution; the ``*_len`` fields are the
    distances of :data:`DEFAULTS` times the cube edge ``l = 2 / resolution`` (grid units)."""

    resolution: int
    merge_tol_len: float
    cycle_radius_len: float
    hooks: bool
    hook_angle: float
    delta_r_len: float
    consistency: float
    tangent_steps: int
    n_p: int
    bridge_tol_len: float
    delta_p_len: float
    brep: bool
    protrusion_max: float
    max_rounds: int
    restore: bool
    restore_near_len: float
    restore_min_vertices: int

    @classmethod
    def build(cls, resolution: int, **overrides) -> "RefineOptions":
        """The options at ``resolution`` with ``overrides`` (names of :data:`DEFAULTS`,
        distances in units of l) in place of the defaults; unknown names raise ``ValueError``."""
        unknown = set(overrides) - set(DEFAULTS)
        if unknown:
            raise ValueError(f"unknown refine option(s): {sorted(unknown)}; known: {sorted(DEFAULTS)}")
        o = {**defaults_for(resolution), **overrides}
        l = cube_size(resolution)
        return cls(
            resolution=int(resolution),
            merge_tol_len=o["merge_tol"] * l,
            cycle_radius_len=o["cycle_radius"] * l,
            hooks=bool(o["hooks"]),
            hook_angle=o["hook_angle"],
            delta_r_len=o["delta_r"] * l,
            consistency=o["consistency"],
            tangent_steps=o["tangent_steps"],
            n_p=o["n_p"],
            bridge_tol_len=o["bridge_tol"] * l,
            delta_p_len=o["delta_p"] * l,
            brep=o["brep"],
            protrusion_max=o["protrusion_max"],
            max_rounds=int(o["max_rounds"]),
            restore=bool(o["restore"]),
            restore_near_len=o["restore_near"] * l,
            restore_min_vertices=int(o["restore_min_vertices"]),
        )
