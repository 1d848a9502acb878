"""Skeleton deformers: how the stick figure moves the skeletal mesh S into S^d (config group
``skeleton_deformer``).  Every reconstruction method reads S^d through
:meth:`skelbench.method.Setup.deformed_skeleton`, so any method combines with either deformer.

* :class:`SkeletalSSD` — the paper's §2: linear blend skinning of the skeletal vertices with the weights
  at ``s_i`` (docs/methods.md §2 (b)).  The default.
* :class:`SkeletalARAP` — beyond the paper (its §5 asks for bending deformations of the skeletal mesh,
  which keep the first fundamental form and so, by its Appendix A, the surface's area element):
  skeletal vertices inside a capsule around each bone follow that bone's rigid transform, the rest
  minimise the as-rigid-as-possible energy (:mod:`skelbench.rigging.arap`), initialised from SSD.

A deformer is ``precompute(setup) -> state`` (once per setup, timed) and
``deform(state, R, t) -> (n, 3)`` for the bone transforms of a pose.
"""
from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numba import njit, prange

from skelbench.rigging import arap
from skelbench.errors import SkelbenchError
from skelbench.geometry.rotations import closest_rotations, matrix_quaternions
from skelbench.rigging.rig import Rig, point_segment_distance
from skelbench.rigging.skinning import lbs


class SkeletonDeformer(ABC):
    """Base class of the skeleton deformers (the protocol)."""

    name = "skeleton_deformer"

    @abstractmethod
    def precompute(self, setup):
        """Everything that does not depend on the pose."""

    @abstractmethod
    def deform(self, state, R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, dict]:
        """``(S^d (n, 3), info)`` for bone transforms ``R (B, 3, 3)``, ``t (B, 3)``."""

class SkeletalSSD(SkeletonDeformer):
    """The paper's SSD of the skeletal mesh (:func:`skelbench.rigging.skinning.lbs`: one compiled pass over
    the weights, which reads them once, unlike a product with libigl's (n, 4B) LBS matrix)."""

    name = "ssd"

    def precompute(self, setup):
        return setup.skel.centers, np.ascontiguousarray(setup.W_skel, dtype=np.float64)

    def deform(self, state, R, t):
        return lbs(state[0], state[1], R, t), {}


