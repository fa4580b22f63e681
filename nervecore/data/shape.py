"""``Shape``: one training or evaluation sample (surface points + ground-truth feature curves).

Every source (synthetic parts, STEP files, ABC meshes, the dev set) produces a ``Shape``, so
the dataset builder, the augmentations and the backends see one type. Points and curves
share one frame, the *shape frame*; ``transform`` (and ``rotation``, after a random
rotation) map the source's own frame into it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import List, Optional, Sequence

import numpy as np

from ..grid import Normalization

__all__ = ["Shape", "CURVE_KINDS", "KIND_CODES", "kind_code", "kind_from_code"]

#: The curve kinds a ``Shape`` may carry.
CURVE_KINDS = ("line", "circle", "arc", "bspline", "ellipse")

#: Integer codes stored in sample files. 1-4 are the dev set's ``curve_type`` codes.
KIND_CODES = {"bspline": 1, "line": 2, "circle": 3, "arc": 4, "ellipse": 5}
_CODE_KINDS = {v: k for k, v in KIND_CODES.items()}


def kind_code(kind: str) -> int:
    """The integer code of a curve kind (``ValueError`` for an unknown kind)."""
    try:
        return KIND_CODES[kind]
    except KeyError:
        raise ValueError(f"unknown curve kind {kind!r}; expected one of {CURVE_KINDS}") from None


def kind_from_code(code: int) -> str:
    """The curve kind of an integer code (``ValueError`` for an unknown code)."""
    try:
        return _CODE_KINDS[int(code)]
    except KeyError:
        raise ValueError(f"unknown curve type code {code!r}; expected one of {sorted(_CODE_KINDS)}") from None


@dataclass
class Shape:
    """Surface samples and sharp feature curves of one part, in one frame.

    points:    (N, 3) float32 surface samples.
    curves:    list of (k, 3) float64 polylines (k >= 2); a closed curve repeats its first point.
    kinds:     one of :data:`CURVE_KINDS` per curve.
    normals:   optional (N, 3) float32 unit outward normals of ``points``.
    transform: ``shape = transform.to_grid(source @ rotation.T)`` (rotation = identity if None).
    rotation:  optional (3, 3) rotation applied to the source frame before ``transform``.
    name:      an identifier (file stem, ``synth_0000042``...).
    meta:      JSON-serialisable extras (generator family, seed, timings...).
    """

    points: np.ndarray
    curves: List[np.ndarray]
    kinds: List[str]
    normals: Optional[np.ndarray] = None
    transform: Normalization = field(default_factory=Normalization)
    rotation: Optional[np.ndarray] = None
    name: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        where = f"shape {self.name!r}: " if self.name else "shape: "
        pts = np.asarray(self.points, dtype=np.float32)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"{where}points must be an (N, 3) array, got shape {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError(f"{where}points contain NaN or inf")
        self.points = pts
        curves = [np.asarray(c, dtype=np.float64) for c in self.curves]
        for i, c in enumerate(curves):
            if c.ndim != 2 or c.shape[1] != 3 or len(c) < 2:
                raise ValueError(f"{where}curve {i} must be a (k >= 2, 3) array, got shape {c.shape}")
            if not np.all(np.isfinite(c)):
                raise ValueError(f"{where}curve {i} contains NaN or inf")
        self.curves = curves
        kinds = [str(k) for k in self.kinds]
        if len(kinds) != len(curves):
            raise ValueError(f"{where}{len(curves)} curves but {len(kinds)} kinds")
        for k in kinds:
            kind_code(k)
        self.kinds = kinds
        if self.normals is not None:
            nrm = np.asarray(self.normals, dtype=np.float32)
            if nrm.shape != pts.shape:
                raise ValueError(f"{where}normals shape {nrm.shape} does not match points {pts.shape}")
            if not np.all(np.isfinite(nrm)):
                raise ValueError(f"{where}normals contain NaN or inf")
            self.normals = nrm
        if self.rotation is not None:
            rot = np.asarray(self.rotation, dtype=np.float64).reshape(3, 3)
            if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6):
                raise ValueError(f"{where}rotation is not orthonormal")
            self.rotation = rot
        if not isinstance(self.transform, Normalization):
            raise ValueError(f"{where}transform must be a Normalization, got {type(self.transform).__name__}")

    @property
    def num_points(self) -> int:
        return len(self.points)

    @property
    def num_curves(self) -> int:
        return len(self.curves)

    def curve_points(self) -> np.ndarray:
        """All curve vertices stacked, (M, 3) float64 (empty (0, 3) without curves)."""
        if not self.curves:
            return np.zeros((0, 3))
        return np.concatenate(self.curves, axis=0)

    def curve_lengths(self) -> np.ndarray:
        """Arc length of every curve, (C,)."""
        return np.array([np.linalg.norm(np.diff(c, axis=0), axis=1).sum() for c in self.curves])

    def source_to_shape(self, x: np.ndarray) -> np.ndarray:
        """Map points (..., 3) from the source frame into the shape frame."""
        x = np.asarray(x, dtype=np.float64)
        if self.rotation is not None:
            x = x @ self.rotation.T
        return self.transform.to_grid(x)

    def shape_to_source(self, x: np.ndarray) -> np.ndarray:
        """Map points (..., 3) from the shape frame back into the source frame."""
        x = self.transform.to_input(x)
        if self.rotation is not None:
            x = x @ self.rotation
        return x

    def replace(self, **changes) -> "Shape":
        """A copy with some fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)

    def save(self, path) -> None:
        """Write the project's compressed ``.npz`` sample format (atomically)."""
        from .readers import save_sample

        save_sample(path, self)

    @classmethod
    def load(cls, path) -> "Shape":
        """Read a sample written by :meth:`save` (or a dev-set file)."""
        from .readers import load_sample

        return load_sample(path)


def normalize_together(
    points: np.ndarray, curves: Sequence[np.ndarray], extent: float = 0.95, extra: Optional[np.ndarray] = None
) -> Normalization:
    """Bounding-box centre to the origin and largest |coordinate| to ``extent``, over points,
    curve vertices and ``extra`` (e.g. mesh vertices) together."""
    from ..grid import normalization_for

    parts = [np.asarray(points, dtype=np.float64).reshape(-1, 3)]
    parts += [np.asarray(c, dtype=np.float64).reshape(-1, 3) for c in curves]
    if extra is not None:
        parts.append(np.asarray(extra, dtype=np.float64).reshape(-1, 3))
    return normalization_for(np.concatenate(parts, axis=0), extent=extent)
