"""Mesh type, file I/O and the validator: one test per bad-input class."""
from __future__ import annotations

import gzip
import logging

import numpy as np
import pytest

from skelbench import Mesh, MeshError, SkelbenchError, load_mesh, save_mesh, validate_mesh
from skelbench.geometry.mesh import vertex_normals
from helpers import merge
from skelbench.geometry.shapes import ellipsoid, sphere

TET_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
TET_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])  # outward


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_bytes(text.encode() if isinstance(text, str) else text)
    return p


def obj_text(V, F, extra=""):
    return "".join(f"v {x} {y} {z}\n" for x, y, z in V) + "".join(
        "f " + " ".join(str(i + 1) for i in f) + "\n" for f in F) + extra


def check(exc, problem, fragment):
    assert exc.value.problem == problem
    assert fragment in str(exc.value)


# ---------------------------------------------------------------------------- the type
def test_mesh_is_canonical_and_immutable():
    m = Mesh(TET_V.astype(np.float32), TET_F.astype(np.int32))
    assert m.V.dtype == np.float64 and m.F.dtype == np.int64
    assert m.V.flags.c_contiguous and m.F.flags.c_contiguous
    with pytest.raises(ValueError):
        m.V[0, 0] = 5.0
    import dataclasses

    with pytest.raises(dataclasses.FrozenInstanceError):
        m.V = np.zeros((4, 3))


def test_mesh_copies_its_input():
    V = TET_V.copy()
    m = Mesh(V, TET_F)
    V[0] = 9.0
    assert m.V[0, 0] == 0.0


def test_mesh_rejects_wrong_shapes():
    with pytest.raises(MeshError) as e:
        Mesh(np.zeros((4, 2)), TET_F)
    assert e.value.problem == "shape"
    with pytest.raises(MeshError) as e:
        Mesh(TET_V, np.zeros((2, 4), int))
    assert e.value.problem == "non_triangle"


def test_errors_are_value_errors():
    assert issubclass(MeshError, SkelbenchError) and issubclass(SkelbenchError, ValueError)


def test_tetrahedron_is_valid_and_outward():
    m = validate_mesh(Mesh(TET_V, TET_F))
    assert m.signed_volume == pytest.approx(1 / 6)


def test_sphere_normals_are_radial():
    m = sphere(n_lon=64, n_lat=32)
    for w in ("area", "max"):
        N = vertex_normals(m.V, m.F, weighting=w)
        radial = m.V / np.linalg.norm(m.V, axis=1, keepdims=True)
        assert np.einsum("ij,ij->i", N, radial).min() > 0.999  # measured 0.9999+; margin 10x on 1 - cos


# ---------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("ext", [".obj", ".off", ".ply", ".obj.gz", ".off.gz", ".ply.gz"])
def test_save_load_round_trip_is_exact(tmp_path, ext):
    m = ellipsoid(16, 9)
    p = save_mesh(m, tmp_path / f"e{ext}")
    m2 = load_mesh(p)
    np.testing.assert_array_equal(m2.F, m.F)
    np.testing.assert_array_equal(m2.V, m.V)  # OBJ/OFF print 17 digits, PLY is binary


@pytest.mark.parametrize("ext", [".stl", ".stl.gz"])
def test_stl_round_trip_merges_corners(tmp_path, ext):
    m = ellipsoid(16, 9)
    m2 = load_mesh(save_mesh(m, tmp_path / f"e{ext}"))
    assert m2.n_vertices == m.n_vertices and m2.n_faces == m.n_faces
    order = lambda V: V[np.lexsort(np.round(V, 5).T)]  # noqa: E731 - STL keeps no vertex order
    np.testing.assert_allclose(order(m2.V), order(m.V), atol=1e-6)  # STL stores float32
    assert m2.signed_volume == pytest.approx(m.signed_volume, rel=1e-6)


