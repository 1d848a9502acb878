"""The skeleton extractor (docs/methods.md §1.1–1.2): ε(rest) ≈ 0, poles inside and on the medial sheet,
the filters that make it so, the cache."""
from __future__ import annotations

import logging

import numpy as np
import pytest

from conftest import requires_data
from skelbench import SkelbenchError, epsilon_stats, extract_skeleton, self_intersections
from skelbench.geometry.shapes import capsule, ellipsoid, ellipsoid_fig12
from skelbench.skeleton.skeletal_mesh import circumcenters, tangential_flow

# Acceptance: ε of an undeformed mesh against its own skeleton is ≤ 1e-6 × bbox diagonal per vertex.
# Measured: ≤ 3e-17 per vertex on every mesh below; the farthest pole's ball is empty, so f(x_i) = 0
# up to rounding. 1e-6 is the bound (the empty-ball tolerance), ten orders above what we see.
EPS_PER_VERTEX = 1e-6


def inside(mesh, P):
    import igl

    return igl.fast_winding_number(mesh.V, mesh.F, np.ascontiguousarray(P))


def assert_rest_eps_zero(mesh, skel):
    st = epsilon_stats(mesh.V, skel.centers, skel.radii)
    assert st["eps"] <= EPS_PER_VERTEX * mesh.bbox_diagonal * mesh.n_vertices, st


@pytest.mark.parametrize("make", [ellipsoid, ellipsoid_fig12], ids=["fig13", "fig12"])
def test_rest_epsilon_of_the_ellipsoids_is_zero(make):
    m = make()
    assert_rest_eps_zero(m, extract_skeleton(m))


def test_ellipsoid_poles_lie_on_the_analytic_medial_sheet(fig13_skel):
    a, b, c = 1.0, 0.5, 0.25
    S = fig13_skel.centers
    assert fig13_skel.valid.all()
    assert np.abs(S[:, 2]).max() <= 1e-3  # measured 4e-16
    rho = (S[:, 0] / ((a * a - c * c) / a)) ** 2 + (S[:, 1] / ((b * b - c * c) / b)) ** 2
    assert rho.max() <= 1.0 + 1e-3  # inside the sheet's ellipse; measured 0.9990
    assert fig13_skel.radii.max() == pytest.approx(c, rel=1e-2)  # R = c at the centre


def test_ellipsoid_poles_are_inside(fig13, fig13_skel):
    assert inside(fig13, fig13_skel.centers).min() > 0.5


def test_without_the_filters_poles_leave_the_solid(fig13):
    """docs/methods.md §1.1/§9 pitfall: drop the sliver, bbox and empty-ball filters and bogus circumcentres win."""
    bad = extract_skeleton(fig13, cache=False, min_tet_quality=0.0, bbox_scale=1e9, empty_ball_tol=1e9,
                           inside_check=False)
    assert np.abs(bad.centers[:, 2]).max() > 0.1  # measured 0.64: far off the z = 0 sheet
    st = epsilon_stats(fig13.V, bad.centers, bad.radii)
    assert st["eps"] > 1.0  # and ε of the undeformed mesh is no longer 0


@pytest.mark.parametrize("filt", [dict(min_tet_quality=0.0), dict(bbox_scale=1e9, min_tet_quality=0.0)])
def test_the_empty_ball_filter_alone_rescues_the_poles(fig13, filt):
    sk = extract_skeleton(fig13, cache=False, inside_check=False, **filt)
    assert np.abs(sk.centers[:, 2]).max() <= 1e-3
    assert sk.info["n_empty_ball_rejected"] > 0  # measured 1079 / 1581: the filter did the work


REGISTRY_MESHES = [
    "armadillo", "armadillo_49990v", "armadillo_14587v", "armadillo_8988v", "homer", "dragon", "dragon_10002v",
    "bunny", "bunny_3485v", "spot", "bob", "cactus", "cylinder", "fertility", "horse", "horse_9926v", "centaur",
    "dinosaur", "elephant", "arm", "hand", "cheburashka",
]


@requires_data
@pytest.mark.parametrize("name", REGISTRY_MESHES)
@pytest.mark.filterwarnings("ignore")
def test_registry_mesh_rest_eps_zero_poles_inside_and_known_self_intersections(name):
    from skelbench.geometry import data

    m = data.load(name)
    sk = extract_skeleton(m)
    assert_rest_eps_zero(m, sk)
    assert inside(m, sk.centers[sk.valid]).min() > 0.5  # measured ≥ 0.996 on every mesh
    assert sk.valid.mean() > 0.998  # measured: at most 15 of 15,768 vertices (centaur) lack a pole
    # the stored meshes' own intersections (dragon, horse, centaur are not clean scans); 0 elsewhere
    assert self_intersections(m.V, m.F) == data.REGISTRY[name].rest_self_intersections


