"""The options of :func:`nervecore.fitting.extract_curves`: :data:`FIT_DEFAULTS` (distances
in units of the cube edge l, angles in degrees) and :class:`FitOptions`, built once from the
resolution with every length in grid units."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["FIT_DEFAULTS", "FitOptions"]

#: Defaults of the fitting options (distances in units of l, angles in degrees).
FIT_DEFAULTS = {
    # A cube point of an exact grid lies on its curve; learned or jittered points scatter by a
    # fraction of a cube (the benchmark jitters by 0.15 l, ~0.12 l across the curve). A quarter
    # cube RMS accepts twice that scatter; a fit missing any vertex by 3/4 of a cube is wrong.
    "fit_tol": 0.25,
    "fit_max": 0.75,
    # Sharp corner: the curve turns by more than this between chords 2 l long either side
    # (the same 45 degrees the paper's reconnection test sqrt(2) allows on average). 2 l chords
    # average out point noise; a circle must be smaller than ~2.5 l radius to turn that much.
    "corner_angle": 45.0,
    "corner_window": 2.0,
    # A primitive piece of a tangent-continuous chain needs this many vertices (shorter ones
    # mean the chain is freeform and becomes one B-spline).
    "min_piece": 4,
    # Joints between the line / arc pieces of a corner-free chain must be tangent-continuous
    # (fillets, slots) within this angle, half the corner angle (the end tangent of a short
    # arc fitted to jittered points is off by ~10 degrees); a chain whose pieces meet at kinks
    # is a freeform curve cut into primitives by the greedy fit, and becomes one B-spline.
    "smooth_angle": 22.5,
    # An arc turning by less than this is a line if it bows from its chord by less than
    # fit_max (learned grids bend long straight edges by ~half a cube, i.e. turns of a few
    # degrees: 4 degrees over 28 cubes), else no primitive (see primitives.prim); real fillets and
    # arcs turn far more.
    "flat_turn": 20.0,
    # An open chain that would be one B-spline is cut at its sharpest turn over the corner
    # window (at least split_turn degrees) into at most split_pieces lines and arcs, if they fit
    # (network grids round corners off over a few cubes, and polygons turn by 30-40 degrees:
    # two lines became one B-spline). Chosen on the held-out synthetic split (330 parts,
    # epoch-8 model): instance F1 0.615 -> 0.623 at 32768 points (recall 0.584 -> 0.595), 0.512
    # -> 0.520 at 4096, 0.508 -> 0.513 with noise l/4; B-splines 592 -> ~430; parametric CD and
    # HD unchanged. Free-form parts lose a little (F1 0.423 -> 0.413: true B-splines cut into
    # arcs; with no cap on the pieces free-form and blended parts together lost 0.016);
    # blended, plate, sheet and sketch parts gain most (+0.015-0.02). split_pieces 1: never.
    "split_turn": 25.0,
    "split_pieces": 3,
    "degree": 2,  # B-spline degree (the paper's "order 3")
    # False: one curve per path (line / circle / arc / B-spline), no primitive splitting -
    # the plain path search of the paper, kept as a baseline.
    "split": True,
}


@dataclass(frozen=True)
class FitOptions:
    """Every fitting option for one resolution; the ``*_len`` fields are the distances of
    :data:`FIT_DEFAULTS` times the cube edge ``l = 2 / resolution`` (grid units)."""

    resolution: int
    l: float
    fit_tol_len: float
    fit_max_len: float
    corner_angle: float
    corner_window_len: float
    min_piece: int
    smooth_angle: float
    flat_turn: float
    split_turn: float
    split_pieces: int
    degree: int
    split: bool

    @classmethod
    def build(cls, resolution: int, overrides: dict, check: bool = True) -> "FitOptions":
        """The options at ``resolution`` with ``overrides`` (names of :data:`FIT_DEFAULTS`)
        in place of the defaults; with ``check`` unknown names raise ``ValueError`` (as
        :func:`extract_curves` does), else they are ignored (as :func:`fit_path` does)."""
        if check:
            unknown = set(overrides) - set(FIT_DEFAULTS)
            if unknown:
                raise ValueError(f"unknown extract option(s): {sorted(unknown)}; known: {sorted(FIT_DEFAULTS)}")
        o = {**FIT_DEFAULTS, **overrides}
        l = 2.0 / resolution
        return cls(
            resolution=resolution,
            l=l,
            fit_tol_len=o["fit_tol"] * l,
            fit_max_len=o["fit_max"] * l,
            corner_angle=o["corner_angle"],
            corner_window_len=o["corner_window"] * l,
            min_piece=max(2, int(o["min_piece"])),
            smooth_angle=o["smooth_angle"],
            flat_turn=o["flat_turn"],
            split_turn=float(o["split_turn"]),
            split_pieces=max(1, int(o["split_pieces"])),
            degree=o["degree"],
            split=o["split"],
        )
