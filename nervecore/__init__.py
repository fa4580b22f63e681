"""nervecore: sharp feature curves of CAD point clouds with NerVE (neural volumetric edges).

The pipeline, one module a step::

    points --(backend network)--> NerveGrid --to_pwl--> PWL --refine--> PWL --extract_curves--> [Curve]
    curves --encode--> NerveGrid            (ground truth, training, round-trip checks)

This package is pure NumPy/SciPy; network backends live in separate packages and are
imported only when asked for by name.
"""

from . import metrics
from .curves import Curve
from .encode import encode
from .curve_extraction import extract_curves
from .grid import NerveGrid
from .model import Model, create_model, load_model
from .pipeline import Result, extract, from_grid
from .pwl import PWL, to_pwl
from .refine import refine
from .transform import Normalization, normalization_for

__version__ = "0.1.0"

__all__ = [
    "Curve",
    "Model",
    "NerveGrid",
    "Normalization",
    "PWL",
    "Result",
    "create_model",
    "encode",
    "extract",
    "extract_curves",
    "from_grid",
    "load_model",
    "metrics",
    "normalization_for",
    "refine",
    "to_pwl",
]
