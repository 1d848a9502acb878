"""Skeleton deformers (SSD, ARAP): invariants, agreement with libigl, and the claim of issue 8 —
the ARAP deformer keeps the skeletal mesh's areas better than the paper's SSD."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import requires_data
from skelbench.rigging import arap
from skelbench.errors import SkelbenchError
from skelbench.evaluation.metrics import area_distortion, metric_distortion
from skelbench.rigging.rig import Pose, axis_angle, forward_kinematics
from skelbench.rigging.skeleton_deformer import SkeletalARAP, SkeletalSSD, bone_handles


@pytest.fixture(scope="module")
def arap_setup(small_setup):
    return small_setup.with_deformer(SkeletalARAP())


def test_identity_pose_gives_the_rest_skeleton(arap_setup):
    S = arap_setup.deformed_skeleton(Pose.identity(arap_setup.rig))
    err = np.abs(S - arap_setup.skel.centers).max() / arap_setup.mesh.bbox_diagonal
    assert err < 1e-10, err


def test_rigid_motion_gives_that_rigid_motion(arap_setup):
    rng = np.random.default_rng(3)
    Q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    Q *= np.sign(np.linalg.det(Q))
    t = rng.normal(size=3)
    S = arap_setup.deformed_skeleton(Pose.rigid(arap_setup.rig, Q, t))
    np.testing.assert_allclose(S, arap_setup.skel.centers @ Q.T + t, atol=1e-9 * arap_setup.mesh.bbox_diagonal, rtol=0)


def test_handles_follow_their_bones_exactly(arap_setup):
    rig = arap_setup.rig
    pose = Pose.from_spec(rig, {"bones": {"right": {"axis": [0, 1, 0], "angle_deg": 40}}})
    S = arap_setup.deformed_skeleton(pose)
    R, t = forward_kinematics(rig, pose)
    idx, bone = bone_handles(arap_setup.skel.centers, rig)
    assert len(np.unique(bone)) == rig.n_bones
    want = np.einsum("cij,cj->ci", R[bone], arap_setup.skel.centers[idx]) + t[bone]
    np.testing.assert_allclose(S[idx], want, atol=1e-12, rtol=0)
    info = arap_setup.deformed_skeleton_info(pose)
    assert arap_setup.skeleton_deformer.name == "arap" and info["arap_handles"] == len(idx) and info["arap_iterations"] >= 1


def test_handles_leave_the_joint_free(small_setup):
    S, rig = small_setup.skel.centers, small_setup.rig
    idx, _ = bone_handles(S, rig, joint_gap=0.2)
    joint = rig.tails[0]
    lengths = np.linalg.norm(rig.tails - rig.heads, axis=1)
    # nothing within 0.2 of a bone length of the shared joint (measured along the bone) is held
    along = np.abs((S[idx] - joint) @ ((rig.tails[0] - rig.heads[0]) / lengths[0]))
    assert along.min() >= 0.2 * lengths.min() - 1e-12


def test_the_result_is_cached_per_pose_and_read_only(arap_setup):
    pose = Pose.from_spec(arap_setup.rig, {"bones": {"right": {"axis": [0, 1, 0], "angle_deg": 25}}})
    a = arap_setup.deformed_skeleton(pose)
    b = arap_setup.deformed_skeleton(Pose(np.array(pose.rotations), pose.translation))
    assert a is b and not a.flags.writeable


def test_every_bone_holds_a_vertex_even_with_a_tiny_capsule(small_setup):
    idx, bone = bone_handles(small_setup.skel.centers, small_setup.rig, capsule=1e-9)
    assert set(bone) == set(range(small_setup.rig.n_bones)) and len(idx) == len(np.unique(idx))
    S = small_setup.with_deformer(SkeletalARAP(capsule=1e-9)).deformed_skeleton(Pose.identity(small_setup.rig))
    np.testing.assert_allclose(S, small_setup.skel.centers, atol=1e-10, rtol=0)


def test_arap_without_handles_is_a_clear_error(small_setup):
    with pytest.raises(SkelbenchError, match="at least one constrained vertex"):
        arap.precompute(small_setup.skel.centers, small_setup.mesh.F, [])


def test_bad_parameters_are_refused():
    with pytest.raises(SkelbenchError, match="capsule > 0"):
        SkeletalARAP(capsule=0)
    with pytest.raises(SkelbenchError, match="ARAP weights"):
        arap.edge_weights(np.eye(3), np.array([[0, 1, 2]]), kind="mean-value")


# ---------------------------------------------------------------------------- the solver against libigl
def icosphere(levels: int = 2):
    """An icosahedron subdivided and projected to the sphere: every angle acute."""
    import igl

    p = (1 + 5 ** 0.5) / 2
    V = np.array([[-1, p, 0], [1, p, 0], [-1, -p, 0], [1, -p, 0], [0, -1, p], [0, 1, p], [0, -1, -p], [0, 1, -p],
                  [p, 0, -1], [p, 0, 1], [-p, 0, -1], [-p, 0, 1]], float)
    F = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
                  [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
                  [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    V, F = igl.upsample(V, F, levels)
    return V / np.linalg.norm(V, axis=1, keepdims=True), F


@pytest.fixture(scope="module")
def clean_problem():
    from skelbench.geometry.mesh import Mesh

    m = Mesh(*icosphere())
    z = m.V[:, 2]
    b = np.flatnonzero((z > 0.7 * z.max()) | (z < 0.7 * z.min()))
    bc = m.V[b].copy()
    top = bc[:, 2] > 0
    bc[top] = bc[top] @ axis_angle([1, 0, 0], 40).T + [0.2, 0, 0]
    X0 = m.V.copy()
    X0[b] = bc
    return m, b, bc, X0


def test_weights_equal_libigl_cotangents_on_an_acute_mesh(clean_problem):
    import igl

    m = clean_problem[0]
    u, v = m.V[m.F[:, [1, 2, 0]]] - m.V[m.F], m.V[m.F[:, [2, 0, 1]]] - m.V[m.F]
    assert (np.einsum("mcd,mcd->mc", u, v) > 0).all()  # every angle acute: no clamping happens
    E, w = arap.edge_weights(m.V, m.F, floor=0.0)
    C = igl.cotmatrix(m.V, m.F)
    np.testing.assert_allclose(w, np.asarray(C[E[:, 0], E[:, 1]]).ravel(), rtol=1e-12, atol=1e-14)


def test_reaches_libigl_arap_energy(clean_problem):
    import igl

    m, b, bc, X0 = clean_problem
    d = igl.ARAPData()
    d.energy = igl.ARAP_ENERGY_TYPE_SPOKES
    d.max_iter = 50
    igl.arap_precomputation(m.V, m.F, 3, b.astype(np.int32), d)
    U_igl = igl.arap_solve(bc, d, X0.copy())
    a = arap.precompute(m.V, m.F, b, floor=0.0, mu=0.0)
    U, info = arap.solve(a, bc, X0, iterations=50, tol=0.0)
    e_igl = arap.energy(a, U_igl, arap.local_step(a, U_igl))
    # measured: both 0.729668 from 12.786 (a 17.5x drop); positions 8e-8 x diag apart
    assert info["energy"] <= e_igl * (1 + 1e-9)
    assert info["energy"] < info["energy_initial"] / 15
    diag = np.linalg.norm(m.V.max(0) - m.V.min(0))
    assert np.abs(U - U_igl).max() / diag < 1e-6


def test_energy_never_increases(clean_problem):
    m, b, bc, X0 = clean_problem
    a = arap.precompute(m.V, m.F, b)
    X, R = X0.copy(), arap.local_step(a, X0)
    e = [arap.energy(a, X, R)]
    for _ in range(8):
        X = arap.global_step(a, R, bc)
        e.append(arap.energy(a, X, R))   # the global step minimises over X for fixed R
        R = arap.local_step(a, X)
        e.append(arap.energy(a, X, R))   # the local step over R for fixed X (up to the prior)
    assert all(e1 <= e0 * (1 + 1e-3) + 1e-12 for e0, e1 in zip(e, e[1:])), e


def test_libigl_arap_fails_on_a_skeletal_mesh_where_ours_does_not(fig13_skel):
    """Why skelbench has its own ARAP: coincident poles give zero-area triangles, libigl returns NaN."""
    import igl

    from skelbench.geometry.shapes import ellipsoid_fig13

    S, F = fig13_skel.centers, ellipsoid_fig13().F
    A = igl.doublearea(S, F)
    assert (A < 1e-9 * A.mean()).sum() > 100  # measured 292 (94 exactly zero)
    b = np.flatnonzero(np.abs(S[:, 0]) > 0.5)
    d = igl.ARAPData()
    igl.arap_precomputation(S, F, 3, b.astype(np.int32), d)
    assert not np.isfinite(igl.arap_solve(S[b], d, S.copy())).all()
    X, _ = arap.solve(arap.precompute(S, F, b), S[b], S)
    np.testing.assert_allclose(X, S, atol=1e-10, rtol=0)


# ---------------------------------------------------------------------------- the claim
def distortions(setup, pose):
    S0, F = setup.skel.centers, setup.mesh.F
    out = {}
    for name, d in (("ssd", SkeletalSSD()), ("arap", SkeletalARAP())):
        Sd = setup.with_deformer(d).deformed_skeleton(pose)
        out[name] = (area_distortion(S0, Sd, F), metric_distortion(S0, Sd, F))
    return out


def test_arap_keeps_skeletal_areas_better_than_ssd_on_fig13():
    from helpers import prepared

    p = prepared("ellipsoid_fig13")
    d = distortions(p.setup, p.case.pose)
    # measured: SSD area 0.01031, metric 0.02057; ARAP area 0.00260, metric 0.00568
    assert d["ssd"][0] > 0.009 and d["ssd"][1] > 0.018
    assert d["arap"][0] < 0.0035 and d["arap"][1] < 0.0075
    assert d["arap"][0] < 0.4 * d["ssd"][0] and d["arap"][1] < 0.4 * d["ssd"][1]


@requires_data
@pytest.mark.parametrize("pose,ssd_min,arap_max", [("armadillo_arms_up", 0.070, 0.030), ("armadillo_kick", 0.033, 0.019)])
def test_arap_keeps_skeletal_areas_better_than_ssd_on_the_armadillo(armadillo_setup, pose, ssd_min, arap_max):
    from helpers import ROOT
    from skelbench.rigging.rig import load_pose

    d = distortions(armadillo_setup, load_pose(ROOT / "conf" / "pose" / f"{pose}.yaml", armadillo_setup.rig))
    # measured (43,243 vertices, heat weights): arms up SSD 0.0780 / ARAP 0.0229 (metric 0.313 / 0.067);
    # kick SSD 0.0370 / ARAP 0.0144 (metric 0.135 / 0.040)
    assert d["ssd"][0] > ssd_min and d["arap"][0] < arap_max
    assert d["arap"][0] < 0.5 * d["ssd"][0] and d["arap"][1] < 0.5 * d["ssd"][1]


@pytest.fixture(scope="module")
def armadillo_setup():
    import skelbench

    return skelbench.build_setup(shape="armadillo", rig="armadillo")


# ---------------------------------------------------------------------------- the compiled local step (issue 17)
def polar_cases():
    """3×3 matrices the local step meets: well conditioned, det < 0, nearly rank 2, rank 2 with
    det 0, close singular values, the identity, and warm starts far from the answer."""
    rng = np.random.default_rng(7)
    out = []
    for k in range(400):
        U = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        V = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        kind = k % 5
        s = np.sort(rng.exponential(1.0, 3))[::-1]
        if kind == 1:
            s[2] *= 1e-3
        elif kind == 2:
            s[2] = 0.0
        elif kind == 3:
            s[1] = s[0] * (1 - 1e-4)
        elif kind == 4:
            s[1:] *= 1e-2  # a vertex with almost collinear spokes
        out.append(U @ np.diag(s) @ V.T * 10.0 ** rng.uniform(-6, 3))
    return np.array(out)


def test_compiled_polar_equals_the_svd_polar_factor():
    C = polar_cases()
    rng = np.random.default_rng(8)
    Q0 = np.linalg.qr(rng.normal(size=(len(C), 3, 3)))[0]
    Q0 *= np.sign(np.linalg.det(Q0))[:, None, None]
    ref = arap.rotations(C, kernel="numpy")
    for start in (None, Q0):  # from the identity and from random rotations
        R = arap.rotations(C, start)
        np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12, rtol=0)
        np.testing.assert_allclose(np.einsum("nij,nkj->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
        # the objective tr(Rᵀ C) is the maximum the SVD attains (to rounding of |C|)
        gain = np.einsum("nij,nij->n", R, C) - np.einsum("nij,nij->n", ref, C)
        assert (gain >= -1e-12 * np.abs(C).reshape(len(C), -1).max(1)).all()
        # and the rotation itself where it is unique (σ2 ± σ3 away from 0: all 400 here); measured
        # 8.8e-13 from either start, bound with margin 100x
        s = np.linalg.svd(C, compute_uv=False)
        unique = (s[:, 1] + s[:, 2] * np.sign(np.linalg.det(C))) > 1e-6 * s[:, 0]
        assert unique.sum() == len(C)
        assert np.abs(R - ref)[unique].max() < 1e-10


def test_the_vectorised_polar_is_bit_for_bit_the_scalar_one():
    """polar_kernel finds LANES rotations at once (selects for branches, SIMD); each must be the
    scalar polar_rotation's, exactly — on the hard cases (reflections, rank one and two, close
    singular values, 1e-6..1e3 scales), from far and near starts, with a count that leaves a
    partial last block of lanes, and with the restart taken."""
    from skelbench.geometry.rotations import matrix_quaternions

    C = polar_cases()[:397]
    rng = np.random.default_rng(3)
    far = rng.normal(size=(len(C), 4))
    near = matrix_quaternions(arap.rotations(C, kernel="numpy")) + 1e-4 * rng.normal(size=(len(C), 4))
    restarted = 0
    for q0 in (far, near):
        q_vec, R_vec = q0.copy(), np.empty_like(C)
        arap.polar_kernel(C, q_vec, R_vec)
        q_ref, R_ref = q0.copy(), np.empty_like(C)
        for i in range(len(C)):
            arap.polar_rotation(C[i], q_ref[i], R_ref[i])
            restarted += not arap._newton(C[i], q0[i].copy(), np.empty((3, 3)), arap.POLAR_RESTART)
        np.testing.assert_array_equal(R_vec, R_ref)
        np.testing.assert_array_equal(q_vec, q_ref)
    assert restarted > 0  # the fallback path (one lane restarted from the singular pairs) is exercised


def test_identity_covariance_gives_the_identity_in_no_step():
    R = arap.rotations(np.broadcast_to(np.diag([3.0, 2.0, 1.0]), (4, 3, 3)).copy())
    np.testing.assert_array_equal(R, np.broadcast_to(np.eye(3), R.shape))


@pytest.fixture(scope="module")
def posed(small_setup):
    rig = small_setup.rig
    pose = Pose.from_spec(rig, {"bones": {"right": {"axis": [0, 1, 0], "angle_deg": 50}}})
    return small_setup, pose, forward_kinematics(rig, pose)


def test_compiled_arap_equals_the_numpy_reference(posed):
    setup, pose, (R, t) = posed
    out = {}
    for k in ("numba", "numpy"):
        d = SkeletalARAP(kernel=k, iterations=20, tol=0.0)
        out[k] = d.deform(d.precompute(setup), R, t)
    diag = setup.mesh.bbox_diagonal
    # measured 4.3e-14 × diag after 20 iterations (2.3e-14 on the 86K Armadillo after 10); margin 1000x
    assert np.abs(out["numba"][0] - out["numpy"][0]).max() < 1e-10 * diag
    assert out["numba"][1]["arap_iterations"] == out["numpy"][1]["arap_iterations"] == 20


def test_compiled_solve_equals_the_reference_and_reports_the_energy(clean_problem):
    m, b, bc, X0 = clean_problem
    a = arap.precompute(m.V, m.F, b, floor=0.0, mu=0.0)
    U1, i1 = arap.solve(a, bc, X0, iterations=30, tol=0.0)
    U2, i2 = arap.solve(a, bc, X0, iterations=30, tol=0.0, kernel="numpy")
    np.testing.assert_allclose(U1, U2, atol=1e-12, rtol=0)
    assert i1["energy"] == pytest.approx(i2["energy"], rel=1e-10)
    assert i1["energy_initial"] == pytest.approx(i2["energy_initial"], rel=1e-12)
    with pytest.raises(SkelbenchError, match="unknown ARAP kernel"):
        arap.solve(a, bc, X0, kernel="cuda")


def test_the_tolerance_stops_the_iterations_and_is_reported(posed):
    setup, pose, (R, t) = posed
    d = SkeletalARAP(iterations=200, tol=1e-4)
    X, info = d.deform(d.precompute(setup), R, t)
    # measured: stops after 15 iterations with the last move 9.3e-5 of the diagonal (tol 1e-6, the
    # default: after 94; the default cap of 10 stops it first)
    assert info["arap_converged"] and info["arap_iterations"] < 200 and info["arap_move"] < 1e-4
    cap = SkeletalARAP(iterations=3, tol=0.0)
    X3, info3 = cap.deform(cap.precompute(setup), R, t)
    assert not info3["arap_converged"] and info3["arap_iterations"] == 3 and info3["arap_move"] > 0


def test_a_pose_does_not_depend_on_the_pose_before(posed):
    setup, pose, (R, t) = posed
    d = SkeletalARAP()
    st = d.precompute(setup)
    first = d.deform(st, R, t)[0]
    R2, t2 = forward_kinematics(setup.rig, Pose.from_spec(setup.rig, {"bones": {"right": {"axis": [1, 0, 0], "angle_deg": -70}}}))
    d.deform(st, R2, t2)
    np.testing.assert_array_equal(d.deform(st, R, t)[0], first)


def test_compiled_prior_equals_the_svd_prior(posed):
    setup, pose, (R, t) = posed
    st = SkeletalARAP().precompute(setup)
    Q, q = SkeletalARAP().prior(st, R)
    Qn, _ = SkeletalARAP(kernel="numpy").prior(st, R)
    np.testing.assert_allclose(Q, Qn, atol=1e-12, rtol=0)


def test_bad_arap_kernel_and_tol_are_refused():
    with pytest.raises(SkelbenchError, match="unknown ARAP kernel"):
        SkeletalARAP(kernel="cuda")
    with pytest.raises(SkelbenchError, match="tol >= 0"):
        SkeletalARAP(tol=-1.0)


def test_compiled_pose_start_equals_ssd_and_the_svd_prior(posed):
    from skelbench.geometry.rotations import matrix_quaternions, quaternion_matrices
    from skelbench.rigging.skeleton_deformer import pose_start_kernel
    from skelbench.rigging.skinning import lbs

    setup, pose, (R, t) = posed
    st = SkeletalARAP().precompute(setup)
    p = st["problem"].perm
    n = len(p)
    qb = matrix_quaternions(R)
    X0, prior, q = np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 4))
    pose_start_kernel(st["V0_int"], st["W_int"], np.ascontiguousarray(R), np.ascontiguousarray(t), qb,
                      np.where(qb @ qb.T < 0, -1.0, 1.0), st["dominant_int"], st["handle_bone_int"], X0, prior, q)
    # (Σ W R) p + Σ W t, not Σ W (R p + t): equal to rounding (the rest coordinates are O(1));
    # a handle's vertices exactly at their bone's motion
    want = lbs(setup.skel.centers, setup.W_skel, R, t)
    b, bone = st["problem"].b, st["bone"]
    want[b] = np.einsum("cij,cj->ci", R[bone], setup.skel.centers[b]) + t[bone]
    assert 0 < len(b) < n
    np.testing.assert_allclose(X0, want[p], atol=1e-13 * setup.mesh.bbox_diagonal, rtol=0)
    np.testing.assert_array_equal(prior, q)  # the prior is also the rotations' warm start
    np.testing.assert_allclose(np.linalg.norm(prior, axis=1), 1.0, atol=1e-14)
    Qn, _ = SkeletalARAP(kernel="numpy").prior(st, R)
    np.testing.assert_allclose(quaternion_matrices(prior), Qn[p], atol=1e-12, rtol=0)
