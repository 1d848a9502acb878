"""As-rigid-as-possible deformation (Sorkine & Alexa, SGP 2007) that survives degenerate triangles.

The energy (spokes, one rotation ``R_i`` per vertex)::

    E(p', R) = Σ_i Σ_{j∈N(i)} w_ij ‖(p'_i − p'_j) − R_i (p_i − p_j)‖²            (S&A eq. 3)

is minimised by alternating the local step (``R_i`` = the rotation closest to the weighted edge
covariance, batched SVD) and the global step (``L p' = b``, one Cholesky factor of the free block
of ``L`` reused for every iteration and every pose; the constrained vertices are eliminated).

Why not ``igl.arap_solve``: a skeletal mesh has coincident poles and zero-area triangles (292 of
the 19,600 on the Fig. 13 ellipsoid), whose cotangents are ±inf, and libigl's ARAP returns NaN on
it (measured).  Here the corner cotangents are clamped to ``[0, cot 1°]`` (angles below 1° count
as 1°, obtuse angles as 90°) and every edge gets a floor of ``1e-3 × median`` — a positive graph
Laplacian whose free block is SPD whenever each component holds a constraint.  On a clean mesh
with acute angles the weights are libigl's cotangents (tests compare the two solvers).

A small rotation prior makes the local step well posed where the covariance is rank deficient
(a vertex whose spokes are collinear or zero):  ``C_i += μ σ_i Q_i`` with ``Q_i`` the vertex's
prior rotation (the blend of its bones' rotations, see :mod:`skelbench.rigging.skeleton_deformer`),
``σ_i = Σ_j w_ij ‖e_ij‖²`` and ``μ`` = 1e-3 by default.  With it the identity pose returns the
rest mesh and a rigid motion of every handle returns that motion exactly (tests).

Two implementations of the iterations (``kernel``), tested to agree: ``"numpy"`` (the
reference: sparse scatters and a batched SVD for the rotations) and ``"numba"`` (the default:
per-vertex compiled passes over the one-ring in CSR order, on the vertices renumbered in a
spatial order — the covariance and its rotation, the right-hand side from the rotations, the
energy — with the rotation of each vertex found by :func:`polar_rotation`, Newton's method on
SO(3) warm-started from the vertex's rotation of the previous iteration, or of the prior in the
first, eight vertices at a time in SIMD registers (:func:`polar_lanes`, bit for bit the same)).
A solve stops after ``iterations`` or when no vertex moved more than ``tol`` × the bounding-box
diagonal in the last one; the info says which.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numba import njit, prange

from skelbench.errors import SkelbenchError
from skelbench.geometry.laplacian import Factor, factorize
from skelbench.geometry.rotations import closest_rotations, matrix_quaternions, quaternion_matrix_entries
from skelbench.geometry.trees import build_tree

#: cot 1°: the largest corner cotangent kept (smaller angles are treated as 1°)
COT_MAX = 1.0 / np.tan(np.radians(1.0))


def edge_weights(V: np.ndarray, F: np.ndarray, *, kind: str = "cotan", floor: float = 1e-3):
    """Undirected edges and their ARAP weights.

    Parameters
    ----------
    V : (n, 3) rest positions; F : (m, 3) triangles; kind : ``cotan`` (clamped, see the module
    docstring) or ``uniform``; floor : every weight is raised by ``floor × median`` weight.

    Returns
    -------
    (E, w) : E (k, 2) int64 with ``E[:, 0] < E[:, 1]``; w (k,) float64 > 0.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    # corner c of face f is opposite the edge (F[f, c+1], F[f, c+2])
    a, b = F[:, [1, 2, 0]], F[:, [2, 0, 1]]
    E = np.sort(np.stack([a.ravel(), b.ravel()], axis=1), axis=1)
    if kind == "uniform":
        c = np.ones(len(E))
    elif kind == "cotan":
        u = V[a] - V[F]            # (m, 3 corners, 3): corner → next vertex
        v = V[b] - V[F]
        dot = np.einsum("mcd,mcd->mc", u, v)
        cross = np.linalg.norm(np.cross(u, v), axis=2)
        with np.errstate(divide="ignore", invalid="ignore"):
            cot = np.where(cross > 0, dot / np.where(cross > 0, cross, 1.0), np.where(dot > 0, COT_MAX, 0.0))
        c = 0.5 * np.clip(cot, 0.0, COT_MAX).ravel()
    else:
        raise SkelbenchError(f"unknown ARAP weights {kind!r}; use cotan or uniform")
    E, inv = np.unique(E, axis=0, return_inverse=True)
    w = np.bincount(inv.ravel(), weights=c, minlength=len(E))
    med = np.median(w[w > 0]) if (w > 0).any() else 1.0
    return E, w + floor * med


