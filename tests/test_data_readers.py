"""Point-cloud readers/writers in every format, their errors, and the ABC chunk reader."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nervecore.data import from_abc, read_points, write_points
from nervecore.data.readers import MIN_POINTS, read_mesh, read_obj_mesh

FORMATS = [".ply", ".xyz", ".txt", ".npy", ".npz", ".obj"]


@pytest.mark.parametrize("suffix", FORMATS)
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_write_read_round_trip_is_exact(tmp_path, suffix, dtype):
    pts = np.random.default_rng(0).normal(scale=50, size=(200, 3)).astype(dtype)
    path = write_points(tmp_path / f"p{suffix}", pts)
    back = read_points(path)
    assert back.dtype == np.float64 and back.shape == (200, 3)
    np.testing.assert_array_equal(back.astype(dtype), pts)  # exact at the input's precision
    if dtype == np.float64 or suffix not in (".xyz", ".txt"):
        np.testing.assert_array_equal(back, pts.astype(np.float64))


@settings(max_examples=20)
@given(pts=arrays(np.float64, st.tuples(st.integers(MIN_POINTS, 150), st.just(3)),
                  elements=st.floats(-1e6, 1e6, allow_nan=False)), binary=st.booleans())
def test_ply_round_trip_any_values(tmp_path_factory, pts, binary):
    path = write_points(tmp_path_factory.mktemp("ply") / "p.ply", pts, binary=binary)
    np.testing.assert_array_equal(read_points(path), pts)


def _ply(path, fmt, verts, extra_before=False):
    """A PLY with extra vertex properties (normals, colour), faces, and optionally an element before."""
    n = len(verts)
    head = ["ply", f"format {fmt} 1.0", "comment test"]
    if extra_before:
        head += ["element info 2", "property int a", "property double b"]
    head += [f"element vertex {n}", "property float nx", "property double x", "property double y",
             "property double z", "property uchar red", "element face 1", "property list uchar int vertex_indices",
             "end_header"]
    body = b""
    if fmt == "ascii":
        lines = (["1 2.5", "3 4.5"] if extra_before else []) + [f"0.5 {x!r} {y!r} {z!r} 7" for x, y, z in verts.tolist()]
        lines.append("3 0 1 2")
        body = ("\n".join(lines) + "\n").encode()
    else:
        e = "<" if fmt == "binary_little_endian" else ">"
        if extra_before:
            body += np.array([(1, 2.5), (3, 4.5)], dtype=[("a", e + "i4"), ("b", e + "f8")]).tobytes()
        rec = np.zeros(n, dtype=[("nx", e + "f4"), ("x", e + "f8"), ("y", e + "f8"), ("z", e + "f8"), ("red", "u1")])
        rec["x"], rec["y"], rec["z"] = verts.T
        body += rec.tobytes() + bytes([3]) + np.array([0, 1, 2], dtype=e + "i4").tobytes()
    path.write_bytes(("\n".join(head) + "\n").encode() + body)
    return path


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
@pytest.mark.parametrize("extra_before", [False, True])
def test_ply_formats_with_extra_properties(tmp_path, fmt, extra_before):
    verts = np.random.default_rng(1).normal(size=(80, 3))
    path = _ply(tmp_path / "a.ply", fmt, verts, extra_before)
    # the file has a face: a mesh, so its vertices come back only when asked for
    np.testing.assert_array_equal(read_points(path, mesh="vertices"), verts)
    v, t = read_mesh(path)
    np.testing.assert_array_equal(v, verts)
    assert t.tolist() == [[0, 1, 2]]


def test_xyz_with_normals_and_comments(tmp_path):
    pts = np.random.default_rng(2).normal(size=(70, 3))
    rows = np.hstack([pts, np.ones((70, 3))])
    path = tmp_path / "n.xyz"
    path.write_text("# x y z nx ny nz\n" + "\n".join(" ".join(repr(v) for v in r) for r in rows.tolist()) + "\n")
    np.testing.assert_array_equal(read_points(path), pts)
    path.write_text("\n".join(",".join(repr(v) for v in r) for r in pts.tolist()) + "\n")
    np.testing.assert_array_equal(read_points(path), pts)


def test_obj_vertices_only(tmp_path):
    pts = np.random.default_rng(3).normal(size=(70, 3))
    lines = ["# obj", "o part"] + [f"v {x!r} {y!r} {z!r} 0.5 0.5 0.5" for x, y, z in pts.tolist()]
    lines += ["vn 0 0 1", "vt 0 0", "f 1/1/1 2/1/1 3/1/1"]
    (tmp_path / "m.obj").write_text("\n".join(lines) + "\n")
    np.testing.assert_array_equal(read_points(tmp_path / "m.obj", mesh="vertices"), pts)
    assert read_mesh(tmp_path / "m.obj")[1].tolist() == [[0, 1, 2]]


def test_read_errors(tmp_path):
    good = np.zeros((100, 3))
    with pytest.raises(FileNotFoundError, match="missing.ply: no such file"):
        read_points(tmp_path / "missing.ply")
    (tmp_path / "a.dxf").write_text("0\nSECTION")
    with pytest.raises(ValueError, match="unknown point-cloud format"):
        read_points(tmp_path / "a.dxf")
    (tmp_path / "four.xyz").write_text("1 2 3 4\n" * 100)
    with pytest.raises(ValueError, match="4 columns"):
        read_points(tmp_path / "four.xyz")
    (tmp_path / "ragged.txt").write_text("1 2 3\n" * 10 + "1 2\n")
    with pytest.raises(ValueError, match="line 11 has 2 columns"):
        read_points(tmp_path / "ragged.txt")
    (tmp_path / "words.xyz").write_text("1 2 3\na b c\n")
    with pytest.raises(ValueError, match="line 2 is not numeric"):
        read_points(tmp_path / "words.xyz")
    np.save(tmp_path / "two.npy", np.zeros((100, 2)))
    with pytest.raises(ValueError, match="3 columns"):
        read_points(tmp_path / "two.npy")
    nan = good.copy()
    nan[5, 1] = np.nan
    np.save(tmp_path / "nan.npy", nan)
    with pytest.raises(ValueError, match="1 points contain NaN or inf"):
        read_points(tmp_path / "nan.npy")
    np.save(tmp_path / "few.npy", np.zeros((10, 3)))
    with pytest.raises(ValueError, match="10 points, need at least 64"):
        read_points(tmp_path / "few.npy")
    np.savez(tmp_path / "nokey.npz", xyz=good)
    with pytest.raises(ValueError, match="no 'points' array.*xyz"):
        read_points(tmp_path / "nokey.npz")
    (tmp_path / "junk.npy").write_bytes(b"\x00\x01garbage")
    with pytest.raises(ValueError, match="junk.npy: cannot read points"):
        read_points(tmp_path / "junk.npy")
    (tmp_path / "bin.xyz").write_bytes(b"\xff\xfe\x00\x81" * 50)
    with pytest.raises(ValueError, match="bin.xyz"):
        read_points(tmp_path / "bin.xyz")
    (tmp_path / "nomagic.ply").write_text("hello\n")
    with pytest.raises(ValueError, match="not a PLY file"):
        read_points(tmp_path / "nomagic.ply")
    path = write_points(tmp_path / "t.ply", good)
    path.write_bytes(path.read_bytes()[:-50])
    with pytest.raises(ValueError, match="truncated"):
        read_points(path)


def test_write_errors_and_no_partial_files(tmp_path):
    with pytest.raises(ValueError, match="NaN"):
        write_points(tmp_path / "a.ply", np.full((100, 3), np.nan))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        write_points(tmp_path / "a.ply", np.zeros((100, 4)))
    with pytest.raises(ValueError, match="unknown point-cloud format"):
        write_points(tmp_path / "a.stl", np.zeros((100, 3)))
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- ABC fixture


def _grid_cube_mesh(n: int = 4):
    """A unit cube, every face an n x n grid of vertices (shared along edges), as ABC meshes are."""
    verts, index = [], {}

    def vid(p):
        key = tuple(np.round(p, 9))
        if key not in index:
            index[key] = len(verts)
            verts.append(p)
        return index[key]

    tris = []
    s = np.linspace(0, 1, n + 1)
    for axis in range(3):
        for side in (0.0, 1.0):
            u, v = [a for a in range(3) if a != axis]
            ids = np.empty((n + 1, n + 1), dtype=int)
            for i in range(n + 1):
                for j in range(n + 1):
                    p = np.zeros(3)
                    p[axis], p[u], p[v] = side, s[i], s[j]
                    ids[i, j] = vid(p)
            for i in range(n):
                for j in range(n):
                    tris += [(ids[i, j], ids[i + 1, j], ids[i + 1, j + 1]), (ids[i, j], ids[i + 1, j + 1], ids[i, j + 1])]
    return np.array(verts), np.array(tris), vid


def _write_abc(tmp_path, n=4):
    verts, tris, vid = _grid_cube_mesh(n)
    s = np.linspace(0, 1, n + 1)
    bottom_front = [vid(np.array([x, 0.0, 0.0])) for x in s]  # a cube edge, a sharp line
    loop = [vid(np.array([x, 0.0, 0.0])) for x in s] + [vid(np.array([1.0, y, 0.0])) for y in s[1:]] \
        + [vid(np.array([x, 1.0, 0.0])) for x in s[::-1][1:]] + [vid(np.array([0.0, y, 0.0])) for y in s[::-1][1:-1]]
    mid = [vid(np.array([x, 0.0, 0.5])) for x in s]  # not sharp (a line across a face)
    obj = tmp_path / "00000001_abc_trimesh_000.obj"
    obj.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in verts) + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in tris))
    order = [2, 0, 4, 1, 3] if n == 4 else list(range(n + 1))
    shuffled = [bottom_front[i] for i in order]  # scrambled; the parameters (= x) give the order
    yml = tmp_path / "00000001_abc_features_000.yml"
    yml.write_text(
        "curves:\n"
        f"- sharp: true\n  type: Line\n  vert_indices: {shuffled}\n  vert_parameters: {[float(s[i]) for i in order]}\n"
        f"- sharp: true\n  type: Circle\n  vert_indices:\n" + "".join(f"  - {i}\n" for i in loop) +
        f"- sharp: false\n  type: Line\n  vert_indices: {mid}\n"
        "surfaces:\n- type: Plane\n  face_indices: [0, 1]\n"
    )
    return obj, yml, verts


@pytest.mark.parametrize("points", ["surface", "vertices"])
def test_from_abc_fixture(tmp_path, points):
    pytest.importorskip("yaml")
    obj, yml, verts = _write_abc(tmp_path)
    shape = from_abc(obj, yml, n_points=2000, seed=0, points=points)
    assert len(shape.curves) == 2  # the non-sharp curve is dropped
    assert shape.kinds == ["line", "circle"]  # the loop closes on itself: a full circle
    line, loop = shape.curves
    np.testing.assert_allclose(loop[0], loop[-1])
    for c in shape.curves:
        assert np.linalg.norm(np.diff(c, axis=0), axis=1).max() <= 0.005 + 1e-12
    # the cube becomes [-0.95, 0.95]^3: the line is one cube edge, length 1.9
    assert np.isclose(np.linalg.norm(np.diff(line, axis=0), axis=1).sum(), 1.9)
    np.testing.assert_allclose(np.abs(shape.curve_points()).max(), 0.95)
    pts = shape.points
    assert np.abs(pts).max() <= 0.95 + 1e-6
    on_surface = np.isclose(np.abs(pts), 0.95, atol=1e-5).any(axis=1)
    assert on_surface.all()
    if points == "vertices":
        assert len(pts) == len(verts) and shape.normals is None
    else:
        assert len(pts) == 2000 and shape.normals.shape == (2000, 3)
    np.testing.assert_allclose(shape.shape_to_source(line[:1]), [[0.0, 0.0, 0.0]], atol=1e-9)  # ordered by parameter
    np.testing.assert_allclose(shape.shape_to_source(line[-1:]), [[1.0, 0.0, 0.0]], atol=1e-9)


def test_from_abc_errors(tmp_path):
    pytest.importorskip("yaml")
    obj, yml, _ = _write_abc(tmp_path)
    with pytest.raises(FileNotFoundError):
        from_abc(tmp_path / "none.obj", yml)
    with pytest.raises(FileNotFoundError):
        from_abc(obj, tmp_path / "none.yml")
    bad = tmp_path / "bad.yml"
    bad.write_text("curves:\n- sharp: true\n  type: Line\n  vert_indices: [0, 99999]\n")
    with pytest.raises(ValueError, match="refers to vertex 99999"):
        from_abc(obj, bad)
    bad.write_text("surfaces: []\n")
    with pytest.raises(ValueError, match="no 'curves' list"):
        from_abc(obj, bad)
    bad.write_text("curves: [unclosed\n")
    with pytest.raises(ValueError, match="not a readable YAML"):
        from_abc(obj, bad)
    with pytest.raises(ValueError, match="'surface' or 'vertices'"):
        from_abc(obj, yml, points="faces")


def test_read_obj_mesh_fans_polygons(tmp_path):
    (tmp_path / "q.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\nf -4 -3 -2\n")
    v, t = read_obj_mesh(tmp_path / "q.obj")
    assert v.shape == (4, 3) and t.tolist() == [[0, 1, 2], [0, 2, 3], [0, 1, 2]]
    (tmp_path / "r.obj").write_text("v 0 0 0\nf 1 2 3\n")
    with pytest.raises(ValueError, match="does not exist"):
        read_obj_mesh(tmp_path / "r.obj")


@settings(max_examples=30)
@given(seed=st.integers(0, 2**32 - 1))
def test_sample_surface_is_area_weighted_and_on_the_mesh(seed):
    from nervecore.data.brep import sample_surface

    rng = np.random.default_rng(seed)
    k = rng.uniform(0.2, 5.0)  # the second triangle is k times the first one's area
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1 + k], [0, 1, 1]], dtype=float)
    t = np.array([[0, 1, 2], [3, 4, 5]])
    pts, nrm = sample_surface(v, t, 4000, rng)
    first = np.isclose(pts[:, 2], 0.0)
    second = np.isclose(pts[:, 0], 0.0) & (pts[:, 2] >= 1 - 1e-12)
    assert np.all(first | second)
    assert np.all(pts[first, 0] + pts[first, 1] <= 1 + 1e-12) and np.all(pts[first, :2] >= -1e-12)
    frac = first.mean()
    assert abs(frac - 1 / (1 + k)) < 4 * np.sqrt(frac * (1 - frac) / 4000) + 0.01
    np.testing.assert_allclose(np.abs(nrm[first]), [[0, 0, 1]] * first.sum())


@settings(max_examples=30)
@given(seed=st.integers(0, 2**32 - 1), extent=st.floats(0.1, 1.0))
def test_normalize_together_box(seed, extent):
    from nervecore.data.shape import normalize_together

    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(50, 3)) * rng.uniform(0.01, 100, 3) + rng.normal(size=3) * 100
    curves = [rng.normal(size=(5, 3)) * 50 for _ in range(3)]
    norm = normalize_together(pts, curves, extent)
    allp = norm.to_grid(np.concatenate([pts] + curves))
    assert np.isclose(np.abs(allp).max(), extent)
    np.testing.assert_allclose((allp.max(0) + allp.min(0)) / 2, 0, atol=1e-9)


@pytest.mark.parametrize("suffix", [".xyz", ".ply"])
def test_text_readers_parse_with_loadtxt(tmp_path, suffix, monkeypatch):
    """The text readers hand the whole vertex block to np.loadtxt's C parser in one call (the old
    Python loops took 3-6x as long; the timing itself lives in benchmarks/README.md), exactly."""
    import nervecore.data.readers as readers

    pts = np.random.default_rng(0).normal(size=(20_000, 3))
    path = write_points(tmp_path / f"big{suffix}", pts, binary=False)
    calls = []
    real = np.loadtxt

    def spy(*a, **k):
        out = real(*a, **k)
        calls.append(out.shape)
        return out

    monkeypatch.setattr(readers.np, "loadtxt", spy)
    np.testing.assert_array_equal(read_points(path), pts)
    assert any(shape[0] == len(pts) for shape in calls), calls  # one call parsed every vertex
