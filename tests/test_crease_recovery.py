"""Crease recovery (``nervecore.network.recovery``): unsure cubes on a crease of the cloud are
occupied, unsure cubes on flat faces, noisy clouds and anything outside the band are not; the
variation fast path it uses equals the plain reference."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from nervecore.grid import cube_index
from nervecore.input_policy import voxel_representatives
from nervecore.network.recovery import RECOVERY_DEFAULTS, cloud_noise, recovered_cubes
from nervecore.network.variation import surface_variation, variation_at

from .shapes import box_shape

R = 32
L = 2.0 / R
LO, HI = np.array([-0.83, -0.71, -0.37]), np.array([0.77, 0.69, 0.29])


@settings(max_examples=25, deadline=None)
@given(n=st.integers(1, 400), m=st.integers(1, 60), radius=st.floats(0.05, 0.6), dup=st.integers(0, 20),
       seed=st.integers(0, 10_000))
def test_variation_at_equals_the_reference(n, m, radius, dup, seed):
    rng = np.random.default_rng(seed)
    cloud = rng.uniform(-1, 1, (n, 3)) * [1.0, 1.0, 0.2]
    cloud = np.concatenate([cloud, cloud[: min(dup, n)]])  # exact duplicates: zero distances
    at = rng.choice(len(cloud), size=min(m, len(cloud)), replace=False)
    v, counts = variation_at(cloud, at, [radius, 2 * radius])
    for c, rad in enumerate([radius, 2 * radius]):
        ref, ref_counts = surface_variation(cloud, rad, at=cloud[at])
        assert np.array_equal(counts[:, c], ref_counts)
        assert np.allclose(v[:, c], ref, atol=1e-9)


def _box(n: int = 120000, noise: float = 0.0, seed: int = 0):
    """(input-policy cloud, flat cube index per point, M_o) of a box in the grid frame."""
    pts = box_shape(n, seed, size=tuple(HI - LO), offset=tuple(LO)).points
    if noise:
        pts = pts + np.random.default_rng(seed + 1).normal(0.0, noise * L, pts.shape)
    pts = pts[voxel_representatives(pts, 0.25 * L)]
    idx = cube_index(pts, R)
    cube = np.ravel_multi_index(idx.T, (R, R, R))
    mask_o = np.zeros((R, R, R), bool)
    mask_o.ravel()[cube] = True
    return pts, cube, mask_o


def _distance_to_box_edges(centres: np.ndarray) -> np.ndarray:
    """(m,) distance of points near the box surface to its nearest edge (two coordinates at a face)."""
    d = np.minimum(np.abs(centres - LO), np.abs(centres - HI))  # (m, 3) distance to each axis' faces
    return np.sort(d, axis=1)[:, 1]  # an edge: two coordinates on faces


def test_unsure_cubes_on_the_edges_are_recovered_and_on_faces_not():
    pts, cube, mask_o = _box()
    unsure = np.where(mask_o, 0.4, 0.0)
    got = recovered_cubes(unsure, pts, cube, mask_o, 0.5)
    centres = (np.argwhere(got) + 0.5) * L - 1.0
    near_edge = _distance_to_box_edges((np.argwhere(mask_o) + 0.5) * L - 1.0) < 0.5 * L
    assert got.sum() >= 0.8 * near_edge.sum()  # most cubes on the 12 edges
    assert (_distance_to_box_edges(centres) < 1.5 * L).all()  # and nothing on the faces
    assert not (got & ~mask_o).any()


def test_only_the_band_below_the_models_threshold_counts():
    pts, cube, mask_o = _box(60000)
    for occ, expect in ((0.2, False), (0.35, True), (0.6, False)):
        got = recovered_cubes(np.where(mask_o, occ, 0.0), pts, cube, mask_o, 0.5)
        assert got.any() == expect, occ
    assert not recovered_cubes(np.where(mask_o, 0.4, 0.0), pts, cube, mask_o, 0.5, enabled=False).any()
    assert not recovered_cubes(np.where(mask_o, 0.4, 0.0), pts, cube, np.zeros_like(mask_o), 0.5).any()
    with pytest.raises(ValueError, match="unknown option"):
        recovered_cubes(np.zeros((R, R, R)), pts, cube, mask_o, 0.5, treshold=0.2)


def test_a_noisy_cloud_recovers_nothing():
    clean, cube, mask_o = _box(60000)
    assert cloud_noise(clean) < 1e-3
    noisy, cube_n, mask_n = _box(60000, noise=0.25)
    assert cloud_noise(noisy) > RECOVERY_DEFAULTS["max_noise"]
    assert not recovered_cubes(np.where(mask_n, 0.4, 0.0), noisy, cube_n, mask_n, 0.5).any()
    # without the guard its flat faces would read as creases
    assert recovered_cubes(np.where(mask_n, 0.4, 0.0), noisy, cube_n, mask_n, 0.5, max_noise=1.0).sum() > 50


@pytest.mark.parametrize("tta", [1, 2])
def test_predict_decodes_recovered_cubes_like_the_others(tta):
    pytest.importorskip("torch")
    from nervecore.network import create_model, prepare_inputs

    model = create_model("torch", resolution=16, width=8, seed=3)
    shape = box_shape(6000, 1, size=(1.6, 1.1, 0.7), offset=(-0.8, -0.5, -0.3))
    plain = model.predict(shape.points, tta=tta, recover={"enabled": False})
    # a wide band so that the untrained network's probabilities fall in it
    grid = model.predict(shape.points, tta=tta, recover={"threshold": 0.0, "variation": 0.02})
    added = grid.occupancy & ~plain.occupancy
    assert added.any() and not (plain.occupancy & ~grid.occupancy).any()
    grid.validate()  # points inside their cubes, face flags between occupied cubes
    assert np.array_equal(grid.occupancy_prob, plain.occupancy_prob)  # probabilities as predicted
    if tta == 1:
        x = prepare_inputs(shape.points, model.config)
        out = model.predict_inputs(x, mask_e=grid.occupancy)
        local = grid.grid_to_local(grid.points[added], np.argwhere(added))
        assert np.allclose(local, np.asarray(out.points, dtype=np.float64)[added], atol=1e-6)


def test_a_thin_pin_is_curved_not_creased():
    """A pin of radius 0.4 l reads a crease-like variation within l/2 (0.05) but four times more
    within l: spread curvature, so its unsure cubes stay empty."""
    rng = np.random.default_rng(4)
    t, y = rng.uniform(0, 2 * np.pi, 40000), rng.uniform(-0.5, 0.5, 40000)
    pts = np.stack([0.4 * L * np.cos(t) + 0.01, y, 0.4 * L * np.sin(t) + 0.01], axis=1)
    pts = pts[voxel_representatives(pts, 0.25 * L)]
    cube = np.ravel_multi_index(cube_index(pts, R).T, (R, R, R))
    mask_o = np.zeros((R, R, R), bool)
    mask_o.ravel()[cube] = True
    occ = np.where(mask_o, 0.4, 0.0)
    # (a cloud of nothing but a pin reads "noisy" as a whole, so the noise guard is lifted here)
    assert not recovered_cubes(occ, pts, cube, mask_o, 0.5, max_noise=1.0).any()
    assert recovered_cubes(occ, pts, cube, mask_o, 0.5, concentration=0.0, variation=0.03, max_noise=1.0).any()


def test_balls_of_too_few_points_are_unknown():
    """Five points on a 90-degree crease read as one, but five points are no reading."""
    pts = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.01], [0.0, 0.01, 0.01]]) + 0.005
    cube = np.ravel_multi_index(cube_index(pts, R).T, (R, R, R))
    mask_o = np.zeros((R, R, R), bool)
    mask_o.ravel()[cube] = True
    occ = np.where(mask_o, 0.4, 0.0)
    opts = dict(max_noise=1.0)
    assert not recovered_cubes(occ, pts, cube, mask_o, 0.5, **opts).any()
    assert recovered_cubes(occ, pts, cube, mask_o, 0.5, min_points=4, **opts).any()


def test_a_thin_sheet_is_not_noise():
    """A sheet 0.4 l thick: every ball of l/2 holds both faces, its nearest points do not."""
    rng = np.random.default_rng(6)
    xy = rng.uniform(-0.6, 0.6, (60000, 2))
    z = np.where(rng.integers(0, 2, 60000) == 1, 0.2 * L, -0.2 * L)
    sheet = np.column_stack([xy, z])
    sheet = sheet[voxel_representatives(sheet, 0.25 * L)]
    ball, _ = surface_variation(sheet, 0.5 * L, at=sheet[::50])
    assert np.median(ball) > RECOVERY_DEFAULTS["max_noise"]  # what a radius-based guard would see
    assert cloud_noise(sheet) < 1e-3
    noisy = sheet + rng.normal(0.0, 0.1 * L, sheet.shape)
    assert cloud_noise(noisy) > RECOVERY_DEFAULTS["max_noise"]


@pytest.mark.parametrize("flag", [[], ["--no-crease-recovery"]])
def test_the_commands_pass_the_switch_on(tmp_path, flag, monkeypatch):
    pytest.importorskip("torch")
    import nervecore.evaluation
    import nervecore.pipeline
    from nervecore.cli import main
    from nervecore.network import create_model

    weights = create_model("torch", resolution=16, width=8, seed=3).save(tmp_path / "tiny.npz")
    shape = box_shape(3000, seed=2)
    src = tmp_path / "part.xyz"
    np.savetxt(src, shape.points)
    seen = []
    real_extract, real_predictor = nervecore.pipeline.extract, nervecore.evaluation.network_predictor
    monkeypatch.setattr(nervecore.pipeline, "extract", lambda *a, **kw: seen.append(kw["recover"]) or real_extract(*a, **kw))
    monkeypatch.setattr(nervecore.evaluation, "network_predictor",
                        lambda *a, **kw: seen.append(kw["recover"]) or real_predictor(*a, **kw))
    assert main(["extract", str(src), "-o", str(tmp_path / "part.json"), "--weights", str(weights), "-q"] + flag) == 0
    data = tmp_path / "shapes"
    data.mkdir()
    curves = np.stack([c[np.linspace(0, len(c) - 1, 64).round().astype(int)] for c in shape.curves])
    np.savez(data / "box.npz", points=shape.points, curves=curves.astype(np.float32))
    assert main(["eval", str(data), "--weights", str(weights), "-q"] + flag) == 0
    assert seen == ([None, None] if not flag else [{"enabled": False}] * 2)