def test_save_is_atomic_and_leaves_no_temp_files(tmp_path):
    save_mesh(ellipsoid(8, 5), tmp_path / "a.obj")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.obj"]


# ---------------------------------------------------------------------------- bad files
def test_missing_file(tmp_path):
    with pytest.raises(MeshError) as e:
        load_mesh(tmp_path / "nope.obj")
    check(e, "missing", "no such file")
    assert "nope.obj" in str(e.value)


def test_empty_file(tmp_path):
    with pytest.raises(MeshError) as e:
        load_mesh(write(tmp_path, "empty.obj", ""))
    check(e, "empty", "empty")


@pytest.mark.parametrize("ext", [".obj", ".off", ".ply", ".stl"])
def test_garbage_file(tmp_path, ext):
    with pytest.raises(MeshError) as e:
        load_mesh(write(tmp_path, "junk" + ext, b"this is not a mesh\n\x00\x01\x02"))
    assert e.value.problem == "garbage"
    assert "junk" + ext in str(e.value)


def test_corrupt_gzip(tmp_path):
    with pytest.raises(MeshError) as e:
        load_mesh(write(tmp_path, "bad.obj.gz", b"not gzip at all"))
    check(e, "garbage", "gzip")


def test_unknown_extension(tmp_path):
    with pytest.raises(MeshError) as e:
        load_mesh(write(tmp_path, "mesh.xyz", "1 2 3\n"))
    check(e, "unknown_format", ".obj")


def test_polygons_are_triangulated_and_logged(tmp_path, caplog):
    # a cube of 6 quads
    V = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]]
    Q = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
    p = write(tmp_path, "cube.obj", obj_text(V, Q))
    with caplog.at_level(logging.WARNING):
        m = load_mesh(p)
    assert m.n_faces == 12 and "triangulated" in caplog.text
    assert m.signed_volume == pytest.approx(1.0)
    with pytest.raises(MeshError) as e:
        load_mesh(p, triangulate=False)
    check(e, "non_triangle", "polygons")


def test_out_of_range_indices(tmp_path):
    p = write(tmp_path, "oor.obj", obj_text(TET_V, [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 9]]))
    with pytest.raises(MeshError) as e:
        load_mesh(p)
    check(e, "index_range", "outside 0..3")


@pytest.mark.parametrize("token", ["nan", "inf"])
def test_non_finite_coordinates_in_file(tmp_path, token):
    text = f"OFF\n4 4 0\n0 0 0\n1 0 0\n0 {token} 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"
    with pytest.raises(MeshError) as e:
        load_mesh(write(tmp_path, "nan.off", text))
    check(e, "non_finite", "NaN/Inf")


def test_non_finite_coordinates_in_arrays():
    V = TET_V.copy()
    V[2, 1] = np.nan
    with pytest.raises(MeshError) as e:
        validate_mesh(Mesh(V, TET_F))
    check(e, "non_finite", "vertex 2")


def test_open_mesh(tmp_path):
    p = write(tmp_path, "open.obj", obj_text(TET_V, TET_F[:3]))
    with pytest.raises(MeshError) as e:
        load_mesh(p)
    check(e, "open", "3 boundary edges")


@pytest.mark.filterwarnings("ignore")
def test_registry_open_mesh_is_refused():
    from conftest import NO_DATA, have_data
    from skelbench.geometry import data

    if not have_data():
        pytest.skip(NO_DATA)
    with pytest.raises(MeshError) as e:
        data.load("bar")
    check(e, "open", "60 boundary edges")


def test_non_manifold_edge():
    # three tetrahedra-ish fins sharing the edge (0, 1): edge used by 3 faces
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], float)
    F = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    with pytest.raises(MeshError) as e:
        validate_mesh(Mesh(V, F))
    check(e, "non_manifold", "more than two faces")