@dataclass(frozen=True, eq=False)
class ARAP:
    """A prefactored ARAP problem on a fixed mesh with a fixed set of constrained vertices.

    Attributes
    ----------
    V0 : (n, 3) rest positions; b : (c,) constrained vertex indices; free : (n−c,) the others;
    I, J : (2k,) directed edges; w : (2k,) their weights; E0 : (2k, 3) rest edge vectors
    ``V0[I] − V0[J]``; scatter : (n, 2k) sparse, sums an edge quantity into its vertex ``I``;
    L_fc : the free×constrained block of ``L``; factor : Cholesky of the free block ``L_ff``;
    sigma : (n,) ``Σ_j w_ij ‖e_ij‖²`` (scale of the rotation prior).
    indptr (n+1,), nbr (2k,), wc (2k,): the directed edges grouped by their first vertex (CSR, by
    (i, j); vertex i's one-ring is ``nbr[indptr[i]:indptr[i+1]]``) and their weights, for the
    compiled passes, which number the vertices in the spatial order perm (n,) (internal vertex k
    is vertex perm[k]) and read the rest positions as P (n, 3) = ``V0[perm]``; free_int: the
    internal number of each free vertex, in the factor's row order, which is the internal order
    (ascending: ``free = perm[free_int]``); active (int32): the internal vertices whose rotation
    the global step reads (the free ones and those with a free neighbour; a handle vertex inside
    its handle is skipped); musig_int (n,): μ σ_i in the internal numbering; diag: the rest
    bounding-box diagonal (the scale of ``tol``).
    """

    V0: np.ndarray
    b: np.ndarray
    free: np.ndarray
    I: np.ndarray
    J: np.ndarray
    w: np.ndarray
    E0: np.ndarray
    scatter: sp.csr_matrix
    L_fc: sp.csr_matrix
    factor: Factor
    sigma: np.ndarray
    mu: float
    indptr: np.ndarray
    nbr: np.ndarray
    wc: np.ndarray
    P: np.ndarray
    perm: np.ndarray
    free_int: np.ndarray
    active: np.ndarray
    musig_int: np.ndarray
    diag: float


def precompute(V0, F, b, *, weights: str = "cotan", floor: float = 1e-3, mu: float = 1e-3, backend: str = "auto") -> ARAP:
    """Weights, the Laplacian's blocks and the Cholesky factor of ``L_ff`` (once per mesh and handles).

    ``b`` : indices of the constrained vertices (at least one per connected component);
    ``weights``, ``floor`` : see :func:`edge_weights`; ``mu`` : the rotation prior's strength.
    """
    V0 = np.ascontiguousarray(V0, dtype=np.float64)
    n = len(V0)
    b = np.unique(np.asarray(b, dtype=np.int64))
    if len(b) == 0:
        raise SkelbenchError("ARAP needs at least one constrained vertex; the handles selected none "
                             "(widen the capsule around the bones)")
    if b[0] < 0 or b[-1] >= n:
        raise SkelbenchError(f"ARAP constrained indices out of range [0, {n})")
    E, w = edge_weights(V0, F, kind=weights, floor=floor)
    I = np.concatenate([E[:, 0], E[:, 1]])
    J = np.concatenate([E[:, 1], E[:, 0]])
    ww = np.concatenate([w, w])
    L = sp.csr_matrix((-ww, (I, J)), shape=(n, n))
    L = (L + sp.diags(np.bincount(I, weights=ww, minlength=n))).tocsr()
    # the compiled passes run on the vertices renumbered in a spatial order (the leaves of a tree
    # over V0), so that a one-ring's neighbours sit close in memory: a mesh's own order can be far
    # from it (the 346K Loop subdivision lists the new edge points after the old vertices; mean
    # |i − j| over its edges 67K), and the gathers then miss the caches (measured 2x at 346K)
    perm = build_tree(V0, 16)[0]
    inv = np.empty(n, np.int64)
    inv[perm] = np.arange(n)
    is_free = np.ones(n, dtype=bool)
    is_free[b] = False
    # the free vertices in that order too, so that the factor's rows follow it and the passes over
    # the free rows (right-hand side, update) stream through memory: in the mesh's order they
    # jumped across it (mean jump 34K internal rows at 346K) and cost 2.5x as much
    free_int = np.flatnonzero(is_free[perm])
    free = perm[free_int]
    if len(free) == 0:
        raise SkelbenchError("ARAP: every vertex is constrained; nothing to solve (narrow the capsule)")
    L_free = L[free]
    try:
        factor = factorize(L_free[:, free], backend=backend)
    except SkelbenchError as e:
        raise SkelbenchError(f"ARAP: {e} — a part of the mesh holds no constrained vertex "
                             "(add a handle there or widen the capsule)") from None
    E0 = V0[I] - V0[J]
    scatter = sp.csr_matrix((np.ones(len(I)), (I, np.arange(len(I)))), shape=(n, len(I)))
    sigma = scatter @ (ww * np.einsum("md,md->m", E0, E0))
    Ii, Ji = inv[I], inv[J]
    o = np.lexsort((Ji, Ii))  # CSR order: by (i, j), internal numbering
    # 32-bit indices where they fit (always, short of 2³¹ directed edges): the compiled passes read
    # them every iteration, and half the bytes is less memory traffic beside the solve's
    ix = np.int32 if len(I) < 2**31 - 1 else np.int64
    counts = np.bincount(Ii, minlength=n)
    indptr = np.r_[0, np.cumsum(counts)].astype(ix)
    Jo = Ji[o]
    # the rotations the global step reads: of the free vertices and of their neighbours
    free_mask = is_free[perm]
    needed = free_mask | (np.bincount(np.repeat(np.arange(n), counts), weights=free_mask[Jo], minlength=n) > 0)
    return ARAP(V0, b, free, I, J, ww, E0, scatter, L_free[:, b].tocsr(), factor, sigma, float(mu),
                indptr, np.ascontiguousarray(Jo, dtype=ix), np.ascontiguousarray(ww[o]), np.ascontiguousarray(V0[perm]),
                perm, np.ascontiguousarray(free_int, dtype=ix), np.flatnonzero(needed).astype(ix),
                np.ascontiguousarray((float(mu) * sigma)[perm]), float(np.linalg.norm(V0.max(0) - V0.min(0))) or 1.0)


