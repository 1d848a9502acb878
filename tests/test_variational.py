"""The paper's method on the Fig. 13 case: invariants first, then the measured thresholds."""
from __future__ import annotations

import numpy as np
import pytest

from skelbench import epsilon, extract_skeleton, self_intersections
from helpers import prepared
from skelbench.reconstruction.evolution import evolve
from skelbench.reconstruction.variational import precompute, reconstruct, triangle_maps
from skelbench.rigging.rig import Pose, forward_kinematics
from skelbench.rigging.skinning import lbs


@pytest.fixture(scope="module")
def f13():
    p = prepared("ellipsoid_fig13")
    return p, precompute(p.case.mesh, p.skel)


def random_rigid(seed):
    rng = np.random.default_rng(seed)
    Q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    return Q * np.sign(np.linalg.det(Q)), rng.normal(size=3) * 3


def test_identity_pose_gives_the_rest_mesh(f13):
    p, pre = f13
    R, t = forward_kinematics(p.case.rig, Pose.identity(p.case.rig))
    Sd = lbs(p.skel.centers, p.W_skel, R, t)
    np.testing.assert_allclose(reconstruct(pre, Sd), p.case.mesh.V, atol=1e-10, rtol=0)  # measured 1.6e-14


@pytest.mark.parametrize("seed", range(3))
def test_rigid_motion_of_every_bone_moves_the_mesh_rigidly(f13, seed):
    p, pre = f13
    Q, tr = random_rigid(seed)
    R, t = forward_kinematics(p.case.rig, Pose.rigid(p.case.rig, Q, tr))
    Sd = lbs(p.skel.centers, p.W_skel, R, t)
    np.testing.assert_allclose(reconstruct(pre, Sd), p.case.mesh.V @ Q.T + tr, atol=1e-8, rtol=0)


def test_uniform_scaling_of_the_skeleton_keeps_every_radius(f13):
    p, pre = f13
    lam = 1.7
    Sd = lam * p.skel.centers + [0.5, 0.0, -1.0]
    M, bad = triangle_maps(p.skel.centers, Sd, p.case.mesh.F, min_edge=pre.min_edge, neighbors=pre.neighbors)
    # M_T = I for every triangle, fallbacks included; near-degenerate frames (sin ~ 1e-6) amplify rounding
    # to 6e-10 (measured), hence the tolerance
    np.testing.assert_allclose(M, np.repeat(np.eye(3)[None], len(M), 0), atol=1e-8)
    _, XF, _ = reconstruct(pre, Sd, return_fragments=True)
    F = p.case.mesh.F
    dist = np.linalg.norm(XF - Sd[F], axis=2)
    np.testing.assert_allclose(dist, p.skel.radii[F], atol=1e-12)  # every fragment keeps R_i


def test_degenerate_skeletal_triangles_are_a_small_fraction(f13):
    p, pre = f13
    _, _, bad = reconstruct(pre, p.Sd, return_fragments=True)
    assert 0.005 < bad.mean() < 0.03  # measured 1.5% (292 of 19,600); docs/methods.md §1.4: about 2%


def test_inputs_are_not_modified(f13):
    p, pre = f13
    S0, V0 = p.skel.centers.copy(), p.case.mesh.V.copy()
    Sd = p.Sd.copy()
    reconstruct(pre, Sd)
    np.testing.assert_array_equal(Sd, p.Sd)
    np.testing.assert_array_equal(p.skel.centers, S0)
    np.testing.assert_array_equal(p.case.mesh.V, V0)


def test_scipy_backend_agrees_with_cholespy(f13):
    p, pre = f13
    pre2 = precompute(p.case.mesh, p.skel, backend="scipy")
    np.testing.assert_allclose(reconstruct(pre2, p.Sd), reconstruct(pre, p.Sd), atol=1e-10)


@pytest.fixture(scope="module")
def f13_eps(f13):
    p, pre = f13
    R = p.skel.radii
    X = reconstruct(pre, p.Sd)
    Xssd = lbs(p.case.mesh.V, p.W_mesh, p.R, p.t)
    return {"ssd": epsilon(Xssd, p.Sd, R), "var": epsilon(X, p.Sd, R), "X": X, "Xssd": Xssd}


