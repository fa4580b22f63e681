"""The grid stage: the NerVE grid, its frame, and the two ways across it.

    curves --encode--> NerveGrid --to_pwl--> PWL

- :class:`NerveGrid` (``nervegrid``): occupancy, face orientations and cube points of an r^3
  grid over [-1, 1]^3, with its :class:`Normalization` back to the input frame
  (``normalization``);
- :func:`encode` (``encoding``): polylines in the grid frame -> exact ground-truth grid;
- :func:`to_pwl` and :class:`PWL` (``pwl``): the grid's piecewise-linear graph.
"""

from .encoding import as_polylines, check_curves, check_finite_polylines, encode
from .nervegrid import NerveGrid, cube_centers, cube_index, cube_size, lower_neighbour_occupied
from .normalization import MAX_MAGNITUDE, Normalization, check_scale, normalization_for
from .pwl import PWL, resample_segments, to_pwl

__all__ = [
    "MAX_MAGNITUDE",
    "NerveGrid",
    "Normalization",
    "PWL",
    "as_polylines",
    "check_curves",
    "check_finite_polylines",
    "check_scale",
    "cube_centers",
    "cube_index",
    "cube_size",
    "encode",
    "lower_neighbour_occupied",
    "normalization_for",
    "resample_segments",
    "to_pwl",
]