def local_step(a: ARAP, X: np.ndarray, Q: np.ndarray | None = None) -> np.ndarray:
    """Per-vertex rotations (n, 3, 3) for the current positions X (n, 3); ``Q`` (n, 3, 3) the prior."""
    E1 = X[a.I] - X[a.J]
    C = (a.scatter @ (a.w[:, None] * np.einsum("mi,mj->mij", E1, a.E0).reshape(-1, 9))).reshape(-1, 3, 3)
    prior = np.broadcast_to(np.eye(3), C.shape) if Q is None else Q
    C = C + (a.mu * a.sigma)[:, None, None] * prior
    return closest_rotations(C)


def global_step(a: ARAP, R: np.ndarray, bc: np.ndarray) -> np.ndarray:
    """Positions (n, 3) minimising the energy for rotations R (n, 3, 3), constrained ``X[b] = bc``."""
    Rm = 0.5 * (R[a.I] + R[a.J])
    rhs = a.scatter @ (a.w[:, None] * np.einsum("mij,mj->mi", Rm, a.E0))
    X = np.empty_like(a.V0)
    X[a.b] = bc
    X[a.free] = a.factor.solve(rhs[a.free] - a.L_fc @ bc)
    return X


def energy(a: ARAP, X: np.ndarray, R: np.ndarray) -> float:
    """The ARAP energy (S&A eq. 3) of positions X with rotations R."""
    r = (X[a.I] - X[a.J]) - np.einsum("mij,mj->mi", R[a.I], a.E0)
    return float(np.sum(a.w * np.einsum("md,md->m", r, r)))


KERNELS = ("numba", "numpy")


def solve(a: ARAP, bc: np.ndarray, X0: np.ndarray, *, Q: np.ndarray | None = None, iterations: int = 10,
          tol: float = 1e-6, kernel: str = "numba", Q_quat: np.ndarray | None = None,
          energies: bool = True) -> tuple[np.ndarray, dict]:
    """Alternate local and global steps from the initial guess X0 (n, 3).

    Stops after ``iterations`` or when the largest vertex move of an iteration falls below
    ``tol`` × the rest bounding-box diagonal (``tol = 0``: always the cap).  ``kernel``:
    ``"numba"`` (compiled passes; the rotations warm-started from the last iteration's, the first
    from ``Q_quat`` (n, 4) when given, the quaternions of Q) or ``"numpy"`` (the reference).

    Returns ``(X, info)`` with ``info`` = ``iterations`` run, ``converged`` (stopped by ``tol``),
    ``move`` (the last iteration's largest move over the diagonal) and, with ``energies``, the
    energy before/after (``energy_initial``, ``energy``).
    """
    if kernel not in KERNELS:
        raise SkelbenchError(f"unknown ARAP kernel {kernel!r}; use 'numba' or 'numpy'")
    bc = np.asarray(bc, dtype=np.float64).reshape(len(a.b), 3)
    X = np.array(X0, dtype=np.float64)
    if X.shape != a.V0.shape or not np.isfinite(X).all():
        raise SkelbenchError(f"ARAP initial guess must be finite with shape {a.V0.shape}, got {X.shape}")
    X[a.b] = bc
    scale = float(np.linalg.norm(a.V0.max(0) - a.V0.min(0))) or 1.0
    it, move, converged = 0, np.inf, False
    if kernel == "numpy":
        R = local_step(a, X, Q)
        e0 = energy(a, X, R) if energies else np.nan
        for it in range(1, iterations + 1):
            Xn = global_step(a, R, bc)
            move = float(np.abs(Xn - X).max())
            X = Xn
            R = local_step(a, X, Q)
            if move < tol * scale:
                converged = True
                break
        e1 = energy(a, X, R) if energies else np.nan
    else:
        n, p = len(X), a.perm
        # the prior as unit quaternions (the compiled local step rebuilds Q_i from them: a third
        # of the bytes to read per iteration), and the warm start of the rotations
        if Q is None:
            prior = np.zeros((n, 4))
            prior[:, 0] = 1.0
        else:
            prior = matrix_quaternions(np.ascontiguousarray(np.asarray(Q, dtype=np.float64)[p]))
        q = prior.copy() if Q_quat is None else np.ascontiguousarray(np.asarray(Q_quat, dtype=np.float64)[p])
        Xi, info = solve_internal(a, bc, np.ascontiguousarray(X[p]), prior, q, iterations=iterations, tol=tol,
                                  energies=energies)
        X[p] = Xi
        it, converged, move = info["iterations"], info["converged"], info["move"] * scale
        e0, e1 = info.get("energy_initial", np.nan), info.get("energy", np.nan)
    if not np.isfinite(X).all():
        raise SkelbenchError("ARAP produced NaN/Inf positions (a degenerate mesh the weights did not tame)")
    info = {"iterations": it, "converged": converged, "move": float(move / scale)}
    if energies:
        info.update(energy_initial=float(e0), energy=float(e1))
    return X, info