def test_fig13_variational_beats_ssd_threefold(f13_eps):
    # acceptance: ε(variational) ≤ ε(SSD)/3 (paper 5.3×). Measured: SSD 12.58, variational 1.70 (7.4×).
    assert f13_eps["var"] <= f13_eps["ssd"] / 3
    assert 10.0 < f13_eps["ssd"] < 15.0  # measured 12.58 (docs/methods.md §9's prototype: 12.6)
    assert f13_eps["var"] < 2.2  # measured 1.70; margin 30%


def test_fig13_evolution_lowers_eps_tenfold_without_new_self_intersections(f13, f13_eps):
    p, pre = f13
    rest_pairs = self_intersections(p.case.mesh.V, p.case.mesh.F)
    X, hist = evolve(f13_eps["X"], p.Sd, p.skel.radii, p.case.mesh.F, pre.factor, max_iter=50, progress=False)
    eps = np.array([h["eps"] for h in hist])
    assert len(hist) - 1 <= 50
    assert eps[-1] <= eps[0] / 10  # acceptance; measured 1.70 → 0.040 in 4 iterations (43×), stopped by max|f|
    assert max(h["self_intersections"] for h in hist) <= rest_pairs == 0  # measured 0 at every iteration
    # ε never rises by more than 1e-9 of its start (measured: strictly decreasing, largest step −0.022)
    assert np.diff(eps).max() <= 1e-9 * eps[0]
    assert all(h["t_iter_s"] > 0 for h in hist[1:])


def test_evolution_runs_to_the_cap_and_keeps_decreasing(f13, f13_eps):
    p, pre = f13
    X, hist = evolve(f13_eps["X"], p.Sd, p.skel.radii, p.case.mesh.F, pre.factor, max_iter=12, tol_max_f=0.0,
                     stall=0.0, record=False, progress=False)
    eps = np.array([h["eps"] for h in hist])
    assert len(hist) == 13 and "self_intersections" not in hist[0]
    assert np.diff(eps).max() <= 1e-9 * eps[0]
    assert eps[-1] < eps[0] / 100  # measured 1.70 → 0.006 after 12 iterations


def test_exact_candidates_agree_with_the_paper_candidates(f13, f13_eps):
    p, pre = f13
    a, _ = evolve(f13_eps["X"], p.Sd, p.skel.radii, p.case.mesh.F, pre.factor, max_iter=3, record=False, progress=False)
    b, _ = evolve(f13_eps["X"], p.Sd, p.skel.radii, p.case.mesh.F, pre.factor, max_iter=3, record=False,
                  candidates="exact", progress=False)
    assert np.abs(a - b).max() < 1e-3 * p.case.mesh.bbox_diagonal  # measured: same ε to 4 digits


def test_fig12_case_runs_and_variational_beats_ssd():
    p = prepared("ellipsoid_fig12")
    pre = precompute(p.case.mesh, p.skel)
    X = reconstruct(pre, p.Sd)
    Xssd = lbs(p.case.mesh.V, p.W_mesh, p.R, p.t)
    assert (p.case.mesh.n_faces, p.case.mesh.n_vertices) == (4900, 2452)
    # measured: SSD 4.06, variational 1.54 (2.6×; the coarser grid has 2.9% degenerate skeletal triangles)
    assert epsilon(X, p.Sd, p.skel.radii) < epsilon(Xssd, p.Sd, p.skel.radii) / 2


def test_numba_kernel_equals_the_numpy_reference(f13):
    p, pre = f13
    for Sd in (p.Sd, p.skel.centers, 1.3 * p.skel.centers):
        np.testing.assert_allclose(reconstruct(pre, Sd), reconstruct(pre, Sd, kernel="numpy"), atol=1e-12, rtol=0)