def test_every_closed_registry_mesh_is_tested():
    from skelbench.geometry import data

    # the full Stanford Armadillo is not in the data folder (docs/data.md: the registry lists it, CI lacks it)
    assert set(REGISTRY_MESHES) == set(data.mesh_names()) - {"armadillo_stanford"}


@pytest.mark.parametrize("pole", ["deepest", "mean"])
def test_pole_variants_stay_inside(fig13, pole):
    sk = extract_skeleton(fig13, pole=pole, cache=False)
    assert inside(fig13, sk.centers).min() > 0.5
    assert np.abs(sk.centers[:, 2]).max() < 0.05  # the mean leaves the sheet a little (measured 0.032)


def test_translation_and_scale_move_the_skeleton_with_the_mesh():
    m = ellipsoid_fig12()
    s0 = extract_skeleton(m, cache=False)
    from skelbench import Mesh

    m2 = Mesh(2.5 * m.V + np.array([3.0, -1.0, 7.0]), m.F)
    s1 = extract_skeleton(m2, cache=False)
    np.testing.assert_allclose(s1.radii, 2.5 * s0.radii, rtol=1e-9)
    # poles move with the mesh, except where two candidates tie for the farthest (mirror-symmetric
    # Voronoi vertices of the middle ring: same radius, rounding picks one) - measured 34 of 2452
    moved = np.linalg.norm(s1.centers - (2.5 * s0.centers + [3.0, -1.0, 7.0]), axis=1) > 1e-9
    assert moved.mean() < 0.02


def test_eq1_rebuilds_the_surface(fig13, fig13_skel):
    np.testing.assert_allclose(fig13_skel.surface(), fig13.V, atol=1e-12)


def test_circumcenters_are_equidistant():
    rng = np.random.default_rng(0)
    P = rng.normal(size=(40, 3))
    tets = np.array([rng.choice(40, 4, replace=False) for _ in range(50)])
    c, q = circumcenters(P, tets)
    d = np.linalg.norm(P[tets] - c[:, None], axis=2)
    np.testing.assert_allclose(d, d[:, :1].repeat(4, 1), rtol=1e-9)
    assert (q > 0).all()


def test_flow_moves_poles_only_inward_and_grows_radii(fig13, fig13_skel):
    S, moved = tangential_flow(fig13.V, fig13_skel.centers, fig13.F, fig13_skel.valid, iterations=10)
    d = S - fig13_skel.centers
    assert moved > 0
    # each step is along -N_i: the displacement is parallel to N and points away from x
    N = fig13_skel.normals
    cross = np.linalg.norm(np.cross(d, N), axis=1)
    assert cross.max() < 1e-9
    assert (np.einsum("ij,ij->i", d, N) <= 1e-15).all()
    R = np.linalg.norm(fig13.V - S, axis=1)
    assert (R >= fig13_skel.radii - 1e-15).all()


def test_flow_on_breaks_rest_epsilon_which_is_why_it_is_off_by_default(fig13):
    sk = extract_skeleton(fig13, flow_iterations=10)
    assert sk.info["n_flow_moved"] > 0
    assert epsilon_stats(fig13.V, sk.centers, sk.radii)["eps"] > 1e-3


def test_canal_surface_poles_collapse_to_the_axis():
    m = capsule(squash=1.0)
    sk = extract_skeleton(m, cache=False)
    body = np.abs(m.V[:, 0]) < 0.9
    assert np.linalg.norm(sk.centers[body][:, 1:], axis=1).max() < 0.02  # on the x axis (measured 0.0)


def test_bad_parameters():
    m = ellipsoid(16, 9)
    with pytest.raises(SkelbenchError, match="pole variant"):
        extract_skeleton(m, pole="nearest", cache=False)
    with pytest.raises(SkelbenchError, match="bbox_scale"):
        extract_skeleton(m, bbox_scale=0.5, cache=False)