def solve_internal(a: ARAP, bc: np.ndarray, X: np.ndarray, prior: np.ndarray, q: np.ndarray, *, iterations: int = 10,
                   tol: float = 1e-6, energies: bool = False, scratch: dict | None = None) -> tuple[np.ndarray, dict]:
    """The compiled iterations of :func:`solve` on arrays in the internal numbering (``a.perm``):
    X (n, 3) the start with the constrained vertices already at ``bc`` (overwritten with the
    result), prior (n, 4) the unit quaternions of the prior rotations, q (n, 4) the warm start of
    the rotations (updated).  For callers that keep their per-vertex data in that numbering (the
    skeleton deformer): no gather or scatter per pose.  Without ``energies`` the local step after
    the last global step is skipped (its rotations would feed only another global step), q is then
    left at the last local step's, and only the rotations the global step reads are computed
    (``a.active``).  ``scratch``: a dict in which the rotations (n, 3, 3) and the right-hand side
    are kept from call to call (a caller posing the same problem again: 15 MB at 346K whose fresh
    pages would be faulted in and zeroed every pose); every value read from them is written first
    in the same call.  Returns ``(X, info)`` as :func:`solve`."""
    scratch = {} if scratch is None else scratch
    if "R" not in scratch:
        scratch["R"] = np.empty((len(X), 3, 3))
        scratch["rhs"] = np.empty((len(a.free), 3))
    R, rhs = scratch["R"], scratch["rhs"]
    active = np.arange(len(X), dtype=a.active.dtype) if energies else a.active
    rhs_c = a.L_fc @ bc  # the constrained columns' share of the right-hand side, once per pose

    def local():
        local_step_kernel(X, a.P, a.indptr, a.nbr, a.wc, a.musig_int, prior, q, R, active)

    local()
    e0 = energy_numba(a, X, R) if energies else np.nan
    it, move, converged = 0, np.inf, False
    for it in range(1, iterations + 1):
        rhs_kernel(R, a.P, a.indptr, a.nbr, a.wc, a.free_int, rhs_c, rhs)
        Xf = a.factor.solve(rhs)
        move = update_kernel(X, Xf, a.free_int)
        converged = move < tol * a.diag
        if (converged or it == iterations) and not energies:
            break  # the last local step's rotations would feed only a next global step (or the energy)
        local()
        if converged:
            break
    info = {"iterations": it, "converged": converged, "move": float(move / a.diag)}
    if energies:
        info.update(energy_initial=float(e0), energy=float(energy_numba(a, X, R)))
    return X, info


def rotations(C: np.ndarray, Q0: np.ndarray | None = None, *, kernel: str = "numba") -> np.ndarray:
    """The rotations nearest to the matrices C (n, 3, 3) (the polar factor with det +1).

    ``kernel="numba"``: :func:`polar_rotation` per matrix, warm-started from the rotations Q0
    (n, 3, 3) when given (else the identity); ``"numpy"``: a batched SVD
    (:func:`skelbench.geometry.rotations.closest_rotations`).
    """
    C = np.ascontiguousarray(C, dtype=np.float64).reshape(-1, 3, 3)
    if kernel == "numpy":
        return closest_rotations(C)
    if kernel != "numba":
        raise SkelbenchError(f"unknown rotation kernel {kernel!r}; use 'numba' or 'numpy'")
    q = np.zeros((len(C), 4))
    if Q0 is None:
        q[:, 0] = 1.0
    else:
        q[:] = matrix_quaternions(np.asarray(Q0, dtype=np.float64).reshape(-1, 3, 3))
    R = np.empty_like(C)
    polar_kernel(C, q, R)
    return R


# ---------------------------------------------------------------------------- compiled kernels (numba)
#: Newton iterations of :func:`polar_rotation` at most, and its stopping step (radians)
POLAR_MAX_ITER = 50
POLAR_TOL = 1e-12
#: a Newton step shorter than this (radians) ends the iteration after it is taken
POLAR_DONE = 1e-5
#: steps from the warm start before the restart from the leading singular pairs
POLAR_RESTART = 10


@njit(cache=True, inline="always")
def _quat_matrix(w, x, y, z, R):
    """R (3, 3) ← the rotation of the unit quaternion [w, x, y, z]."""
    (R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2],
     R[2, 0], R[2, 1], R[2, 2]) = quaternion_matrix_entries(w, x, y, z)


