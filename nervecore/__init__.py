"""nervecore: sharp feature curves of CAD point clouds with NerVE (neural volumetric edges).

The pipeline, one sub-package a step (``grid``, ``refine``, ``fitting``)::

    points --(backend network)--> NerveGrid --to_pwl--> PWL --refine--> PWL --extract_curves--> [Curve]
    curves --encode--> NerveGrid            (ground truth, training, round-trip checks)

This package is pure NumPy/SciPy; network backends live in separate packages and are
imported only when asked for by name.
"""

from . import metrics
from .curves import Curve
from .fitting import extract_curves
from .grid import PWL, NerveGrid, Normalization, encode, normalization_for, to_pwl
from .network import Model, create_model, load_model
from . import model  # noqa: F401,E402  (compatibility: nervecore.model re-exports nervecore.network)
from .pipeline import Result, extract, from_grid
from .refine import refine

__version__ = "0.1.0"

# Sub-packages reached as attributes (``nervecore.io.save_curves``, ``nervecore.data.read_points``)
# without importing them, and what they import, until first use.
_LAZY = ("io", "data", "plot", "evaluation", "samples", "cad_export")


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))

__all__ = [
    "Curve",
    "Model",
    "NerveGrid",
    "Normalization",
    "PWL",
    "Result",
    "create_model",
    "data",
    "encode",
    "extract",
    "extract_curves",
    "from_grid",
    "io",
    "load_model",
    "metrics",
    "normalization_for",
    "refine",
    "to_pwl",
]