# ---------------------------------------------------------------------------- cache
def test_cache_hit_returns_the_same_arrays(tmp_path):
    m = ellipsoid_fig12()
    a = extract_skeleton(m, cache=tmp_path)
    b = extract_skeleton(m, cache=tmp_path)
    assert not a.info["from_cache"] and b.info["from_cache"]
    for k in ("centers", "radii", "faces", "normals", "valid"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    files = list((tmp_path / "skeletons").iterdir())
    assert len(files) == 1 and files[0].suffix == ".npz"  # atomic write: no temp file left


def test_cache_key_depends_on_parameters_and_mesh(tmp_path):
    m = ellipsoid_fig12()
    extract_skeleton(m, cache=tmp_path)
    extract_skeleton(m, cache=tmp_path, pole="deepest")
    extract_skeleton(ellipsoid(70, 35), cache=tmp_path)
    assert len(list((tmp_path / "skeletons").iterdir())) == 3


@pytest.mark.parametrize("damage", ["truncate", "garbage", "tamper"])
def test_corrupt_cache_is_rebuilt(tmp_path, caplog, damage):
    m = ellipsoid_fig12()
    a = extract_skeleton(m, cache=tmp_path)
    f = next((tmp_path / "skeletons").iterdir())
    raw = f.read_bytes()
    if damage == "truncate":
        f.write_bytes(raw[: len(raw) // 2])
    elif damage == "garbage":
        f.write_bytes(b"\x00" * 100)
    else:  # a valid npz whose arrays do not match their checksum
        with np.load(f) as z:
            arrays = {k: z[k] for k in z.files}
        arrays["radii"] = arrays["radii"] * 1.5
        np.savez(f.with_suffix(""), **arrays)
    with caplog.at_level(logging.WARNING):
        b = extract_skeleton(m, cache=tmp_path)
    assert "rebuilding" in caplog.text and not b.info["from_cache"]
    np.testing.assert_array_equal(a.radii, b.radii)


@requires_data
@pytest.mark.parametrize("name", ["dragon_10002v", "centaur", "horse_9926v", "cheburashka"])
@pytest.mark.filterwarnings("ignore")
def test_empty_ball_test_on_ill_shaped_tets_only_gives_the_same_poles(name):
    """The empty-ball test runs on tets of quality < 1e-3 only; on the meshes with the most
    rejected candidates (hundreds by the inside test) the poles equal those of testing every tet."""
    from skelbench.geometry import data

    m = data.load(name)
    every = extract_skeleton(m, cache=False, kernel="numpy", empty_ball_quality=np.inf)
    some = extract_skeleton(m, cache=False, kernel="numpy")
    np.testing.assert_array_equal(some.centers, every.centers)


@pytest.mark.parametrize("pole", ["farthest", "deepest"])
def test_compiled_kernel_equals_the_numpy_reference_up_to_ties(fig13, pole):
    a = extract_skeleton(fig13, cache=False, kernel="numba", pole=pole)
    b = extract_skeleton(fig13, cache=False, kernel="numpy", pole=pole)
    np.testing.assert_array_equal(a.valid, b.valid)
    np.testing.assert_allclose(a.radii, b.radii, rtol=0, atol=1e-12 * fig13.bbox_diagonal)
    # candidates of equal radius (mirror-symmetric Voronoi vertices) may be broken differently by
    # rounding: measured 18 of 9,802 vertices for the farthest pole, all with radii equal to 1e-15
    differ = np.linalg.norm(a.centers - b.centers, axis=1) > 1e-12 * fig13.bbox_diagonal
    assert differ.mean() < 0.01


@pytest.mark.parametrize("axes,rank,word", [((1, 1, 1), 0, "point"), ((1, 0.5, 0.5), 1, "curve"), ((1, 0.5, 0.25), 2, None)])
def test_degenerate_medial_axes_are_flagged(caplog, axes, rank, word):
    """A sphere's medial axis is a point, a spheroid's a segment (the paper's canal-surface caveat)."""
    m = ellipsoid(40, 21, axes)
    with caplog.at_level(logging.WARNING):
        sk = extract_skeleton(m, cache=False)
    assert sk.info["medial_rank"] == rank
    if word:
        assert f"degenerates to a {word}" in caplog.text
    else:
        assert "degenerates" not in caplog.text


@pytest.mark.parametrize("scale", [1e-6, 1e6])
def test_the_pipeline_scales_with_the_model(scale):
    """Results scale with the model; no tolerance is absolute."""
    from skelbench import Mesh, SkeletalMesh, epsilon
    from skelbench.method import Setup
    from skelbench.reconstruction.variational import precompute, reconstruct
    from skelbench.rigging.rig import Pose, two_bone_rig
    from skelbench.rigging.skinning import setup_weights

    m = ellipsoid(40, 21)
    ms = Mesh(scale * m.V, m.F)
    sk, sks = extract_skeleton(m, cache=False), extract_skeleton(ms, cache=False)
    # the skeleton scales: radii exactly; poles except where equal-radius candidates tie (measured 18-21 of 802)
    np.testing.assert_allclose(sks.radii / scale, sk.radii, rtol=0, atol=1e-12)
    assert (np.linalg.norm(sks.centers / scale - sk.centers, axis=1) > 1e-9).mean() < 0.05

    def run(mesh, skel):
        rig = two_bone_rig(mesh.V)
        Wm, Ws = setup_weights(mesh.V, mesh.F, skel.centers, rig, kind="logistic", width=0.5)
        setup = Setup(mesh, skel, rig, Wm, Ws)
        Sd = setup.deformed_skeleton(Pose.from_spec(rig, {"bones": {"right": {"axis": [0, 1, 0], "angle_deg": 30}}}))
        X = reconstruct(precompute(mesh, skel), Sd)
        return X, epsilon(X, Sd, skel.radii)

    # given the same skeleton scaled, the method and ε scale to rounding
    scaled = SkeletalMesh(scale * sk.centers, scale * sk.radii, sk.faces, sk.normals, sk.valid)
    X1, e1 = run(m, sk)
    Xs, es = run(ms, scaled)
    np.testing.assert_allclose(Xs / scale, X1, rtol=0, atol=1e-9)
    assert es / scale == pytest.approx(e1, rel=1e-9)


# ---------------------------------------------------------------------------- TetGen's Delaunay (issue 17)
def general_position(seed: int = 0):
    """The 1.6K-triangle ellipsoid with its vertices moved by 5% of an edge: no five cospherical."""
    from skelbench.geometry.mesh import Mesh

    m = ellipsoid(40, 21)
    h = np.linalg.norm(m.V[m.F[:, 0]] - m.V[m.F[:, 1]], axis=1).mean()
    return Mesh(m.V + np.random.default_rng(seed).normal(size=m.V.shape) * 0.05 * h, m.F)


def test_tetgen_gives_qhulls_tetrahedra_and_poles_in_general_position():
    pytest.importorskip("igl.copyleft.tetgen", reason="this libigl build has no copyleft TetGen module (skeleton=tetgen is optional; Qhull is the default)")
    from skelbench.skeleton.skeletal_mesh import delaunay_tets

    m = general_position()
    key = lambda T: set(map(tuple, np.sort(T, axis=1)))  # noqa: E731
    assert key(delaunay_tets(m.V, "qhull")) == key(delaunay_tets(m.V, "tetgen"))
    a = extract_skeleton(m, cache=False)
    b = extract_skeleton(m, cache=False, delaunay="tetgen")
    np.testing.assert_array_equal(a.valid, b.valid)
    # the same tetrahedra listed in another vertex order: circumcentres equal to rounding
    # (measured 3e-16 × diag here, 1.7e-14 on the 86K Armadillo, whose 289,480 tetrahedra agree too)
    np.testing.assert_allclose(b.centers, a.centers, atol=1e-12 * m.bbox_diagonal, rtol=0)
    assert b.params["delaunay"] == "tetgen" and "delaunay" not in a.params  # the Qhull cache keys are unchanged
    assert_rest_eps_zero(m, b)


def test_tetgen_differs_from_qhull_only_where_the_delaunay_is_not_unique(fig13):
    """The Fig. 13 ellipsoid's lat-long grid is symmetric: many points share empty spheres, the
    Delaunay tetrahedralisation is not unique and Qhull's triangulated output holds flat ones."""
    pytest.importorskip("igl.copyleft.tetgen", reason="this libigl build has no copyleft TetGen module (skeleton=tetgen is optional; Qhull is the default)")
    from skelbench.skeleton.skeletal_mesh import circumcenters, delaunay_tets

    Tq, Tt = delaunay_tets(fig13.V, "qhull"), delaunay_tets(fig13.V, "tetgen")
    assert len(Tq) > len(Tt)  # measured 54,160 against 49,836
    assert (circumcenters(fig13.V, Tq)[1] < 1e-9).sum() > 1000  # measured 9,098 slivers (2,017 flat) in Qhull's
    a = extract_skeleton(fig13, cache=False)
    b = extract_skeleton(fig13, cache=False, delaunay="tetgen")
    # measured: 74 of the 9,802 poles move by more than rounding (at most 0.73% of the diagonal)
    moved = np.linalg.norm(a.centers - b.centers, axis=1) > 1e-12 * fig13.bbox_diagonal
    assert 0 < moved.sum() < 200
    assert_rest_eps_zero(fig13, b)  # still a valid skeleton: every ball empty, ε(rest) = 0 (measured 3e-13)


def test_an_unknown_delaunay_backend_is_refused(fig13):
    with pytest.raises(SkelbenchError, match="unknown Delaunay backend"):
        extract_skeleton(fig13, cache=False, delaunay="cgal")