def test_a_cholesky_failure_is_a_clear_error():
    import scipy.sparse as sp

    from skelbench import SkelbenchError
    from skelbench.geometry.laplacian import factorize

    A = sp.diags([1.0, -1.0, 2.0]).tocsr()  # indefinite: no Cholesky factor exists
    with pytest.raises(SkelbenchError, match="sparse Cholesky failed"):
        factorize(A, backend="cholespy")
    with pytest.raises(SkelbenchError, match="NaN"):
        factorize(sp.diags([1.0, np.nan, 2.0]))


def test_vertices_without_a_pole_give_no_nan():
    """Vertices with R = 0 (no pole: s = x) keep the mesh normal; the method stays finite."""
    from skelbench import SkeletalMesh
    from skelbench.rigging.rig import two_bone_rig
    from skelbench.geometry.shapes import ellipsoid
    from skelbench.rigging.skinning import lbs, point_weights

    m = ellipsoid(40, 21)
    sk = extract_skeleton(m)
    dead = np.arange(0, m.n_vertices, 7)
    C, R, valid = sk.centers.copy(), sk.radii.copy(), sk.valid.copy()
    C[dead], R[dead], valid[dead] = m.V[dead], 0.0, False
    N = sk.normals.copy()
    N[dead] = m.vertex_normals[dead]
    sk2 = SkeletalMesh(C, R, sk.faces, N, valid)
    rig = two_bone_rig(m.V)
    R_, t_ = forward_kinematics(rig, Pose.from_spec(rig, {"bones": {"right": {"axis": [0, 1, 0], "angle_deg": 30}}}))
    X = reconstruct(precompute(m, sk2), lbs(C, point_weights(C, rig, "logistic"), R_, t_))
    assert np.isfinite(X).all()


def test_obtuse_triangles_with_negative_cotan_weights_keep_i_plus_l_spd():
    """The cotan Laplacian is the FEM stiffness matrix: PSD even with negative weights."""
    from skelbench.geometry.laplacian import cotan_laplacian
    from skelbench.geometry.shapes import ellipsoid

    m = ellipsoid(40, 21, (1.0, 0.5, 0.05))  # thin: many obtuse triangles
    L = cotan_laplacian(m.V, m.F).tocoo()
    off = L.row != L.col
    assert (L.data[off] > 0).any()  # positive off-diagonal entries = negative cotan weights
    sk = extract_skeleton(m)
    pre = precompute(m, sk)  # factorises I + L (a failure would raise)
    np.testing.assert_allclose(reconstruct(pre, sk.centers), m.V, atol=1e-10, rtol=0)


def test_the_parallel_kernels_give_the_same_bits_for_any_thread_count(f13):
    from skelbench.threads import cores, set_threads

    p, pre = f13
    out = []
    try:
        for n in (1, cores()):
            set_threads(n)
            out.append(reconstruct(pre, p.Sd))
    finally:
        set_threads(None)
    np.testing.assert_array_equal(out[0], out[1])
    np.testing.assert_allclose(out[0], reconstruct(pre, p.Sd, kernel="numpy"), atol=1e-12, rtol=0)


def test_paper_candidates_kernel_agrees_with_the_kd_tree_lists(f13):
    """Eq. (10) by the compiled traversal equals scipy's radius lists reduced in numpy (up to ties:
    the skeletal sheet's coincident poles give equal values; the kernel takes the smaller index)."""
    from skelbench.reconstruction.evolution import paper_argmin

    p, pre = f13
    X = reconstruct(pre, p.Sd)
    R = p.skel.radii
    a, b = paper_argmin(X, p.Sd, R, kernel="numpy"), paper_argmin(X, p.Sd, R)
    g = lambda k: np.linalg.norm(X - p.Sd[k], axis=1) - R[k]  # noqa: E731
    np.testing.assert_allclose(g(b), g(a), atol=1e-15, rtol=0)
    assert (np.linalg.norm(X[b] - X, axis=1) <= R).all()  # every choice is inside the query ball
    assert (a == b).mean() > 0.8  # measured 0.83 (ties), 0.99998 on the Armadillo
    with pytest.raises(Exception, match="unknown evolution kernel"):
        paper_argmin(X, p.Sd, R, kernel="fortran")


