"""The cloud's say in refinement: its veto on joins (``nervecore.refine.gaps.Gate``,
``nervecore.fitting.cloud_check.repair_gate``) - a join across a flat face or through the air is
refused, one along a crease is kept, and a gate that allows everything changes nothing - and
which paths lie on creases (``crease_paths``, for the multi-path merge)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings

import nervecore.pipeline as pipeline
from nervecore import encode, refine
from nervecore.fitting.cloud_check import CloudReader, crease_paths, repair_gate

from .shapes import box_shape
from .test_refine import graph, line_pts, random_graphs

R = 32
L = 2.0 / R


def _box_reader(n: int = 60000, seed: int = 0) -> CloudReader:
    """A box [-0.9, 0.9] x [-0.9, 0.9] x [-0.3, 0.3] in the grid frame, densely sampled."""
    cloud = box_shape(n, seed, size=(1.8, 1.8, 0.6), offset=(-0.9, -0.9, -0.3)).points
    return CloudReader(cloud, R)


def _allow_all(paths):
    return np.ones(len(paths), dtype=bool)


def _refuse_all(paths):
    return np.zeros(len(paths), dtype=bool)


@settings(max_examples=40, deadline=None)
@given(random_graphs())
def test_a_gate_that_allows_every_join_changes_nothing(g):
    ref = refine(g, R)
    out = refine(g, R, gate=_allow_all)
    assert np.array_equal(out.vertices, ref.vertices) and np.array_equal(out.edges, ref.edges)
    refused = refine(g, R, gate=_refuse_all)  # never raises, and adds no meeting points
    assert refused.num_vertices <= max(ref.num_vertices, g.num_vertices)


def test_a_refusing_gate_stops_each_kind_of_join_and_sees_its_path():
    gap = graph((line_pts([0, 0, 0], [0.3, 0, 0]), False), (line_pts([0.3 + 2.5 * L, 0, 0], [0.6, 0, 0]), False))
    corner = graph((line_pts([0, 0, 0], [0.3 - 1.5 * L, 0, 0]), False), (line_pts([0.3, 1.5 * L, 0], [0.3, 0.3, 0]), False))
    tee = graph((line_pts([0, 0, 0], [0.4, 0, 0]), False), (line_pts([0.2, 2.5 * L, 0], [0.2, 0.3, 0]), False))
    for g in (gap, corner, tee):
        assert refine(g, R).num_components == 1
        seen = []

        def refuse(paths):
            seen.extend(paths)
            return np.zeros(len(paths), dtype=bool)

        out = refine(g, R, gate=refuse)
        assert out.num_components == 2 and seen
        ends = {tuple(np.round(v, 9)) for v in g.vertices[g.degrees() == 1]}
        for p in seen:  # every asked join starts at a dangling end of the input
            assert p.ndim == 2 and p.shape[1] == 3 and len(p) in (2, 3)
            assert tuple(np.round(p[0], 9)) in ends
    # the corner's path runs through its meeting point
    seen = []
    refine(corner, R, gate=lambda paths: seen.extend(paths) or np.zeros(len(paths), dtype=bool))
    assert any(len(p) == 3 and np.linalg.norm(p[1] - [0.3, 0, 0]) < 0.5 * L for p in seen)


def test_a_gate_must_answer_once_per_join():
    gap = graph((line_pts([0, 0, 0], [0.3, 0, 0]), False), (line_pts([0.3 + 2.5 * L, 0, 0], [0.6, 0, 0]), False))
    with pytest.raises(ValueError, match="gate answered"):
        refine(gap, R, gate=lambda paths: np.ones(len(paths) + 1, dtype=bool))


def test_the_cloud_refuses_joins_across_a_flat_face_or_through_the_air():
    gate = repair_gate(_box_reader())
    along_edge = np.array([[-0.2, -0.9, 0.3], [0.2, -0.9, 0.3]])  # the top front edge: a crease
    across_face = np.array([[-0.2, 0.0, 0.3], [0.2, 0.1, 0.3]])  # the middle of the top face
    in_the_air = np.array([[-0.2, 0.0, 0.3 + 3 * L], [0.2, 0.0, 0.3 + 3 * L]])  # 3 l above it
    short = np.array([[-0.5 * L, 0.0, 0.3], [0.5 * L, 0.0, 0.3]])  # no middle: nothing to read
    corner = np.array([[-0.2, -0.9, 0.3], [-0.9, -0.9, 0.3], [-0.9, -0.2, 0.3]])  # two box edges
    beside_edge = along_edge + [0, 0.6 * L, 0]  # flat where it lies, a crease within gate_reach
    ok = gate([along_edge, across_face, in_the_air, short, corner, beside_edge])
    assert ok.tolist() == [True, False, False, True, True, True]
    assert gate([]).tolist() == []


def test_the_gate_reads_only_the_middle_of_a_join():
    # A join from the top front edge straight across the face to the back edge: its ends lie on
    # creases, its middle (more than gate_margin l from both ends) on the flat face.
    gate = repair_gate(_box_reader())
    across = np.array([[0.0, -0.9, 0.3], [0.0, 0.9, 0.3]])
    assert gate([across]).tolist() == [False]
    wide = repair_gate(CloudReader(_box_reader().cloud, R, gate_margin=100.0))
    assert wide([across]).tolist() == [True]  # no middle left: allowed


def test_the_cloud_tells_a_path_on_a_crease():
    creased = crease_paths(_box_reader())
    on_edge = np.array([[-0.2, -0.9, 0.3], [0.2, -0.9, 0.3]])
    on_face = np.array([[-0.2, 0.0, 0.3], [0.2, 0.1, 0.3]])
    assert creased([on_edge, on_face]).tolist() == [True, False]
    assert creased([]).tolist() == []
    never = crease_paths(CloudReader(_box_reader().cloud, R, merge_crease=np.inf))
    assert never([on_edge]).tolist() == [False]


def test_a_sparse_cloud_allows_every_join():
    gate = repair_gate(_box_reader(n=600))  # about one point per cube: readings unknown
    across_face = np.array([[-0.2, 0.0, 0.3], [0.2, 0.1, 0.3]])
    assert gate([across_face]).tolist() == [True]
    empty = repair_gate(CloudReader(np.zeros((0, 3)), R))
    assert empty([across_face]).tolist() == [True]


def test_the_pipeline_uses_the_cloud_only_with_the_cloud_check(monkeypatch):
    shape = box_shape(8000, 0, size=(1.2, 1.2, 0.6), offset=(-0.6, -0.6, -0.3))
    grid = encode(shape.curves, R)
    calls = {"repair_gate": 0, "crease_paths": 0}
    for name in calls:
        real = getattr(pipeline, name)

        def counting(reader, real=real, name=name):
            calls[name] += 1
            return real(reader)

        monkeypatch.setattr(pipeline, name, counting)
    pipeline.from_grid(grid, points=shape.points)
    assert calls == {"repair_gate": 1, "crease_paths": 1}
    pipeline.from_grid(grid, points=shape.points, check_options={"gate": False, "merge_crease": np.inf})
    pipeline.from_grid(grid, points=shape.points, check_options={"enabled": False})
    pipeline.from_grid(grid)
    assert calls == {"repair_gate": 1, "crease_paths": 1}