@njit(cache=True, inline="always")
def _newton_step(a00, a01, a02, a10, a11, a12, a20, a21, a22, w, x, y, z, tiny):
    """One step of :func:`_newton` on A (its entries row by row) from the unit quaternion
    [w, x, y, z]: ``(w', x', y', z', |ω|², newton)``, the stepped quaternion (normalised), the
    squared length of the step ω (clipped at a radian) and whether it was Newton's (else
    Müller's).  Branch-free (selects), so that :func:`_newton_lanes` vectorises it; shared by
    :func:`_newton`, so the two compute the same numbers."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = quaternion_matrix_entries(w, x, y, z)
    # M = Rᵀ A
    m00 = r00 * a00 + r10 * a10 + r20 * a20
    m01 = r00 * a01 + r10 * a11 + r20 * a21
    m02 = r00 * a02 + r10 * a12 + r20 * a22
    m10 = r01 * a00 + r11 * a10 + r21 * a20
    m11 = r01 * a01 + r11 * a11 + r21 * a21
    m12 = r01 * a02 + r11 * a12 + r21 * a22
    m20 = r02 * a00 + r12 * a10 + r22 * a20
    m21 = r02 * a01 + r12 * a11 + r22 * a21
    m22 = r02 * a02 + r12 * a12 + r22 * a22
    g0, g1, g2 = m21 - m12, m02 - m20, m10 - m01
    tr = m00 + m11 + m22
    s01, s02, s12 = 0.5 * (m01 + m10), 0.5 * (m02 + m20), 0.5 * (m12 + m21)
    h00, h11, h22 = tr - m00, tr - m11, tr - m22
    h01, h02, h12 = -s01, -s02, -s12
    # H positive definite (Sylvester, with a margin against rounding): Newton; else Müller
    c00 = h11 * h22 - h12 * h12
    c01 = h02 * h12 - h01 * h22
    c02 = h01 * h12 - h02 * h11
    det = h00 * c00 + h01 * c01 + h02 * c02
    newton = (h00 > tiny) & (h00 * h11 - h01 * h01 > tiny * tiny) & (det > tiny * tiny * tiny)
    c11 = h00 * h22 - h02 * h02
    c12 = h01 * h02 - h00 * h12
    c22 = h00 * h11 - h01 * h01
    dd = det if newton else abs(tr) + 1e-300
    n0 = (c00 * g0 + c01 * g1 + c02 * g2) if newton else g0
    n1 = (c01 * g0 + c11 * g1 + c12 * g2) if newton else g1
    n2 = (c02 * g0 + c12 * g1 + c22 * g2) if newton else g2
    o0, o1, o2 = n0 / dd, n1 / dd, n2 / dd
    ang2 = o0 * o0 + o1 * o1 + o2 * o2
    big = ang2 > 1.0  # a long step far from the optimum: keep it within a radian
    ang = np.sqrt(ang2) if big else 1.0
    o0, o1, o2 = (o0 / ang, o1 / ang, o2 / ang) if big else (o0, o1, o2)
    ang2 = 1.0 if big else ang2
    # q ← normalize(q ⊗ (1, ω/2)): the step in the body frame, R ← R exp[ω]× to second order
    # (a retraction: Newton's quadratic convergence does not need the exact exponential)
    b0, b1, b2 = 0.5 * o0, 0.5 * o1, 0.5 * o2
    nw = w - x * b0 - y * b1 - z * b2
    nx = w * b0 + x + y * b2 - z * b1
    ny = w * b1 - x * b2 + y + z * b0
    nz = w * b2 + x * b1 - y * b0 + z
    nq = np.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    return nw / nq, nx / nq, ny / nq, nz / nq, ang2, newton


@njit(cache=True)
def polar_rotation(A, q, R):
    """The rotation R (3, 3) maximising tr(Rᵀ A) — the polar factor of A with det +1, the rotation
    nearest to A in Frobenius norm (U Vᵀ of A = U Σ Vᵀ, U's last column flipped when det A < 0) —
    by Newton's method on SO(3) from the unit quaternion q (4,) [w, x, y, z], updated in place.

    With M = Rᵀ A and S its symmetric part, ``f(R exp[ω]×) ≈ tr M + ω·g − ½ ωᵀ H ω`` with
    ``g = (M₂₁ − M₁₂, M₀₂ − M₂₀, M₁₀ − M₀₁)`` and ``H = tr(S) I − S``; the step is ``ω = H⁻¹ g``
    when H is positive definite (quadratic convergence near the optimum, where H's eigenvalues
    are the pairwise sums σ_i + σ_j), else Müller et al.'s step ``ω = g / |tr S|`` ("A robust
    method to extract the rotational part of deformations", MIG 2016, of which Newton's step is
    the exact-Hessian version).  The step is applied as ``q ← normalize(q ⊗ (1, ω/2))``.  Stops
    when |ω| < POLAR_TOL, after a Newton step shorter than POLAR_DONE (the error left is of the
    order of its square), or after POLAR_MAX_ITER steps; when that has not converged
    after POLAR_RESTART steps (a far start: the Müller steps are slow where two singular values are
    close), it restarts from the rotation built from the two leading singular pairs of A
    (:func:`_svd_start`), near which Newton converges.  [inf: the Newton variant, its switch, the
    retraction and the restart are ours.]
    """
    if _newton(A, q, R, POLAR_RESTART):
        return True
    _svd_start(A, q)
    return _newton(A, q, R, POLAR_MAX_ITER)


@njit(cache=True)
def _svd_start(A, q):
    """q ← the quaternion of ``u₁v₁ᵀ + u₂v₂ᵀ + (u₁×u₂)(v₁×v₂)ᵀ``, (u_k, σ_k, v_k) the two leading
    singular triples of A (v_k: eigenvectors of AᵀA by cyclic Jacobi).  That is the polar rotation
    of A itself (det ±1 alike) up to the rounding of the eigenvectors."""
    S = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            S[i, j] = A[0, i] * A[0, j] + A[1, i] * A[1, j] + A[2, i] * A[2, j]
    V = np.eye(3)
    for sweep in range(30):
        off = S[0, 1] * S[0, 1] + S[0, 2] * S[0, 2] + S[1, 2] * S[1, 2]
        diag = S[0, 0] * S[0, 0] + S[1, 1] * S[1, 1] + S[2, 2] * S[2, 2]
        if off <= 1e-32 * diag or off == 0.0:
            break
        for p, r in ((0, 1), (0, 2), (1, 2)):
            if S[p, r] == 0.0:
                continue
            theta = (S[r, r] - S[p, p]) / (2.0 * S[p, r])
            t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
            c = 1.0 / np.sqrt(t * t + 1.0)
            sn = t * c
            for k in range(3):  # S ← Jᵀ S J, V ← V J
                skp, skr = S[k, p], S[k, r]
                S[k, p], S[k, r] = c * skp - sn * skr, sn * skp + c * skr
            for k in range(3):
                spk, srk = S[p, k], S[r, k]
                S[p, k], S[r, k] = c * spk - sn * srk, sn * spk + c * srk
            for k in range(3):
                vkp, vkr = V[k, p], V[k, r]
                V[k, p], V[k, r] = c * vkp - sn * vkr, sn * vkp + c * vkr
    i1 = 0
    for k in range(1, 3):
        if S[k, k] > S[i1, i1]:
            i1 = k
    i2 = (i1 + 1) % 3
    k3 = (i1 + 2) % 3
    if S[k3, k3] > S[i2, i2]:
        i2 = k3
    v1 = V[:, i1].copy()
    v2 = V[:, i2].copy()
    u1 = A @ v1
    n1 = np.sqrt(u1 @ u1)
    if n1 == 0.0:
        q[0], q[1], q[2], q[3] = 1.0, 0.0, 0.0, 0.0
        return
    u1 /= n1
    u2 = A @ v2
    u2 -= (u1 @ u2) * u1
    n2 = np.sqrt(u2 @ u2)
    if n2 <= 1e-300:  # rank one: any unit vector normal to u1 (the rotation about u1 is free)
        u2[:] = 0.0
        k = 0 if abs(u1[0]) < 0.6 else 1
        u2[k] = 1.0
        u2 -= (u1 @ u2) * u1
        n2 = np.sqrt(u2 @ u2)
    u2 /= n2
    u3 = np.cross(u1, u2)
    v3 = np.cross(v1, v2)
    R = np.outer(u1, v1) + np.outer(u2, v2) + np.outer(u3, v3)
    _matrix_quat(R, q)


@njit(cache=True)
def _matrix_quat(R, q):
    """Shepperd's quaternion [w, x, y, z] of a rotation matrix (as
    :func:`skelbench.geometry.rotations.matrix_quaternions`)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    cand0, cand1, cand2, cand3 = 1.0 + tr, 1.0 + R[0, 0] - R[1, 1] - R[2, 2], 1.0 - R[0, 0] + R[1, 1] - R[2, 2], \
        1.0 - R[0, 0] - R[1, 1] + R[2, 2]
    k, best = 0, cand0
    if cand1 > best:
        k, best = 1, cand1
    if cand2 > best:
        k, best = 2, cand2
    if cand3 > best:
        k, best = 3, cand3
    s = 2.0 * np.sqrt(max(best, 1e-300))
    a21, a12, a02, a20, a10, a01 = R[2, 1], R[1, 2], R[0, 2], R[2, 0], R[1, 0], R[0, 1]
    if k == 0:
        q[0], q[1], q[2], q[3] = 0.25 * s, (a21 - a12) / s, (a02 - a20) / s, (a10 - a01) / s
    elif k == 1:
        q[0], q[1], q[2], q[3] = (a21 - a12) / s, 0.25 * s, (a01 + a10) / s, (a02 + a20) / s
    elif k == 2:
        q[0], q[1], q[2], q[3] = (a02 - a20) / s, (a01 + a10) / s, 0.25 * s, (a12 + a21) / s
    else:
        q[0], q[1], q[2], q[3] = (a10 - a01) / s, (a02 + a20) / s, (a12 + a21) / s, 0.25 * s