def test_vertex_rotations_are_exact_for_the_identity_and_a_rigid_motion(f13):
    from skelbench.reconstruction.variational import vertex_rotations

    p, _ = f13
    R, _ = forward_kinematics(p.case.rig, Pose.identity(p.case.rig))
    np.testing.assert_array_equal(vertex_rotations(p.W_skel, R), np.repeat(np.eye(3)[None], len(p.W_skel), 0))
    Q, tr = random_rigid(1)
    R, _ = forward_kinematics(p.case.rig, Pose.rigid(p.case.rig, Q, tr))
    np.testing.assert_allclose(vertex_rotations(p.W_skel, R), np.repeat(Q[None], len(p.W_skel), 0), atol=1e-14, rtol=0)


@pytest.mark.parametrize("kernel", ["numba", "numpy"])
def test_curve_frames_on_the_sheet_keep_the_invariants(f13, kernel):
    """With ``fill_rings=0`` every degenerate triangle of Fig. 13 (1.5%) takes a curve frame
    instead of its neighbours' map: identity → rest, rigid → rigid, as with the fill."""
    from skelbench.reconstruction.variational import vertex_rotations

    p, pre = f13
    cases = [(Pose.identity(p.case.rig), p.case.mesh.V)]
    for seed in range(2):
        Q, tr = random_rigid(seed)
        cases.append((Pose.rigid(p.case.rig, Q, tr), p.case.mesh.V @ Q.T + tr))
    for pose, want in cases:
        R, t = forward_kinematics(p.case.rig, pose)
        Sd = lbs(p.skel.centers, p.W_skel, R, t)
        X = reconstruct(pre, Sd, rotations=vertex_rotations(p.W_skel, R), fill_rings=0, kernel=kernel)
        np.testing.assert_allclose(X, want, atol=1e-8, rtol=0)  # measured ≤ 1.0e-11 (near-degenerate valid frames)


def test_curve_frames_on_the_sheet_change_fig13_little(f13, f13_eps):
    """Fig. 13's ε when every degenerate triangle takes a curve frame (fill_rings=0) instead of the
    neighbour fill: measured 1.70 either way (the default, fill_rings=2, is the fill bit for bit)."""
    from skelbench.reconstruction.variational import vertex_rotations

    p, pre = f13
    X = reconstruct(pre, p.Sd, rotations=vertex_rotations(p.W_skel, p.R), fill_rings=0)
    assert abs(epsilon(X, p.Sd, p.skel.radii) - f13_eps["var"]) < 0.05 * f13_eps["var"]


# ---------------------------------------------------------------------------- eq. (10) by branch and bound (issue 17)
def test_eq10_branch_and_bound_equals_the_full_radius_search(f13):
    """The bound only skips tree nodes that cannot hold the winner: the same p(i), ties included,
    as the traversal that evaluates every candidate and as scipy's lists — also with a partition
    of the vertices built for other positions (the rest mesh), as the homotopy reuses one."""
    from skelbench.reconstruction.evolution import Eq10Tree, paper_argmin

    p, pre = f13
    R = p.skel.radii
    rng = np.random.default_rng(2)
    for X in (reconstruct(pre, p.Sd), p.Sd + 0.5 * (reconstruct(pre, p.Sd) - p.Sd) + rng.normal(size=p.Sd.shape) * 0.01):
        ref = paper_argmin(X, p.Sd, R, kernel="radius")
        np.testing.assert_array_equal(paper_argmin(X, p.Sd, R), ref)
        np.testing.assert_array_equal(paper_argmin(X, p.Sd, R, tree=Eq10Tree.build(p.case.mesh.V)), ref)
        np.testing.assert_array_equal(paper_argmin(X, p.Sd, R, kernel="numpy"), ref)
        np.testing.assert_array_equal(paper_argmin(X, p.Sd, 0.3 * R), paper_argmin(X, p.Sd, 0.3 * R, kernel="radius"))


