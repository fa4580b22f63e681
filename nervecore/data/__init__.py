"""Data for NerVE: synthetic CAD parts, readers, augmentation and dataset builds.

Everything here works on :class:`Shape` (points + sharp feature curves + kinds, one frame).
OpenCascade (for synthetic parts and STEP files) is optional: install ``nervecore[cad]``;
it is imported only when a function needs it.

    shape = synthetic_shape(seed=0)                    # a random part on a real B-Rep kernel
    shape = warehouse_shape(seed=0)                    # a standard part (bd_warehouse: nervecore[parts])
    shape = from_step("part.step")                     # the same ground truth from a STEP file
    shape = from_abc("x_trimesh_000.obj", "x_features_000.yml")
    points = read_points("scan.ply")                   # .ply .xyz .txt .npy .npz .obj
    noisy = augment(shape, [Rotate(), Resample(8192), Noise(0.25, resolution=32)], seed=1)
    build("synthetic", "data/synth", count=1000, workers=2)   # or `nervecore dataset build`
    for sample in Dataset("data/synth", resolution=32): sample.points, sample.curves, sample.grid
"""

from .augment import AxisSymmetry, Compose, Noise, Normalize, Resample, Rotate, ScanVariation, augment, random_rotation
from .brep import BRepOptions, shape_from_brep
from .dataset import Dataset, Sample, build, build_one, plan
from .readers import from_abc, from_step, load_sample, read_points, save_sample, write_points
from .shape import CURVE_KINDS, Shape
from .synthetic import synthetic_shape
from .warehouse import warehouse_shape

__all__ = [
    "BRepOptions",
    "CURVE_KINDS",
    "Compose",
    "Dataset",
    "Noise",
    "Normalize",
    "Resample",
    "Rotate",
    "Sample",
    "ScanVariation",
    "AxisSymmetry",
    "Shape",
    "augment",
    "build",
    "build_one",
    "from_abc",
    "from_step",
    "load_sample",
    "plan",
    "random_rotation",
    "read_points",
    "save_sample",
    "shape_from_brep",
    "synthetic_shape",
    "warehouse_shape",
    "write_points",
]
