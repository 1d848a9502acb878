"""The homotopy method of Yoshizawa, Belyaev, Seidel (Shape Modeling 2003) — "YBS03-like".

**Reconstructed, not reproduced**: the YBS03 text could not be found (docs/methods.md §3); the 2007 paper
says only that YBS03 rebuilt the surface from the deformed skeleton by eq. (2) and removed
self-intersections with a mesh evolution that has no skeletal anchors and no ``L⁻¹``
preconditioning.  What is inferred here [inf]:

1. per-vertex normal transport ``n^d_i`` (:mod:`skelbench.reconstruction.envelope`, eq. 2's direction);
2. a homotopy ("inflation") from the deformed skeleton: for ``t_k = k/K``, blend
   ``x ← (1 − β) x + β (s^d + t_k R n^d)``, then ``steps`` explicit steps
   ``x ← x + τ F_t(x) + μ U(x)`` with ``F_t`` the −f∇f of eq. (10) for the balls of radii
   ``t_k R`` and ``U`` the umbrella operator (explicit fairing, no anchors, no ``L⁻¹``);
3. it ends at ``t = 1``.

Eq. (10)'s search (the 20 calls per pose dominate the cost) is the exact branch and bound of
:func:`skelbench.reconstruction.evolution.paper_argmin` over one partition of the vertices built
from the rest mesh in ``precompute``: the result is the first release's bit for bit (tested).
The rest of a step (antigradient, fairing, update) is one compiled pass, :func:`explicit_step`,
bit for bit its numpy expression (tested).

The explicit fairing shrinks the surface off the envelope, which is why this baseline scores
close to SSD in Fig. 13 (19.6 vs 20.2) although eq. (2) alone is accurate (docs/methods.md §3).
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from skelbench.reconstruction.evolution import Eq10Tree, antigradient, paper_argmin
from skelbench.geometry.mesh import vertex_adjacency
from skelbench.errors import ConfigError
from skelbench.method import Method, Setup
from skelbench.reconstruction.envelope import NormalTransport
from skelbench.reconstruction.variational import BlendedRotations
from skelbench.rigging.rig import Pose



class Homotopy(Method):
    #: even at rest the inflation ends off the envelope and the fairing shrinks the surface:
    #: measured max |Δx| = 0.25% of the bbox diagonal on the 1,600-triangle contract ellipsoid
    #: (0.16% on Fig. 13's), the defect the 2007 paper attributes to YBS03; bound with margin 2x
    rest_tolerance = 0.005

    def __init__(self, levels: int = 10, steps: int = 2, blend: float = 0.5, tau: float = 0.5, fairing: float = 0.1):
        if levels < 1 or steps < 0 or not (0 < blend <= 1) or tau < 0 or not (0 <= fairing < 1):
            raise ConfigError("homotopy needs levels >= 1, steps >= 0, 0 < blend <= 1, tau >= 0, 0 <= fairing < 1")
        self.levels, self.steps, self.blend, self.tau, self.fairing = int(levels), int(steps), float(blend), float(tau), float(fairing)

    def precompute(self, setup: Setup):
        st = {"setup": setup, "transport": NormalTransport.precompute(setup.mesh, setup.skel)}
        A = vertex_adjacency(setup.mesh.F, setup.mesh.n_vertices)
        deg = np.asarray(A.sum(axis=1)).ravel()
        st["umbrella"] = A.multiply(1.0 / deg[:, None]).tocsr()
        # eq. (10)'s search reuses one partition of the vertices (from the rest mesh) for every step
        # of every pose; the result does not depend on it (paper_argmin is exact for any partition)
        st["tree"] = Eq10Tree.build(setup.mesh.V)
        return st

    def deform(self, state, pose: Pose) -> np.ndarray:
        setup = state["setup"]
        Sd = setup.deformed_skeleton(pose)
        transport = state["transport"]
        nd = transport.normals(Sd, BlendedRotations(setup.W_skel, setup.bone_transforms(pose)[0]))  # frames on curve skeletons
        R, W, tree = transport.R, state["umbrella"], state["tree"]
        X = Sd.copy()
        for k in range(1, self.levels + 1):  # K levels (about ten), each vectorised over vertices
            r = (k / self.levels) * R
            X = (1.0 - self.blend) * X + self.blend * (Sd + r[:, None] * nd)
            for _ in range(self.steps):
                X = explicit_step(X, Sd, r, paper_argmin(X, Sd, r, tree=tree), W, self.tau, self.fairing)
        return X


def explicit_step(X, Sd, r, p, W, tau: float, mu: float, *, kernel: str = "numba") -> np.ndarray:
    """One explicit step ``X + τ F_t(X) + μ (W X − X)`` (n, 3): ``F_t`` the −f∇f of ball ``p(i)``
    (:func:`skelbench.reconstruction.evolution.antigradient`, balls Sd (n, 3), radii r (n,)), ``W``
    the umbrella operator (n, n) CSR.  ``kernel="numba"``: one compiled parallel pass
    (:func:`explicit_step_kernel`); ``"numpy"``: the reference, the same operations in the same
    order (the two agree bit for bit, tested)."""
    if kernel == "numpy":
        return X + tau * antigradient(X, Sd, r, p) + mu * (W @ X - X)
    if kernel != "numba":
        raise ConfigError(f"unknown homotopy step kernel {kernel!r}; use 'numba' or 'numpy'")
    out = np.empty_like(X)
    explicit_step_kernel(np.ascontiguousarray(X), np.ascontiguousarray(Sd), r, p, W.indptr, W.indices, W.data,
                         float(tau), float(mu), out)
    return out


@njit(cache=True, parallel=True)
def explicit_step_kernel(X, Sd, r, p, indptr, indices, data, tau, mu, out):
    """:func:`explicit_step` per vertex, in numpy's order: d = x − s_p, L = |d| (sum of squares
    left to right), u = d / L (0 where L = 0), F = −(L − r_p) u, (W X)_i summed over row i from 0
    in the CSR order, out = (x + τ F) + μ ((W X)_i − x)."""
    for i in prange(X.shape[0]):
        q = p[i]
        d0, d1, d2 = X[i, 0] - Sd[q, 0], X[i, 1] - Sd[q, 1], X[i, 2] - Sd[q, 2]
        L = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if L > 0:
            u0, u1, u2 = d0 / L, d1 / L, d2 / L
        else:
            u0 = u1 = u2 = 0.0
        g = -(L - r[q])
        w0 = w1 = w2 = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            j, a = indices[k], data[k]
            w0 += a * X[j, 0]
            w1 += a * X[j, 1]
            w2 += a * X[j, 2]
        out[i, 0] = (X[i, 0] + tau * (g * u0)) + mu * (w0 - X[i, 0])
        out[i, 1] = (X[i, 1] + tau * (g * u1)) + mu * (w1 - X[i, 1])
        out[i, 2] = (X[i, 2] + tau * (g * u2)) + mu * (w2 - X[i, 2])