@njit(cache=True)
def _newton(A, q, R, max_iter):
    """Newton/Müller steps of :func:`polar_rotation` from q; True when converged."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    nq = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / nq, x / nq, y / nq, z / nq
    scale = 0.0
    for i in range(3):
        for j in range(3):
            scale = max(scale, abs(A[i, j]))
    tiny = 1e-9 * scale
    done = False
    for k in range(max_iter):
        nw, nx, ny, nz, ang2, newton = _newton_step(A[0, 0], A[0, 1], A[0, 2], A[1, 0], A[1, 1], A[1, 2],
                                                    A[2, 0], A[2, 1], A[2, 2], w, x, y, z, tiny)
        if ang2 < POLAR_TOL * POLAR_TOL:
            done = True
            break
        w, x, y, z = nw, nx, ny, nz
        if newton and ang2 < POLAR_DONE * POLAR_DONE:
            done = True
            break  # the next Newton step would be ~|ω|² × the condition: below rounding
    _quat_matrix(w, x, y, z, R)
    q[0], q[1], q[2], q[3] = w, x, y, z
    return done


#: matrices whose rotations :func:`polar_lanes` finds together (the width LLVM vectorises the
#: lane loop to: two 4-double registers per quantity on AVX2 / AVX-512)
LANES = 8


@njit(cache=True, error_model="numpy")
def _newton_lanes(A, Q, done):
    """:func:`_newton` with ``max_iter = POLAR_RESTART`` on LANES matrices at once: A (9, LANES)
    the matrices row-major, a column each; Q (4, LANES) their quaternions (updated); done
    (LANES,) out, True where converged.

    Each lane takes :func:`_newton`'s steps (:func:`_newton_step`, branch-free), and a lane that
    has converged keeps its quaternion while the others step.  So
    each lane's result is bit for bit :func:`_newton`'s (a test), and LLVM turns the lane loop
    into SIMD code (``error_model="numpy"``: no zero-division checks, which would keep it
    scalar; no division here can meet a zero).  A Newton step is a long chain of dependent
    operations; one vertex at a time it ran at the chain's latency (measured 1.3–1.7x slower)."""
    L = A.shape[1]
    tiny = np.empty(L)
    for l in range(L):
        w, x, y, z = Q[0, l], Q[1, l], Q[2, l], Q[3, l]
        nq = np.sqrt(w * w + x * x + y * y + z * z)
        Q[0, l], Q[1, l], Q[2, l], Q[3, l] = w / nq, x / nq, y / nq, z / nq
        sc = 0.0
        for e in range(9):
            sc = max(sc, abs(A[e, l]))
        tiny[l] = 1e-9 * sc
        done[l] = False
    for k in range(POLAR_RESTART):
        for l in range(L):
            w, x, y, z = Q[0, l], Q[1, l], Q[2, l], Q[3, l]
            nw, nx, ny, nz, ang2, newton = _newton_step(A[0, l], A[1, l], A[2, l], A[3, l], A[4, l], A[5, l],
                                                        A[6, l], A[7, l], A[8, l], w, x, y, z, tiny[l])
            small = ang2 < POLAR_TOL * POLAR_TOL
            step = (not done[l]) & (not small)
            Q[0, l] = nw if step else w
            Q[1, l] = nx if step else x
            Q[2, l] = ny if step else y
            Q[3, l] = nz if step else z
            done[l] = done[l] | small | (newton & (ang2 < POLAR_DONE * POLAR_DONE))
        finished = True
        for l in range(L):
            finished &= done[l]
        if finished:
            break