def test_non_manifold_vertex():
    # two closed tetrahedra glued at one vertex (a bowtie): every edge has two faces, vertex 0 has two fans
    V = np.concatenate([TET_V, -TET_V[1:]])  # the second is the first mirrored through the shared vertex 0
    F = np.concatenate([TET_F, np.where(TET_F == 0, 0, TET_F + 3)[:, ::-1]])
    with pytest.raises(MeshError) as e:
        validate_mesh(Mesh(V, F))
    check(e, "non_manifold", "vertices are non-manifold")


def test_degenerate_face_with_repeated_index():
    F = TET_F.copy()
    F[3] = [1, 2, 2]
    with pytest.raises(MeshError) as e:
        validate_mesh(Mesh(TET_V, F))
    check(e, "degenerate_face", "repeat a vertex")


def test_zero_area_face():
    # move one vertex onto the midpoint of its face's opposite edge: that face has zero area, the mesh stays closed
    m = ellipsoid(8, 5)
    V = m.V.copy()
    i, j, k = m.F[10]
    V[k] = 0.5 * (V[i] + V[j])  # face 10 collapses to a segment
    with pytest.raises(MeshError) as e:
        validate_mesh(Mesh(V, m.F))
    check(e, "degenerate_face", "zero area")


def test_duplicated_vertices():
    V = np.concatenate([TET_V, TET_V[:1]])
    F = TET_F.copy()
    F[0, 0] = 4  # one face uses the duplicate: two positions coincide
    with pytest.raises(MeshError) as e:
        validate_mesh(Mesh(V, F))
    assert e.value.problem in ("duplicate_vertices",)
    assert "merge_duplicates=True" in str(e.value)


def test_duplicated_vertices_merged_on_request(tmp_path):
    V = np.concatenate([TET_V, TET_V[:1]])
    F = TET_F.copy()
    F[0, 0] = 4
    p = write(tmp_path, "dup.obj", obj_text(V, F))
    with pytest.raises(MeshError):
        load_mesh(p)
    m = load_mesh(p, merge_duplicates=True)
    assert m.n_vertices == 4


def test_inconsistent_orientation():
    F = TET_F.copy()
    F[1] = F[1, ::-1]
    with pytest.raises(MeshError) as e:
        validate_mesh(Mesh(TET_V, F))
    check(e, "inconsistent_orientation", "reorient")


def test_inward_orientation_is_fixed_and_logged(caplog):
    m = ellipsoid(16, 9)
    inward = Mesh(m.V, m.F[:, ::-1])
    with caplog.at_level(logging.WARNING):
        fixed = validate_mesh(inward, source="inward.obj")
    assert "flipped" in caplog.text and "inward.obj" in caplog.text
    np.testing.assert_array_equal(fixed.F, m.F)
    with pytest.raises(MeshError) as e:
        validate_mesh(inward, fix_orientation=False)
    check(e, "inward", "point inward")


def test_several_components():
    m = merge(ellipsoid(8, 5), Mesh(ellipsoid(8, 5).V + 3.0, ellipsoid(8, 5).F))
    with pytest.raises(MeshError) as e:
        validate_mesh(m)
    check(e, "components", "2 connected components")


def test_unreferenced_vertices_are_dropped(caplog):
    V = np.concatenate([TET_V, [[5.0, 5.0, 5.0]]])
    with caplog.at_level(logging.WARNING):
        m = validate_mesh(Mesh(V, TET_F))
    assert m.n_vertices == 4 and "unreferenced" in caplog.text


def test_empty_mesh():
    with pytest.raises(MeshError) as e:
        validate_mesh(Mesh(np.zeros((0, 3)), np.zeros((0, 3), int)))
    check(e, "empty", "empty")


def test_gz_of_bad_content_names_the_file(tmp_path):
    p = write(tmp_path, "x.off.gz", gzip.compress(b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"))
    with pytest.raises(MeshError) as e:
        load_mesh(p)
    check(e, "open", "x.off.gz")