def bone_handles(S: np.ndarray, rig: Rig, *, capsule: float = 0.25, joint_gap: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """The skeletal vertices each bone holds rigidly: ``(index (c,), bone (c,))``.

    A vertex is held by its nearest bone b when it lies within ``capsule × |b|`` of the bone's
    segment and its closest point is farther than ``joint_gap × |b|`` from every end of b that is
    a joint shared with another bone (the joints' neighbourhoods stay free to bend).  A bone whose
    capsule holds nothing (a short bone in a thick part) holds the vertices nearest to it outside
    the joint gaps, and failing that the one vertex nearest to its midpoint: every bone moves S.
    """
    D, s = point_segment_distance(S, rig.heads, rig.tails)
    lengths = np.linalg.norm(rig.tails - rig.heads, axis=1)
    ends = np.concatenate([rig.heads, rig.tails])
    tol = 1e-9 * max(float(np.abs(ends).max()), 1.0)
    near = np.linalg.norm(ends[:, None] - ends[None], axis=2) < tol
    B = rig.n_bones
    shared = near.sum(axis=1) > 1  # another bone's head or tail is at this end
    head_shared, tail_shared = shared[:B], shared[B:]
    b = D.argmin(axis=1)
    ii = np.arange(len(S))
    u = s[ii, b]
    outside_gap = ~(head_shared[b] & (u < joint_gap)) & ~(tail_shared[b] & (u > 1.0 - joint_gap))
    ok = outside_gap & (D[ii, b] <= capsule * lengths[b])
    for k in np.setdiff1d(np.arange(B), b[ok]):  # bones (tens), not vertices
        mine = np.flatnonzero((b == k) & outside_gap)
        if len(mine) == 0:
            mine = np.array([np.argmin(np.linalg.norm(S - 0.5 * (rig.heads[k] + rig.tails[k]), axis=1))])
            b[mine] = k
        ok[mine] = True
    return np.flatnonzero(ok), b[ok]


class SkeletalARAP(SkeletonDeformer):
    """As-rigid-as-possible deformation of the skeletal mesh driven by the stick figure.

    Parameters
    ----------
    capsule, joint_gap : which vertices each bone holds (:func:`bone_handles`), fractions of the
        bone's length; iterations, tol : the iteration cap and the stopping move (a fraction of
        the bounding-box diagonal; :func:`skelbench.rigging.arap.solve`); weights : ``cotan``
        (clamped) or ``uniform``; mu : the rotation prior's strength; backend : the Cholesky
        backend; kernel : ``numba`` (compiled local step, the default) or ``numpy`` (the reference).

    Every pose starts afresh from the SSD of the skeletal mesh and the prior rotations (the blend
    of the bones' rotations), never from the previous pose: the result is a function of the pose
    alone, whatever ran before.
    """

    name = "arap"

    def __init__(self, capsule: float = 0.25, joint_gap: float = 0.2, iterations: int = 10, tol: float = 1e-6,
                 weights: str = "cotan", mu: float = 1e-3, backend: str = "auto", kernel: str = "numba"):
        if not (capsule > 0 and 0 <= joint_gap < 0.5 and iterations >= 1 and tol >= 0):
            raise SkelbenchError(f"ARAP skeleton deformer needs capsule > 0, 0 <= joint_gap < 0.5, iterations >= 1 "
                                 f"and tol >= 0 (got {capsule}, {joint_gap}, {iterations}, {tol})")
        if kernel not in arap.KERNELS:
            raise SkelbenchError(f"unknown ARAP kernel {kernel!r}; use one of {', '.join(arap.KERNELS)}")
        self.capsule, self.joint_gap, self.iterations, self.tol = float(capsule), float(joint_gap), int(iterations), float(tol)
        self.weights, self.mu, self.backend, self.kernel = weights, float(mu), backend, kernel

    def precompute(self, setup):
        S0 = setup.skel.centers
        idx, bone = bone_handles(S0, setup.rig, capsule=self.capsule, joint_gap=self.joint_gap)
        problem = arap.precompute(S0, setup.mesh.F, idx, weights=self.weights, mu=self.mu, backend=self.backend)
        W = np.ascontiguousarray(setup.W_skel, dtype=np.float64)
        # bone_handles gives sorted, unique indices, which arap.precompute keeps as they are
        state = {"problem": problem, "bone": bone, "W": W, "dominant": W.argmax(axis=1)}
        if self.kernel == "numba":  # the per-vertex data in the solver's internal numbering, once
            p = problem.perm
            inv = np.empty(len(p), np.int64)
            inv[p] = np.arange(len(p))
            hb = np.full(len(p), -1, np.int64)  # the bone of each handle vertex (−1: free)
            hb[inv[problem.b]] = bone
            state.update(W_int=np.ascontiguousarray(W[p]), V0_int=np.ascontiguousarray(S0[p]),
                         dominant_int=np.ascontiguousarray(state["dominant"][p]), b_int=inv[problem.b],
                         handle_bone_int=hb, inv_int=inv)
        return state

    def prior(self, state, R):
        """The prior rotations ``Q_i`` (n, 3, 3), the rotations nearest to the blends ``Σ_b W_ib R_b``,
        and their quaternions (n, 4).  Compiled: :func:`skelbench.rigging.arap.polar_rotation`
        warm-started from the normalised blend of the bones' quaternions, each on the hemisphere of
        the vertex's dominant bone (Kavan et al.'s QLERP, a close first guess)."""
        W = state["W"]
        B = np.ascontiguousarray(W @ R.reshape(len(R), 9)).reshape(-1, 3, 3)
        if self.kernel == "numpy":
            return closest_rotations(B), None
        qb = matrix_quaternions(R)
        sign = np.where(qb @ qb.T < 0, -1.0, 1.0)  # sign[d, b]: bone b's quaternion on bone d's side
        q = (W * sign[state["dominant"]]) @ qb
        q /= np.linalg.norm(q, axis=1, keepdims=True)  # a zero blend cannot occur: W ≥ 0, the dominant term > 0
        Q = np.empty_like(B)
        arap.polar_kernel(B, q, Q)
        return Q, q

    def deform(self, state, R, t):
        a: arap.ARAP = state["problem"]
        bb = state["bone"]
        if self.kernel == "numba":
            # one compiled pass over the weights: the SSD start (the handles' vertices exactly at
            # their bones' motion), and the prior rotations (as unit quaternions, also the
            # rotations' warm start), in the solver's numbering; then the iterations; then back.
            # The work arrays (X, the prior, q and the solver's, 25 MB at 346K) are the state's,
            # reused pose after pose: every value in them is written before it is read.  Taken out
            # while in use, so that a second thread posing the same state meanwhile allocates its own
            scratch = state.pop("scratch", None) or {}
            n = len(a.V0)
            if "X" not in scratch:
                scratch.update(X=np.empty((n, 3)), prior=np.empty((n, 4)), q=np.empty((n, 4)))
            X, prior, q = scratch["X"], scratch["prior"], scratch["q"]
            R = np.ascontiguousarray(R, dtype=np.float64)
            qb = matrix_quaternions(R)
            sign = np.where(qb @ qb.T < 0, -1.0, 1.0)
            pose_start_kernel(state["V0_int"], state["W_int"], R, np.ascontiguousarray(t, dtype=np.float64), qb, sign,
                              state["dominant_int"], state["handle_bone_int"], X, prior, q)
            Xi, info = arap.solve_internal(a, X[state["b_int"]], X, prior, q, iterations=self.iterations, tol=self.tol,
                                           scratch=scratch)
            X = np.empty_like(Xi)
            finite = arap.from_internal(Xi, state["inv_int"], X)
            state["scratch"] = scratch
            if not finite:
                raise SkelbenchError("ARAP produced NaN/Inf positions (a degenerate mesh the weights did not tame)")
        else:
            bc = np.einsum("cij,cj->ci", R[bb], a.V0[a.b]) + t[bb]
            X0 = lbs(a.V0, state["W"], R, t)  # the SSD start
            Q, q = self.prior(state, R)
            X, info = arap.solve(a, bc, X0, Q=Q, Q_quat=q, iterations=self.iterations, tol=self.tol,
                                 kernel=self.kernel, energies=False)
        return X, {"arap_iterations": info["iterations"], "arap_converged": info["converged"],
                   "arap_move": info["move"], "arap_handles": int(len(a.b))}


# ---------------------------------------------------------------------------- compiled kernels (numba)
@njit(cache=True, parallel=True)
def pose_start_kernel(P, W, R, t, qb, sign, dominant, handle_bone, X0, prior, q):
    """Per vertex, in one pass over its weights: the SSD start ``X0_i = Σ_b W_ib (R_b p_i + t_b)``,
    computed as ``(Σ_b W_ib R_b) p_i + Σ_b W_ib t_b`` (the blend ``M`` is the prior's input anyway:
    12 products per bone instead of 21, equal to :func:`skelbench.rigging.skinning.lbs` to
    rounding), or, for a vertex of bone b's handle (``handle_bone_i = b ≥ 0``), its bone's motion
    ``R_b p_i + t_b`` (the constraint); and the prior ``Q_i`` = the rotation nearest to
    ``Σ_b W_ib R_b`` (:func:`skelbench.rigging.arap.polar_rotation`, from the QLERP guess
    ``normalize(Σ_b W_ib sign_db q_b)``, d the dominant bone; LANES vertices at a time) as its unit
    quaternion, written to both prior (n, 4) and q (n, 4) (the rotations' warm start).  The
    reference is :meth:`SkeletalARAP.prior` with ``kernel="numpy"`` and :func:`lbs`."""
    B = W.shape[1]
    n = P.shape[0]
    CH, LN = arap.CHUNK, arap.LANES
    for ch in prange((n + CH - 1) // CH):
        A, Q, done, Cs, qs, Rs = arap._lane_buffers()  # per chunk of vertices
        end = min(n, (ch + 1) * CH)
        for s in range(ch * CH, end, LN):
            m = min(LN, end - s)
            for l in range(LN):
                if l >= m:
                    arap._pad_lane(A, Q, l)
                    continue
                i = s + l
                y0 = y1 = y2 = 0.0
                m00 = m01 = m02 = m10 = m11 = m12 = m20 = m21 = m22 = 0.0
                a0 = a1 = a2 = a3 = 0.0
                d = dominant[i]
                for b in range(B):
                    w = W[i, b]
                    if w == 0.0:
                        continue
                    y0 += w * t[b, 0]
                    y1 += w * t[b, 1]
                    y2 += w * t[b, 2]
                    m00 += w * R[b, 0, 0]
                    m01 += w * R[b, 0, 1]
                    m02 += w * R[b, 0, 2]
                    m10 += w * R[b, 1, 0]
                    m11 += w * R[b, 1, 1]
                    m12 += w * R[b, 1, 2]
                    m20 += w * R[b, 2, 0]
                    m21 += w * R[b, 2, 1]
                    m22 += w * R[b, 2, 2]
                    ws = w * sign[d, b]
                    a0 += ws * qb[b, 0]
                    a1 += ws * qb[b, 1]
                    a2 += ws * qb[b, 2]
                    a3 += ws * qb[b, 3]
                p0, p1, p2 = P[i, 0], P[i, 1], P[i, 2]
                h = handle_bone[i]
                if h >= 0:
                    X0[i, 0] = R[h, 0, 0] * p0 + R[h, 0, 1] * p1 + R[h, 0, 2] * p2 + t[h, 0]
                    X0[i, 1] = R[h, 1, 0] * p0 + R[h, 1, 1] * p1 + R[h, 1, 2] * p2 + t[h, 1]
                    X0[i, 2] = R[h, 2, 0] * p0 + R[h, 2, 1] * p1 + R[h, 2, 2] * p2 + t[h, 2]
                else:
                    X0[i, 0] = m00 * p0 + m01 * p1 + m02 * p2 + y0
                    X0[i, 1] = m10 * p0 + m11 * p1 + m12 * p2 + y1
                    X0[i, 2] = m20 * p0 + m21 * p1 + m22 * p2 + y2
                nq = np.sqrt(a0 * a0 + a1 * a1 + a2 * a2 + a3 * a3)
                Q[0, l], Q[1, l], Q[2, l], Q[3, l] = a0 / nq, a1 / nq, a2 / nq, a3 / nq
                A[0, l], A[1, l], A[2, l] = m00, m01, m02
                A[3, l], A[4, l], A[5, l] = m10, m11, m12
                A[6, l], A[7, l], A[8, l] = m20, m21, m22
            arap.polar_lanes(A, Q, m, done, Cs, qs, Rs)
            for l in range(m):
                i = s + l
                for e in range(4):
                    prior[i, e] = q[i, e] = Q[e, l]