@njit(cache=True)
def polar_lanes(A, Q, m, done, C, q, R):
    """:func:`polar_rotation` of the first m lanes of A (9, LANES), from and into the quaternions
    Q (4, LANES): :func:`_newton_lanes`, then, for a lane it left unconverged, the restart of
    :func:`polar_rotation` on that lane alone.  done (LANES,) bool, C (3, 3), q (4,) and R (3, 3):
    work buffers.  The caller builds each rotation from its quaternion (:func:`_quat_matrix`,
    as :func:`polar_rotation` does), straight into its own array: bit for bit
    :func:`polar_rotation` (a test)."""
    _newton_lanes(A, Q, done)
    for l in range(m):
        if not done[l]:
            for e in range(9):
                C[e // 3, e % 3] = A[e, l]
            _svd_start(C, q)
            _newton(C, q, R, POLAR_MAX_ITER)
            Q[0, l], Q[1, l], Q[2, l], Q[3, l] = q[0], q[1], q[2], q[3]


@njit(cache=True)
def _lane_buffers():
    """Work buffers of :func:`polar_lanes`: A (9, LANES), Q (4, LANES), done, C (3, 3), q (4,), R (3, 3)."""
    return (np.empty((9, LANES)), np.empty((4, LANES)), np.empty(LANES, np.bool_), np.empty((3, 3)), np.empty(4),
            np.empty((3, 3)))


@njit(cache=True, inline="always")
def _pad_lane(A, Q, l):
    """An unused lane: the identity, which converges at once."""
    for e in range(9):
        A[e, l] = 1.0 if e % 4 == 0 else 0.0
    Q[0, l], Q[1, l], Q[2, l], Q[3, l] = 1.0, 0.0, 0.0, 0.0


#: vertices per parallel chunk of the compiled passes (a multiple of LANES; buffers per chunk)
CHUNK = 512


@njit(cache=True, parallel=True)
def polar_kernel(C, q, R):
    """:func:`polar_rotation` of every C[i] (n, 3, 3) from q[i] (n, 4) (updated), into R (n, 3, 3),
    LANES at a time (:func:`polar_lanes`)."""
    n = C.shape[0]
    for ch in prange((n + CHUNK - 1) // CHUNK):
        A, Q, done, Cs, qs, Rs = _lane_buffers()
        end = min(n, (ch + 1) * CHUNK)
        for s in range(ch * CHUNK, end, LANES):
            m = min(LANES, end - s)
            for l in range(LANES):
                if l < m:
                    for e in range(9):
                        A[e, l] = C[s + l, e // 3, e % 3]
                    for e in range(4):
                        Q[e, l] = q[s + l, e]
                else:
                    _pad_lane(A, Q, l)
            polar_lanes(A, Q, m, done, Cs, qs, Rs)
            for l in range(m):
                i = s + l
                q[i, 0], q[i, 1], q[i, 2], q[i, 3] = Q[0, l], Q[1, l], Q[2, l], Q[3, l]
                _quat_matrix(Q[0, l], Q[1, l], Q[2, l], Q[3, l], R[i])


@njit(cache=True, parallel=True)
def local_step_kernel(X, P, indptr, nbr, w, musig, prior, q, R, active):
    """The local step for the vertices ``active``: per vertex i, ``C_i = μ σ_i Q_i + Σ_j (x_i − x_j)
    w_ij (p_i − p_j)ᵀ`` over its one-ring (CSR; P the rest positions, w the weights; Q_i rebuilt
    from its unit quaternion prior[i]), and its rotation R[i] (:func:`polar_rotation` from q[i],
    updated in place; LANES vertices at a time, :func:`polar_lanes`).  The rest edge
    ``w_ij (p_i − p_j)`` is formed here, as the reference forms it, rather than read from an array
    of 24 bytes an edge."""
    n = active.shape[0]
    for ch in prange((n + CHUNK - 1) // CHUNK):
        A, Q, done, Cs, qs, Rs = _lane_buffers()
        end = min(n, (ch + 1) * CHUNK)
        for s in range(ch * CHUNK, end, LANES):
            m = min(LANES, end - s)
            for l in range(LANES):
                if l >= m:
                    _pad_lane(A, Q, l)
                    continue
                i = active[s + l]
                _quat_matrix(prior[i, 0], prior[i, 1], prior[i, 2], prior[i, 3], Cs)
                sg = musig[i]
                c00, c01, c02 = Cs[0, 0] * sg, Cs[0, 1] * sg, Cs[0, 2] * sg
                c10, c11, c12 = Cs[1, 0] * sg, Cs[1, 1] * sg, Cs[1, 2] * sg
                c20, c21, c22 = Cs[2, 0] * sg, Cs[2, 1] * sg, Cs[2, 2] * sg
                x0, x1, x2 = X[i, 0], X[i, 1], X[i, 2]
                p0, p1, p2 = P[i, 0], P[i, 1], P[i, 2]
                for k in range(indptr[i], indptr[i + 1]):
                    j = nbr[k]
                    e0, e1, e2 = x0 - X[j, 0], x1 - X[j, 1], x2 - X[j, 2]
                    wk = w[k]
                    f0, f1, f2 = wk * (p0 - P[j, 0]), wk * (p1 - P[j, 1]), wk * (p2 - P[j, 2])
                    c00 += e0 * f0
                    c01 += e0 * f1
                    c02 += e0 * f2
                    c10 += e1 * f0
                    c11 += e1 * f1
                    c12 += e1 * f2
                    c20 += e2 * f0
                    c21 += e2 * f1
                    c22 += e2 * f2
                A[0, l], A[1, l], A[2, l] = c00, c01, c02
                A[3, l], A[4, l], A[5, l] = c10, c11, c12
                A[6, l], A[7, l], A[8, l] = c20, c21, c22
                Q[0, l], Q[1, l], Q[2, l], Q[3, l] = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
            polar_lanes(A, Q, m, done, Cs, qs, Rs)
            for l in range(m):
                i = active[s + l]
                q[i, 0], q[i, 1], q[i, 2], q[i, 3] = Q[0, l], Q[1, l], Q[2, l], Q[3, l]
                _quat_matrix(Q[0, l], Q[1, l], Q[2, l], Q[3, l], R[i])


@njit(cache=True, parallel=True)
def rhs_kernel(R, P, indptr, nbr, w, free, rhs_c, rhs):
    """The global step's right-hand side on the free rows, ``½ Σ_j (R_i + R_j) w_ij (p_i − p_j)``
    minus the constrained columns' share ``rhs_c``, summed as ``½ (R_i s_i + Σ_j R_j w_ij
    (p_i − p_j))`` with ``s_i = Σ_j w_ij (p_i − p_j)``.  ``free`` ascending (the internal order)."""
    for r in prange(free.shape[0]):
        i = free[r]
        p0, p1, p2 = P[i, 0], P[i, 1], P[i, 2]
        s0 = s1 = s2 = 0.0
        t0 = t1 = t2 = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            j = nbr[k]
            wk = w[k]
            f0, f1, f2 = wk * (p0 - P[j, 0]), wk * (p1 - P[j, 1]), wk * (p2 - P[j, 2])
            s0 += f0
            s1 += f1
            s2 += f2
            t0 += R[j, 0, 0] * f0 + R[j, 0, 1] * f1 + R[j, 0, 2] * f2
            t1 += R[j, 1, 0] * f0 + R[j, 1, 1] * f1 + R[j, 1, 2] * f2
            t2 += R[j, 2, 0] * f0 + R[j, 2, 1] * f1 + R[j, 2, 2] * f2
        t0 += R[i, 0, 0] * s0 + R[i, 0, 1] * s1 + R[i, 0, 2] * s2
        t1 += R[i, 1, 0] * s0 + R[i, 1, 1] * s1 + R[i, 1, 2] * s2
        t2 += R[i, 2, 0] * s0 + R[i, 2, 1] * s1 + R[i, 2, 2] * s2
        rhs[r, 0] = 0.5 * t0 - rhs_c[r, 0]
        rhs[r, 1] = 0.5 * t1 - rhs_c[r, 1]
        rhs[r, 2] = 0.5 * t2 - rhs_c[r, 2]


@njit(cache=True, parallel=True)
def energy_kernel(X, R, P, indptr, nbr, w, out):
    """S&A eq. (3) per vertex: ``out_i = Σ_j w_ij ‖(x_i − x_j) − R_i (p_i − p_j)‖²`` (summed by the
    caller in a fixed order, so the total does not depend on the thread count)."""
    for i in prange(X.shape[0]):
        s = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            j = nbr[k]
            a, b, c = P[i, 0] - P[j, 0], P[i, 1] - P[j, 1], P[i, 2] - P[j, 2]
            r0 = X[i, 0] - X[j, 0] - (R[i, 0, 0] * a + R[i, 0, 1] * b + R[i, 0, 2] * c)
            r1 = X[i, 1] - X[j, 1] - (R[i, 1, 0] * a + R[i, 1, 1] * b + R[i, 1, 2] * c)
            r2 = X[i, 2] - X[j, 2] - (R[i, 2, 0] * a + R[i, 2, 1] * b + R[i, 2, 2] * c)
            s += w[k] * (r0 * r0 + r1 * r1 + r2 * r2)
        out[i] = s


def energy_numba(a: ARAP, X: np.ndarray, R: np.ndarray) -> float:
    """:func:`energy` by the compiled pass (:func:`energy_kernel`); X (n, 3) and R (n, 3, 3) in the
    internal numbering (``X[a.perm]``)."""
    out = np.empty(len(X))
    energy_kernel(np.ascontiguousarray(X), np.ascontiguousarray(R), a.P, a.indptr, a.nbr, a.wc, out)
    return float(out.sum())


@njit(cache=True, parallel=True)
def from_internal(Xi, inv, X):
    """``X[v] = Xi[inv[v]]``: positions (n, 3) from the internal numbering back to the mesh's
    (``inv`` the inverse of ``perm``); True when every coordinate is finite."""
    bad = 0
    for v in prange(X.shape[0]):
        k = inv[v]
        for d in range(3):
            x = Xi[k, d]
            X[v, d] = x
            if not np.isfinite(x):
                bad += 1
    return bad == 0


@njit(cache=True)
def update_kernel(X, Xf, free):
    """``X[free] = Xf``, returning the largest coordinate move (the stopping test); ``free``
    ascending.  Serial: 0.7 ms at 346K, the pass is a copy."""
    m = 0.0
    for r in range(free.shape[0]):
        i = free[r]
        for d in range(3):
            m = max(m, abs(Xf[r, d] - X[i, d]))
            X[i, d] = Xf[r, d]
    return m