def test_homotopy_gives_the_result_of_the_full_radius_search(monkeypatch):
    """The homotopy with the fast search equals the first release's (every candidate evaluated,
    a fresh tree per step): bit for bit (measured 0.0 on the Fig. 13 case, the 86K Armadillo too)."""
    import importlib

    from helpers import prepared
    from skelbench.harness.job import Job
    from skelbench.reconstruction import evolution

    p = prepared("ellipsoid_fig12")
    h = Job.resolve(method="homotopy").build_method()
    st = h.precompute(p.setup)
    fast = h.deform(st, p.case.pose)
    calls = []

    def reference(X, Sd, r, tree=None):
        calls.append(1)
        return evolution.paper_argmin(X, Sd, r, kernel="radius")

    monkeypatch.setattr(importlib.import_module(type(h).__module__), "paper_argmin", reference)
    np.testing.assert_array_equal(h.deform(st, p.case.pose), fast)
    assert len(calls) == h.levels * h.steps  # the reference did run


def test_the_compiled_homotopy_step_is_the_numpy_one_bit_for_bit():
    """The homotopy's fused step (antigradient, fairing, update in one compiled pass) gives the
    numpy expression's result bit for bit, also where a vertex sits on its ball's centre (L = 0)."""
    from helpers import prepared
    from skelbench.harness.job import Job
    from skelbench.reconstruction.evolution import paper_argmin
    from methods.homotopy import explicit_step

    p = prepared("ellipsoid_fig12")
    h = Job.resolve(method="homotopy").build_method()
    st = h.precompute(p.setup)
    Sd = p.setup.deformed_skeleton(p.case.pose)
    r = 0.7 * st["transport"].R
    X = Sd + np.random.default_rng(3).normal(size=Sd.shape) * 0.05
    pp = paper_argmin(X, Sd, r, tree=st["tree"])
    X[:5] = Sd[pp[:5]]  # on the centre: u = 0
    args = (X, Sd, r, pp, st["umbrella"], h.tau, h.fairing)
    want = explicit_step(*args, kernel="numpy")
    assert np.isfinite(want).all()
    np.testing.assert_array_equal(explicit_step(*args), want)


def test_local_candidates_bound_the_search_and_keep_eps(f13, f13_eps):
    """``candidates="local"`` (not the paper's): the radius min(R_i, 3 ℓ_i) holds a few rings."""
    from scipy.spatial import cKDTree

    from skelbench.reconstruction.evolution import local_radius

    p, pre = f13
    X, R, F = f13_eps["X"], p.skel.radii, p.case.mesh.F
    rad = local_radius(X, F, R, 3.0)
    assert (rad <= R).all() and (rad > 0).all()
    tree = cKDTree(X)
    n_paper = tree.query_ball_point(X, R, return_length=True).mean()
    n_local = tree.query_ball_point(X, rad, return_length=True).mean()
    assert n_local < 0.5 * n_paper  # measured 71 against 235 candidates per vertex (c = 2: 31)
    a, ha = evolve(X, p.Sd, R, F, pre.factor, record=False, progress=False)
    b, hb = evolve(X, p.Sd, R, F, pre.factor, record=False, progress=False, candidates="local")
    # measured: both 1.697 → 0.039878 in 4 iterations (equal to 6 digits; c = 2: 0.040027)
    assert hb[-1]["eps"] <= 1.01 * ha[-1]["eps"] and len(hb) == len(ha)
    with pytest.raises(Exception, match="unknown evolution candidates"):
        evolve(X, p.Sd, R, F, pre.factor, candidates="nearest", progress=False)


def test_bad_rotations_are_refused_even_where_no_curve_frame_is_needed(f13):
    from skelbench import SkelbenchError

    p, pre = f13
    for kernel in ("numba", "numpy"):
        with pytest.raises(SkelbenchError, match="per-vertex rotations must be finite with shape"):
            reconstruct(pre, p.Sd, rotations=np.eye(3), kernel=kernel)
