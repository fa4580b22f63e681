"""The cloud check of fitted curves (``nervecore.fitting.cloud_check``): curves on a flat
surface with no crease near them go, curves on or next to a crease stay, and a cloud too
sparse to tell keeps everything."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from nervecore.fitting import CHECK_DEFAULTS, crease_readings, drop_flat_curves, fit_line
from nervecore.grid import Normalization, normalization_for
from nervecore.pipeline import from_grid

from .shapes import box_shape

R = 32
L = 2.0 / R


def _line(a, b) -> object:
    return fit_line(np.linspace(a, b, 20))[0]


def _box_cloud(n: int = 60000, seed: int = 0) -> np.ndarray:
    """A box [-0.9, 0.9] x [-0.9, 0.9] x [-0.3, 0.3] in the grid frame, densely sampled."""
    return box_shape(n, seed, size=(1.8, 1.8, 0.6), offset=(-0.9, -0.9, -0.3)).points


IDENTITY = Normalization()


def test_a_line_across_a_flat_face_goes_and_the_true_edges_stay():
    cloud = _box_cloud()
    edge = _line([-0.6, -0.9, 0.3], [0.6, -0.9, 0.3])  # on the box's top front edge
    beside = _line([-0.6, -0.9 + L, 0.3], [0.6, -0.9 + L, 0.3])  # a cube off that edge, on the top face
    across = _line([-0.5, -0.2, 0.3], [0.5, 0.3, 0.3])  # in the middle of the top face
    kept, dropped = drop_flat_curves([edge, beside, across], cloud, IDENTITY, R)
    assert dropped == 1 and kept == [edge, beside]
    readings = crease_readings([edge, beside, across], cloud, R)
    assert readings[0, 0] > 0.05  # a 90-degree crease
    assert readings[2, 0] < 1e-3 and readings[2, 1] < 1e-3
    assert np.isnan(readings[0, 1])  # only flat curves get the second reading


def test_disabled_or_sparse_keeps_every_curve():
    across = _line([-0.5, -0.2, 0.3], [0.5, 0.3, 0.3])
    assert drop_flat_curves([across], _box_cloud(), IDENTITY, R, enabled=False) == ([across], 0)
    sparse = _box_cloud(n=600)  # about one point per cube: balls of l/2 hold too few to read
    assert drop_flat_curves([across], sparse, IDENTITY, R) == ([across], 0)
    assert np.isnan(crease_readings([across], sparse, R)).all()
    with pytest.raises(ValueError, match="unknown option"):
        drop_flat_curves([across], sparse, IDENTITY, R, flatness=0.1)


@settings(max_examples=8, deadline=None)
@given(scale=st.floats(0.01, 1000.0), shift=st.floats(-50.0, 50.0), seed=st.integers(0, 100))
def test_the_check_works_in_the_grid_frame_whatever_the_input_frame(scale, shift, seed):
    cloud = _box_cloud(seed=seed)
    raw = cloud * scale + shift
    norm = normalization_for(raw, extent=0.9)
    grid_cloud = norm.to_grid(raw)
    across = _line(norm.to_grid(np.array([-0.5, -0.2, 0.3]) * scale + shift),
                   norm.to_grid(np.array([0.5, 0.3, 0.3]) * scale + shift))
    edge = _line(norm.to_grid(np.array([-0.6, -0.9, 0.3]) * scale + shift),
                 norm.to_grid(np.array([0.6, -0.9, 0.3]) * scale + shift))
    kept, dropped = drop_flat_curves([edge, across], raw, norm, R)
    assert dropped == 1 and kept == [edge]
    assert np.abs(grid_cloud).max() <= 1.0


def test_from_grid_checks_only_when_given_the_cloud():
    from nervecore.evaluation import gt_predictor

    shape = box_shape(40000, seed=2, size=(1.6, 1.2, 0.8), samples=32)
    grid = gt_predictor(R)(shape.points, shape.curves)
    plain = from_grid(grid)
    checked = from_grid(grid, points=shape.points)
    assert len(checked.curves) == len(plain.curves) == 12  # every true edge reads as a crease
    assert "cloud_check" in checked.timings and "cloud_check" not in plain.timings
    assert CHECK_DEFAULTS["enabled"]


def test_a_curve_read_on_less_than_half_its_length_is_kept():
    rng = np.random.default_rng(5)
    sparse = rng.uniform([-0.9, -0.9, 0.0], [0.9, 0.9, 0.0], (300, 3))  # balls of l/2 too empty to read
    dense = rng.uniform([-0.5, -0.1, 0.0], [-0.2, 0.1, 0.0], (6000, 3))  # a flat patch under 30 % of the curve
    cloud = np.concatenate([sparse, dense])
    across = _line([-0.5, 0.0, 0.0], [0.5, 0.0, 0.0])
    assert np.isnan(crease_readings([across], cloud, R, voxel=0.0)[0, 0])
    assert drop_flat_curves([across], cloud, IDENTITY, R, voxel=0.0) == ([across], 0)
    inside = _line([-0.45, 0.0, 0.0], [-0.25, 0.0, 0.0])  # wholly on the dense patch: read, flat, dropped
    assert drop_flat_curves([inside], cloud, IDENTITY, R, voxel=0.0) == ([], 1)


def _bend_cloud(radius: float, angle: float, n: int = 80000, seed: int = 0):
    """(points, (x, z) of the bend's middle line): the plane z = 0 for x < 0, a blend of
    ``radius`` turning the surface by ``angle`` degrees (``radius`` ~0: a sharp crease), then a
    second plane; y in [-0.8, 0.8]; sampled uniformly by area."""
    rng = np.random.default_rng(seed)
    a, flat = np.radians(angle), 0.6
    arc = radius * a
    u, y = rng.uniform(0.0, 2 * flat + arc, n), rng.uniform(-0.8, 0.8, n)
    t = np.clip((u - flat) / max(radius, 1e-12), 0.0, a)  # angle turned so far
    on_arc = radius * np.stack([np.sin(t), np.cos(t) - 1.0], axis=1)
    after = np.clip(u - flat - arc, 0.0, None)[:, None] * np.array([np.cos(a), -np.sin(a)])
    xz = np.where((u < flat)[:, None], np.stack([u - flat, np.zeros(n)], axis=1), on_arc + after)
    middle = radius * np.array([np.sin(a / 2), np.cos(a / 2) - 1.0])
    return np.stack([xz[:, 0], y, xz[:, 1]], axis=1), middle


@pytest.mark.parametrize("seed", [0, 1])
def test_a_curve_along_a_blend_goes_and_creases_of_any_angle_stay(seed):
    blend, (x, z) = _bend_cloud(1.0 * L, 90.0, seed=seed)  # a fillet of one cube edge
    along = _line([x, -0.4, z], [x, 0.4, z])  # 12.8 l along the fillet's middle
    readings = crease_readings([along], blend, R)
    assert readings[0, 1] > CHECK_DEFAULTS["near"]  # the flat rule alone would keep it ...
    assert readings[0, 2] < 0.6  # ... but its variation grows with the ball: spread, not creased
    assert drop_flat_curves([along], blend, IDENTITY, R) == ([], 1)
    assert drop_flat_curves([along], blend, IDENTITY, R, blend_min_length=np.inf) == ([along], 0)
    short = _line([x, -0.08, z], [x, 0.08, z])  # 2.6 l: too few readings to call it a blend
    assert drop_flat_curves([short], blend, IDENTITY, R) == ([short], 0)
    for angle in (35.0, 60.0, 90.0):  # sharp creases, shallow or not: their variation is concentrated
        crease, (cx, cz) = _bend_cloud(1e-6, angle, seed=seed)
        edge = _line([cx, -0.4, cz], [cx, 0.4, cz])
        assert drop_flat_curves([edge], crease, IDENTITY, R) == ([edge], 0), angle
        r = crease_readings([edge], crease, R, flat=np.inf, blend_here=np.inf, blend_near=np.inf)
        assert r[0, 2] > 0.9, (angle, r)


def test_the_blend_rule_needs_every_reading():
    from nervecore.fitting import flat_or_blend

    nan = np.nan
    readings = np.array([[0.01, 0.02, 0.5],    # a blend: dropped
                         [0.01, 0.02, 0.95],   # concentrated: a shallow crease, kept
                         [0.01, 0.08, 0.5],    # a strong crease near: kept
                         [0.05, nan, nan],     # creased where it lies: kept
                         [0.01, 0.02, nan],    # concentration unknown: kept
                         [0.001, 0.002, nan]])  # flat, nothing near: dropped by the flat rule
    lengths = np.full(len(readings), 10.0)
    assert flat_or_blend(readings, lengths).tolist() == [True, False, False, False, False, True]
    assert flat_or_blend(readings, np.full(len(readings), 2.0)).tolist() == [False] * 5 + [True]
    tight = np.full(len(readings), 1.5)  # circles of radius 1.5 l: the wide ball holds their own bend
    assert flat_or_blend(readings, lengths, radii=tight).tolist() == [False] * 5 + [True]
    assert flat_or_blend(readings, lengths, radii=np.full(len(readings), 2.5))[0]


def test_a_small_circle_is_not_read_as_a_blend():
    from nervecore.curves import Curve

    rim = Curve.circle(np.zeros(3), np.array([0.0, 0.0, 1.0]), 1.5 * L, np.array([1.0, 0.0, 0.0]))
    line = _line([-0.3, 0.0, 0.0], [0.3, 0.0, 0.0])
    blend_like = np.array([[0.01, 0.02, 0.5]] * 2)
    # the readings are what decide; here both curves get the same, the rim's radius keeps it
    from unittest import mock

    with mock.patch("nervecore.fitting.cloud_check.CloudReader.readings", return_value=blend_like):
        kept, dropped = drop_flat_curves([rim, line], _box_cloud(n=2000), IDENTITY, R)
    assert dropped == 1 and kept == [rim]


def test_a_finer_model_reads_the_cloud_at_the_32_cube_scale():
    from nervecore.input_policy import READING_RESOLUTION, reading_cube

    assert READING_RESOLUTION == 32 and reading_cube(64) == reading_cube(32) == L and reading_cube(16) == 2.0 / 16
    blend, (x, z) = _bend_cloud(1.0 * L, 90.0)
    along = _line([x, -0.4, z], [x, 0.4, z])
    assert np.array_equal(crease_readings([along], blend, 64), crease_readings([along], blend, 32), equal_nan=True)
    assert drop_flat_curves([along], blend, IDENTITY, 64) == ([], 1)


def _chain(a, b, n: int = 12):
    """(vertices (n, 3), edges (n - 1, 2)) of a straight chain from ``a`` to ``b``."""
    v = np.linspace(np.asarray(a, float), np.asarray(b, float), n)
    return v, np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)


def _graph(*chains, isolated=()):
    from nervecore.grid import PWL

    vs, es, base = [], [], 0
    for v, e in chains:
        vs.append(v)
        es.append(e + base)
        base += len(v)
    vs.append(np.asarray(isolated, float).reshape(-1, 3))
    return PWL(np.concatenate(vs), np.concatenate(es))


def test_the_dropped_curves_edges_leave_the_graph():
    from nervecore.fitting import drop_curve_edges

    kept_v, kept_e = _chain([-0.6, -0.9, 0.3], [0.6, -0.9, 0.3])
    gone_v, gone_e = _chain([-0.5, -0.2, 0.3], [0.5, 0.3, 0.3])
    lone = [[0.0, 0.0, -0.3]]  # an isolated vertex stays as it was
    pwl = _graph((kept_v, kept_e), (gone_v, gone_e), isolated=lone)
    kept, gone = _line(kept_v[0], kept_v[-1]), _line(gone_v[0], gone_v[-1])
    out = drop_curve_edges(pwl, [kept], [gone], R)
    assert out.num_edges == len(kept_e)
    np.testing.assert_array_equal(out.vertices, np.concatenate([kept_v, lone]))
    np.testing.assert_array_equal(out.edges, kept_e)
    assert drop_curve_edges(pwl, [kept, gone], [], R) is pwl  # nothing dropped: the same graph
    # A dropped curve farther than the reach takes nothing; a kept curve nearer keeps its edges.
    far = _line(np.add(gone_v[0], [0, 0, 3 * L]), np.add(gone_v[-1], [0, 0, 3 * L]))
    assert drop_curve_edges(pwl, [kept], [far], R).num_edges == pwl.num_edges
    assert drop_curve_edges(pwl, [kept, gone], [far], R).num_edges == pwl.num_edges
    beside = _line(np.add(gone_v[0], [0, 0, 0.4 * L]), np.add(gone_v[-1], [0, 0, 0.4 * L]))
    assert drop_curve_edges(pwl, [kept, gone], [beside], R).num_edges == pwl.num_edges
    assert drop_curve_edges(pwl, [kept], [beside], R).num_edges == len(kept_e)


@settings(max_examples=30, deadline=None)
@given(data=st.data())
def test_dropping_curve_edges_only_removes_edges_near_dropped_curves(data):
    from nervecore.fitting import drop_curve_edges

    rng = np.random.default_rng(data.draw(st.integers(0, 10**6)))
    count = data.draw(st.integers(1, 5))
    chains = [_chain(*rng.uniform(-0.9, 0.9, (2, 3)), n=int(rng.integers(2, 15))) for _ in range(count)]
    isolated = rng.uniform(-0.9, 0.9, (int(rng.integers(0, 3)), 3))
    pwl = _graph(*chains, isolated=isolated)
    lines = [_line(v[0], v[-1]) for v, _ in chains]
    flags = data.draw(st.lists(st.booleans(), min_size=len(lines), max_size=len(lines)))
    kept = [c for c, f in zip(lines, flags) if not f]
    gone = [c for c, f in zip(lines, flags) if f]
    out = drop_curve_edges(pwl, kept, gone, R)
    pairs = lambda g: {tuple(sorted(map(tuple, g.vertices[e].round(12).tolist()))) for e in g.edges}
    before, after = pairs(pwl), pairs(out)
    assert after <= before  # edges keep their ends, none is added
    near_gone = lambda p: min(np.linalg.norm(c.sample(400) - p, axis=1).min() for c in gone) <= L + 1e-9
    for a, b in before - after:
        assert gone and near_gone(0.5 * (np.array(a) + np.array(b)))
    deg = out.degrees()
    lone_out = {tuple(x) for x in out.vertices[deg == 0].round(12).tolist()}
    assert lone_out == {tuple(x) for x in isolated.round(12).tolist()}  # only the input's isolated vertices
    if not gone:
        assert out is pwl


def test_from_grid_takes_the_dropped_curves_edges_from_its_pwl():
    from nervecore.evaluation import gt_predictor

    shape = box_shape(40000, seed=2, size=(1.6, 1.2, 0.8), samples=32)
    allc = np.concatenate(shape.curves)
    lo, hi = allc.min(axis=0), allc.max(axis=0)
    a, b = lo + 0.25 * (hi - lo), lo + 0.75 * (hi - lo)
    spurious = np.linspace([a[0], a[1], hi[2]], [b[0], b[1], hi[2]], 32)  # across the flat top face
    grid = gt_predictor(R)(shape.points, list(shape.curves) + [spurious])
    plain = from_grid(grid)
    checked = from_grid(grid, points=shape.points)
    assert len(plain.curves) > len(checked.curves) == 12
    mid = lambda r: 0.5 * (r.pwl.vertices[r.pwl.edges[:, 0]] + r.pwl.vertices[r.pwl.edges[:, 1]])
    inner = lambda r: ((mid(r)[:, :2] > lo[:2] + 0.15 * (hi - lo)[:2]) & (mid(r)[:, :2] < hi[:2] - 0.15 * (hi - lo)[:2]))
    off_face_edge = lambda r: inner(r).all(axis=1).sum()  # away from the box's rims
    assert off_face_edge(plain) > 10 and off_face_edge(checked) == 0
    assert checked.pwl.num_edges < plain.pwl.num_edges
    assert (checked.pwl.degrees() > 0).all()  # no vertex left behind by the dropped edges
    unchecked = from_grid(grid, points=shape.points, check_options={"enabled": False})
    assert unchecked.pwl.num_edges == plain.pwl.num_edges


def test_eval_scores_the_written_graph_beside_the_networks():
    from nervecore.evaluation import (SPACING, curve_distances, evaluate_shape, format_table, gt_predictor, resample,
                                      summarise)

    shape = box_shape(40000, seed=2, size=(1.6, 1.2, 0.8), samples=32)
    allc = np.concatenate(shape.curves)
    lo, hi = allc.min(axis=0), allc.max(axis=0)
    a, b = lo + 0.25 * (hi - lo), lo + 0.75 * (hi - lo)
    spurious = np.linspace([a[0], a[1], hi[2]], [b[0], b[1], hi[2]], 32)
    grid = gt_predictor(R)(shape.points, list(shape.curves) + [spurious])
    checked = evaluate_shape("box", shape.points, shape.curves, lambda p, c: grid)
    unchecked = evaluate_shape("box", shape.points, shape.curves, lambda p, c: grid,
                               check_options={"enabled": False})
    gt = np.concatenate([resample(c, SPACING) for c in shape.curves])
    result = from_grid(grid, points=shape.points)
    assert checked.graph_cd == pytest.approx(curve_distances(result.pwl.sample(SPACING, include_isolated=False), gt)[0])
    assert checked.graph_cd < 0.2 * unchecked.graph_cd  # the spurious piece is gone from the graph
    assert checked.pwl_cd == unchecked.pwl_cd  # the network's own graph, as before
    assert "graph CD" in format_table(summarise([checked]))
