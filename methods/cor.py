"""Skinning with optimized centres of rotation (CoR) — Le & Hodgins, "Real-time skeletal skinning
with optimized centers of rotation", SIGGRAPH 2016 (ACM TOG 35(4)).

**Precomputation** (per vertex, from the rest pose and the weights ``W_mesh``).  The similarity of
two weight vectors (the paper's similarity function)::

    s(w_p, w_v) = Σ_{j≠k} w_pj w_pk w_vj w_vk · exp(−(w_pj w_vk − w_pk w_vj)² / σ²),   σ = 0.1

(ordered pairs j ≠ k, i.e. twice the sum over j < k; the factor cancels in the centre).  The
centre of rotation of vertex i is the similarity-weighted mean of the rest surface, integrated
over its triangles t (area ``a_t``, centroid ``c_t``, weights ``w̄_t`` = the mean of its corners')::

    p*_i = Σ_t s(w_i, w̄_t) a_t c_t  /  Σ_t s(w_i, w̄_t) a_t

The paper first refines the rest mesh until the weights of every edge's ends differ by less than
ε = 0.1 (Euclidean norm of the weight difference), new vertices taking the mean weight of their
edge; here each triangle is split uniformly into 4^L sub-triangles with the smallest L that
meets the same bound — the same piecewise-linear weight field, integrated with the centroid rule
on sub-triangles whose edges all satisfy the paper's criterion (``subdivide``; [inf] uniform
rather than per-edge refinement).  A vertex whose denominator vanishes — one bone only, or no
similar neighbourhood — has no centre; it falls back to the LBS result, which the per-pose
formula below gives exactly with ``p*_i = v_i`` (for one bone every centre gives that bone's
rigid motion; [inf] the same rule for the rare multi-bone vertex without similar triangles).

**Per pose** (the paper's skinning formula): the vertex rotation is the normalised quaternion blend
``q_i = normalise(Σ_j ±w_ij q_j)`` (signs flipped to the hemisphere of the vertex's heaviest
bone, as :mod:`skelbench.methods.dqs` does), ``R_i`` its matrix; the translation is the LBS of
the centre, ``t_i = Σ_j w_ij (R_j p*_i + t_j) − R_i p*_i``; then ``v'_i = R_i v_i + t_i``, evaluated
as ``R_i (v_i − p*_i) + LBS(p*_i)`` in one compiled pass (:func:`cor_kernel`; the numpy
reference is :func:`cor_skin` with ``kernel="numpy"``).

**Acceleration of the precomputation (error-bounded).**  The naive sum is O(n · |t| · B²) —
10¹³ terms at 173K vertices, 346K triangles and 21 bones with heat weights (dense: most vertices
carry ~20 non-zero weights).  The similarity splits over bone pairs P = (j, k):
``Σ_t s(w_i, w̄_t) a_t f_t = Σ_P 2 a b F_P(a, b)`` with ``(a, b) = (w_ij, w_ik)`` and
``F_P(a, b) = Σ_t π_t f_t K(a y_t − b x_t)``, ``(x_t, y_t) = (w̄_tj, w̄_tk)``, ``π_t = a_t x_t y_t``,
``K(u) = exp(−u²/σ²)``, ``f_t ∈ {1, c_t}``.  Each pair is a 2-D-to-2-D Gauss-type sum, evaluated
by Chebyshev interpolation of K (a fast summation in the manner of the black-box FMM):

1. triangles → pseudo-particles: the pair's weight square is cut into cells of width 1/32; the
   triangles of a cell are replaced by weights at the cell's Chebyshev nodes,
   ``w_m = Σ_t ℓ_m(x_t, y_t) π_t f_t`` (:func:`pseudo_particles`, compiled :func:`splat_kernel`) —
   tens of thousands of triangles become a few thousand pseudo-particles per pair;
2. both sides are split into boxes below/above 1/32 in each coordinate (small weights need low
   degrees); per (vertex box, triangle box) K is replaced by its tensor-product interpolant in
   the four variables with degrees from the boxes' extents, which turns F_P into matrix products:
   pseudo-particle moments against the Lagrange basis, a kernel table on the nodes, the basis at
   the vertices.

Error bound (Trefethen, *Approximation Theory and Approximation Practice*, Thm 8.2): K is
entire; on a variable's Bernstein ellipse E_ρ, |K| ≤ exp((c (ρ − 1/ρ)/2)²) with ``c`` = (largest
coefficient of that variable in u) × (box half-width) / σ, so its degree-n interpolant errs by at
most ``E = min_ρ 4 |K|_ρ ρ^−n / (ρ − 1)``; the four-variable interpolant by at most
``E_x + Λ_x E_y + Λ_x Λ_y (E_a + Λ_a E_b)`` (Lebesgue constants ``Λ_n ≤ (2/π) log(n + 1) + 1``),
and with step 1 (cell bound E₁, its Lebesgue constant Λ_c) by ``E₁ + Λ_c² E_big`` per unit of the
box's mass ``Σ π_t``.  Per vertex, the pairs of smallest possible contribution
``2 a b Σ_t π_t`` are skipped while their total stays ≤ tol/2 of the vertex's kernel-free mass
``M_i``.  With ``ε_i`` the sum of these bounds (mass units, ≲ tol · M_i), every centre satisfies
``|p̃*_i − p*_i| ≤ ε_i · diag / D̃_i`` (the exact p* is a convex combination of centroids, so
|c_t − p*| ≤ the bounding-box diagonal); a vertex whose computed denominator ``D̃_i`` does not
exceed ``ε_i`` cannot be certified and falls back.  The per-vertex bounds are returned
(``info["bound_max"]`` relative to the diagonal); :func:`cor_centers_reference` is the naive
O(n·|t|·B²) numpy reference.  Degrees are chosen for a per-variable target of tol/600.

The centres are cached on disk by content hash (mesh, weights, σ, subdivision, tolerance,
algorithm version), written atomically with a checksum and rebuilt when unreadable or corrupt —
as the skeleton cache (:mod:`skelbench.skeleton.skeletal_mesh`) — so every job of a setup pays once.
"""
from __future__ import annotations

import hashlib
import io
import json
import logging
import math
import os
import time
from pathlib import Path

import numpy as np
from numba import njit, prange

from skelbench.atomic import write_bytes_atomic
from skelbench.errors import ConfigError, SkelbenchError
from skelbench.geometry.mesh import Mesh, bbox_diagonal
from skelbench.geometry.rotations import matrix_quaternions, quaternion_matrices, quaternion_matrix_entries
from skelbench.method import Method, Setup
from skelbench.rigging.rig import Pose, forward_kinematics
from skelbench.rigging.skinning import lbs
from skelbench.skeleton.skeletal_mesh import default_cache_dir

log = logging.getLogger(__name__)

#: Bump when the centres computed for the same inputs change: old cache entries are then ignored.
ALGORITHM_VERSION = 1
_BLOCK = 32768  # rows per block of the moment and evaluation products (bounds their memory)


# ---------------------------------------------------------------------------- the similarity
def similarity(Wa: np.ndarray, Wb: np.ndarray, sigma: float = 0.1) -> np.ndarray:
    """The paper's weight similarity ``s(w_a, w_b)`` for every pair of rows, shape (n, m).

    ``Σ_{j≠k} a_j a_k b_j b_k exp(−(a_j b_k − a_k b_j)²/σ²)`` (Le & Hodgins 2016), for
    ``Wa`` (n, B) and ``Wb`` (m, B).  Dense numpy reference: for small inputs only.
    """
    Wa, Wb = np.asarray(Wa, float), np.asarray(Wb, float)
    S = np.zeros((len(Wa), len(Wb)))
    B = Wa.shape[1]
    for j in range(B):
        for k in range(j + 1, B):
            u = np.outer(Wa[:, j], Wb[:, k]) - np.outer(Wa[:, k], Wb[:, j])
            S += 2.0 * np.outer(Wa[:, j] * Wa[:, k], Wb[:, j] * Wb[:, k]) * np.exp(-(u / sigma) ** 2)
    return S


# ---------------------------------------------------------------------------- quadrature
def quadrature(V: np.ndarray, F: np.ndarray, W: np.ndarray, subdivide: float | None = 0.1,
               max_level: int = 5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integration points of the rest surface: ``(areas (m,), centroids (m, 3), weights (m, B))``.

    Each triangle is one point (its area, centroid and the mean of its corners' weights), or —
    when ``subdivide`` is a positive ε and the weights of some edge's ends differ by more than ε
    (Euclidean norm) — the 4^L sub-triangles of its uniform L-fold midpoint refinement, with the
    smallest L (≤ ``max_level``) such that every sub-edge's weight difference is ≤ ε.  The weight
    field is linear on each triangle, so a sub-triangle's mean corner weight is the weight at its
    centroid (the paper's refinement rule, new vertices taking the mean of their edge's weights).
    """
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    W = np.asarray(W, float)
    P0, P1, P2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    W0, W1, W2 = W[F[:, 0]], W[F[:, 1]], W[F[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(P1 - P0, P2 - P0), axis=1)
    if not subdivide:
        return area, (P0 + P1 + P2) / 3.0, (W0 + W1 + W2) / 3.0
    if not subdivide > 0:
        raise ConfigError(f"cor.subdivide must be a positive weight distance or null, got {subdivide!r}")
    d = np.max(np.stack([np.linalg.norm(W1 - W0, axis=1), np.linalg.norm(W2 - W1, axis=1),
                         np.linalg.norm(W0 - W2, axis=1)]), axis=0)
    level = np.zeros(len(F), np.int64)
    big = d > subdivide
    level[big] = np.ceil(np.log2(d[big] / subdivide)).astype(np.int64)
    level = np.minimum(level, max_level)
    A, C, Wq = [], [], []
    for L in np.unique(level):  # a loop over refinement levels (≤ max_level + 1), each vectorised
        sel = np.flatnonzero(level == L)
        l1, l2 = _sub_centroids(int(L))  # barycentric coordinates of the sub-centroids
        l0 = 1.0 - l1 - l2
        A.append(np.repeat(area[sel] / 4.0 ** L, len(l1)))
        C.append((l0[None, :, None] * P0[sel, None] + l1[None, :, None] * P1[sel, None]
                  + l2[None, :, None] * P2[sel, None]).reshape(-1, 3))
        Wq.append((l0[None, :, None] * W0[sel, None] + l1[None, :, None] * W1[sel, None]
                   + l2[None, :, None] * W2[sel, None]).reshape(-1, W.shape[1]))
    return np.concatenate(A), np.concatenate(C), np.concatenate(Wq)


def _sub_centroids(L: int) -> tuple[np.ndarray, np.ndarray]:
    """Barycentric coordinates (λ1, λ2) of the centroids of the 4^L sub-triangles of a uniform
    refinement with N = 2^L segments per edge (N(N+1)/2 upright, N(N−1)/2 inverted)."""
    N = 2 ** L
    i, j = np.meshgrid(np.arange(N), np.arange(N), indexing="ij")
    up = (i + j) <= N - 1
    dn = (i + j) <= N - 2
    l1 = np.concatenate([(3 * i[up] + 1) / (3.0 * N), (3 * i[dn] + 2) / (3.0 * N)])
    l2 = np.concatenate([(3 * j[up] + 1) / (3.0 * N), (3 * j[dn] + 2) / (3.0 * N)])
    return l1, l2


# ---------------------------------------------------------------------------- the centres
def cor_centers_reference(V, F, W, sigma: float = 0.1, subdivide: float | None = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """The naive centres (the paper's sum over all triangles for every vertex), numpy, O(n·|t|·B²).

    Returns ``(centers (n, 3), fallback (n,) bool)``; a vertex with a zero denominator keeps
    ``p* = v``.  The reference of :func:`cor_centers` (small meshes only).
    """
    V = np.asarray(V, float)
    area, C, Wq = quadrature(V, F, W, subdivide)
    S = similarity(W, Wq, sigma) * area[None, :]
    D = S.sum(axis=1)
    fallback = ~(D > 0)
    P = np.array(V)
    P[~fallback] = (S[~fallback] @ C) / D[~fallback, None]
    return P, fallback


def cor_centers(V, F, W, sigma: float = 0.1, subdivide: float | None = 0.1,
                tol: float = 1e-6) -> tuple[np.ndarray, np.ndarray, dict]:
    """The centres of rotation by the error-bounded pairwise Chebyshev summation (module docstring).

    Parameters
    ----------
    V : (n, 3) float64 rest vertices; F : (m, 3) int64 faces; W : (n, B) weights (rows sum to 1).
    sigma : the similarity's width σ (the paper: 0.1).
    subdivide : the paper's refinement threshold ε on edge weight differences (None: off).
    tol : relative budget of the three approximations (kernel interpolation, triangle and pair
        truncation), as a fraction of each vertex's kernel-free mass.

    Returns
    -------
    centers : (n, 3) float64; fallback vertices hold ``v_i``.
    fallback : (n,) bool, the vertices without a (certified) centre.
    info : ``bound`` (n,) the a-posteriori bound ``|p̃* − p*|`` (0 for fallbacks), ``bound_max``
        (relative to the diagonal), ``pairs`` computed, ``quadrature_points``, ``max_degree``.
    """
    V = np.ascontiguousarray(V, float)
    W = np.ascontiguousarray(W, float)
    n, B = W.shape
    if not (sigma > 0 and np.isfinite(sigma)):
        raise ConfigError(f"cor.sigma must be a positive number, got {sigma!r}")
    if not (0 < tol < 1):
        raise ConfigError(f"cor.tolerance must be in (0, 1), got {tol!r}")
    area, C, Wq = quadrature(V, F, W, subdivide)
    origin = V.mean(axis=0)
    C = C - origin  # centred: the moments Σ π c do not cancel large coordinates
    diag = bbox_diagonal(V)
    Mmat = (Wq * area[:, None]).T @ Wq  # M_jk = Σ_t a_t w̄_tj w̄_tk, the pairs' kernel-free masses
    np.fill_diagonal(Mmat, 0.0)
    J, K = np.triu_indices(B, 1)
    keep, err = _kept_pairs(W, Mmat[J, K], J, K, tol / 2.0)
    Mi = np.einsum("ij,jk,ik->i", W, Mmat, W)  # Σ_{j≠k} w_ij w_ik M_jk
    D = np.zeros(n)
    N = np.zeros((n, 3))
    n_pairs, max_deg = 0, 0
    for p in np.flatnonzero(keep.any(axis=0)):  # a loop over bone pairs; everything inside is vectorised
        j, k = J[p], K[p]
        rows = np.flatnonzero(keep[:, p])
        pref = 2.0 * W[rows, j] * W[rows, k]
        vals, e_rows, deg = _pair_sums(W[rows, j], W[rows, k], Wq[:, j], Wq[:, k], area, C, sigma, tol)
        D[rows] += pref * vals[:, 0]
        N[rows] += pref[:, None] * vals[:, 1:]
        err[rows] += pref * e_rows
        n_pairs += 1
        max_deg = max(max_deg, deg)
    ok = (Mi > 0) & (D > err)
    centers = np.array(V)
    centers[ok] = origin + N[ok] / D[ok, None]
    bound = np.zeros(n)
    bound[ok] = err[ok] * diag / D[ok]
    if not np.isfinite(centers).all():
        raise SkelbenchError("CoR: the centres are not finite; the weights or the mesh have NaN/Inf")
    info = {"bound": bound, "bound_max": float(bound.max() / diag) if n else 0.0, "pairs": n_pairs,
            "quadrature_points": int(len(area)), "max_degree": int(max_deg), "fallback": int((~ok).sum())}
    return centers, ~ok, info


def _kept_pairs(W, Mp, J, K, budget):
    """Per vertex, the bone pairs to sum, (n, P) bool, and the bound of the skipped ones (n,).

    Pair p can contribute at most ``cap_ip = 2 w_ij w_ik M_p`` to vertex i's denominator; the
    smallest caps are skipped while their total stays ≤ ``budget`` · M_i (M_i = Σ_p cap_ip)."""
    n = len(W)
    keep = np.zeros((n, len(Mp)), bool)
    skipped = np.zeros(n)
    for s in range(0, n, 8192):  # blocks of vertices bound the (rows, P) temporaries
        cap = 2.0 * W[s:s + 8192, J] * W[s:s + 8192, K] * Mp[None, :]
        order = np.argsort(cap, axis=1, kind="stable")
        cs = np.cumsum(np.take_along_axis(cap, order, axis=1), axis=1)
        nd = (cs <= budget * cs[:, -1:]).sum(axis=1)
        r = np.arange(len(cap))
        skipped[s:s + 8192] = np.where(nd > 0, cs[r, np.maximum(nd - 1, 0)], 0.0)
        rank = np.empty_like(order)
        np.put_along_axis(rank, order, np.arange(cap.shape[1])[None, :].repeat(len(cap), 0), axis=1)
        keep[s:s + 8192] = (rank >= nd[:, None]) & (cap > 0)
    return keep, skipped


#: the triangle side's cells: the pair's weight square is cut into cells of this width, each
#: cell's triangles replaced by pseudo-particles at its Chebyshev nodes (exact moments up to the
#: cell interpolation bound), and the boxes below/above :data:`_SPLIT` in each coordinate get
#: their own interpolation degrees (small weights: low degrees)
_CELL = 1.0 / 32.0
_SPLIT = _CELL


def _boxes(u: np.ndarray, v: np.ndarray) -> list:
    """The points (u, v) grouped by the :data:`_SPLIT` boxes: [(indices, (ulo, uhi), (vlo, vhi))]."""
    code = (u > _SPLIT).astype(np.int64) * 2 + (v > _SPLIT)
    out = []
    for c in np.unique(code):
        idx = np.flatnonzero(code == c)
        out.append((idx, (float(u[idx].min()), float(u[idx].max())), (float(v[idx].min()), float(v[idx].max()))))
    return out


def pseudo_particles(x, y, Q, sigma: float, target: float, kernel: str = "numba"):
    """Replace points (x, y) ∈ [0, 1]² with values Q (m, 4) by pseudo-particles at the Chebyshev
    nodes of the :data:`_CELL` cells they fall in: ``w[c, i, j] = Σ_{t∈c} ℓ_i(x_t) ℓ_j(y_t) Q_t``.

    For any kernel ``K(a y − b x)`` with ``a, b ∈ [0, 1]``, ``Σ_t Q_t K(X_t) = Σ_m w_m K(Y_m)`` up to
    the cell interpolation bound ``E1 · Σ_t |Q_t|`` (module docstring).  Returns the pseudo
    positions ``(xp, yp)``, weights ``wp`` (·, 4), each pseudo-particle's cell, the cells' masses
    ``Σ_t Q_t0`` and ``(E1, Λ_cell²)``.
    """
    n = int(round(1.0 / _CELL))
    c = 0.5 * _CELL / sigma  # coefficient ≤ 1 times the cell half-width, over σ
    deg = _degree(c, target)
    lam = _lebesgue(deg)
    E1 = _cheb_error(deg, c) * (1.0 + lam)
    cx = np.minimum((x / _CELL).astype(np.int64), n - 1)
    cy = np.minimum((y / _CELL).astype(np.int64), n - 1)
    cells, inv = np.unique(cx * n + cy, return_inverse=True)
    nodes = _cheb_nodes(0.0, 1.0, deg)
    xi, eta = x / _CELL - cx, y / _CELL - cy
    if kernel == "numba":
        order = np.argsort(inv, kind="stable")
        starts = np.searchsorted(inv[order], np.arange(len(cells) + 1))
        w = np.zeros((len(cells), len(nodes), len(nodes), 4))
        splat_kernel(xi[order], eta[order], np.ascontiguousarray(Q[order]), starts, nodes, _bary_weights(len(nodes)), w)
    else:
        Lx, Ly = _lagrange(xi, nodes), _lagrange(eta, nodes)
        w = np.zeros((len(cells), len(nodes), len(nodes), 4))
        np.add.at(w, inv, Lx[:, :, None, None] * Ly[:, None, :, None] * Q[:, None, None, :])
    mass = np.bincount(inv, weights=Q[:, 0], minlength=len(cells))
    px, py = cells // n, cells % n
    shape = (len(cells), len(nodes), len(nodes))
    xp = np.broadcast_to((px[:, None, None] + nodes[None, :, None]) * _CELL, shape).reshape(-1)
    yp = np.broadcast_to((py[:, None, None] + nodes[None, None, :]) * _CELL, shape).reshape(-1)
    cell_of = np.repeat(np.arange(len(cells)), len(nodes) ** 2)
    return xp, yp, w.reshape(-1, 4), cell_of, mass, (E1, lam * lam)


def _pair_sums(a, b, x, y, area, C, sigma, tol):
    """One bone pair: ``[F_P(a_i, b_i) for f = 1, c_x, c_y, c_z]`` (nv, 4), each vertex's error
    bound in mass units, and the largest degree used.

    The pair's triangles become pseudo-particles (:func:`pseudo_particles`); both sides are split
    into :func:`_boxes` (the triangle side by cell); for each (vertex box, triangle box) the kernel
    is interpolated with degrees from the two boxes' extents (module docstring)."""
    pi = area * x * y
    t = np.flatnonzero(pi > 0)
    Q = np.concatenate([pi[t, None], pi[t, None] * C[t]], axis=1)  # (m, 4)
    target = tol / 600.0
    xt, yt = x[t], y[t]
    nc = int(round(1.0 / _CELL))
    ncell = len(np.unique(np.minimum((xt / _CELL).astype(np.int64), nc - 1) * nc
                          + np.minimum((yt / _CELL).astype(np.int64), nc - 1)))
    if ncell * (_degree(0.5 * _CELL / sigma, target) + 1) ** 2 < len(t):  # pseudo-particles are fewer
        xp, yp, wp, cell_of, mass, (E1, lam2) = pseudo_particles(xt, yt, Q, sigma, target)
        cx, cy = xp.reshape(len(mass), -1).mean(axis=1), yp.reshape(len(mass), -1).mean(axis=1)  # cell centres
    else:  # the triangles themselves
        xp, yp, wp, cell_of, mass, (E1, lam2) = xt, yt, Q, np.arange(len(t)), Q[:, 0], (0.0, 1.0)
        cx, cy = xt, yt
    tboxes = []
    for cidx, _, _ in _boxes(cx, cy):
        idx = np.flatnonzero(np.isin(cell_of, cidx))
        tboxes.append({"idx": idx, "x": (float(xp[idx].min()), float(xp[idx].max())),
                       "y": (float(yp[idx].min()), float(yp[idx].max())), "mass": float(mass[cidx].sum()), "G": {}})
    X = max(tb["x"][1] for tb in tboxes)
    Y = max(tb["y"][1] for tb in tboxes)
    out = np.empty((len(a), 4))
    e_rows = np.zeros(len(a))
    max_deg = 0
    for vidx, (alo, ahi), (blo, bhi) in _boxes(a, b):
        ha, hb = 0.5 * (ahi - alo), 0.5 * (bhi - blo)
        na, nb = _degree(Y * ha / sigma, target), _degree(X * hb / sigma, target)
        an, bn = _cheb_nodes(alo, ahi, na), _cheb_nodes(blo, bhi, nb)
        T = np.zeros((len(an), len(bn), 4))  # Σ over triangle boxes of F_P at the vertex nodes
        e_box = 0.0
        for tb in tboxes:
            (xlo, xhi), (ylo, yhi) = tb["x"], tb["y"]
            hx, hy = 0.5 * (xhi - xlo), 0.5 * (yhi - ylo)
            cx_, cy_, ca, cb = bhi * hx / sigma, ahi * hy / sigma, yhi * ha / sigma, xhi * hb / sigma
            nx, ny = _degree(cx_, target), _degree(cy_, target)
            max_deg = max(max_deg, na, nb, nx, ny)
            xn, yn = _cheb_nodes(xlo, xhi, nx), _cheb_nodes(ylo, yhi, ny)
            if (nx, ny) not in tb["G"]:
                tb["G"][nx, ny] = _moments(xp[tb["idx"]], yp[tb["idx"]], wp[tb["idx"]], xn, yn)
            G = tb["G"][nx, ny].reshape(len(xn) * len(yn), 4)
            for q in range(len(an)):
                U = an[q] * yn[None, None, :] - bn[:, None, None] * xn[None, :, None]
                T[q] += np.exp(-(U / sigma) ** 2).reshape(len(bn), -1) @ G
            lx, ly, la = _lebesgue(nx), _lebesgue(ny), _lebesgue(na)
            e_big = (_cheb_error(nx, cx_) + lx * _cheb_error(ny, cy_)
                     + lx * ly * (_cheb_error(na, ca) + la * _cheb_error(nb, cb)))
            e_box += (E1 + lam2 * e_big) * tb["mass"]
        T = T.reshape(len(an), len(bn) * 4)
        for s in range(0, len(vidx), _BLOCK):
            r = vidx[s:s + _BLOCK]
            La, Lb = _lagrange(a[r], an), _lagrange(b[r], bn)
            out[r] = np.einsum("ir,irc->ic", Lb, (La @ T).reshape(len(r), len(bn), 4))
        e_rows[vidx] += e_box
    return out, e_rows, max_deg


def _moments(x, y, Q, xn, yn) -> np.ndarray:
    """``G[s, r, c] = Σ_t ℓ_s(x_t) ℓ_r(y_t) Q_tc`` (len(xn), len(yn), 4), blocked over the points."""
    G = np.zeros((len(xn), len(yn) * 4))
    for s in range(0, len(x), _BLOCK):
        Lx = _lagrange(x[s:s + _BLOCK], xn)
        Ly = _lagrange(y[s:s + _BLOCK], yn)
        G += Lx.T @ (Ly[:, :, None] * Q[s:s + _BLOCK, None, :]).reshape(len(Lx), -1)
    return G.reshape(len(xn), len(yn), 4)


def _bary_weights(m: int) -> np.ndarray:
    """Barycentric weights of m second-kind Chebyshev points: (−1)^i, halved at the ends."""
    w = (-1.0) ** np.arange(m)
    if m > 1:
        w[0] *= 0.5
        w[-1] *= 0.5
    return w


def _cheb_nodes(lo: float, hi: float, n: int) -> np.ndarray:
    """The n + 1 Chebyshev points of the second kind on [lo, hi] (one point for n = 0)."""
    if n == 0:
        return np.array([0.5 * (lo + hi)])
    return 0.5 * (lo + hi) + 0.5 * (hi - lo) * np.cos(np.pi * np.arange(n + 1) / n)


def _lagrange(x: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """The Lagrange basis of ``nodes`` (second-kind Chebyshev points) at ``x``, (len(x), len(nodes)),
    by the barycentric formula (stable for these points)."""
    m = len(nodes)
    if m == 1:
        return np.ones((len(x), 1))
    w = _bary_weights(m)
    d = x[:, None] - nodes[None, :]
    hit = d == 0.0
    d[hit] = 1.0
    L = w[None, :] / d
    L /= L.sum(axis=1, keepdims=True)
    rows = hit.any(axis=1)
    L[rows] = hit[rows]
    return L


_RHO = 1.0 + np.geomspace(1e-4, 50.0, 1500)  # the Bernstein ellipses searched (any ρ > 1 gives a valid bound)
_N_MAX = 160
_NS = np.arange(_N_MAX + 1)


def _cheb_error(n: int, c: float) -> float:
    """Bound on the degree-n Chebyshev interpolation error of ``exp(−(u0 + c σ z)²/σ²)`` over
    z ∈ [−1, 1] (any real u0): ``min_ρ 4 exp((c (ρ − 1/ρ)/2)²) ρ^−n / (ρ − 1)``."""
    if c == 0.0:
        return 0.0
    r = _RHO
    logb = math.log(4.0) + (c * (r - 1.0 / r) / 2.0) ** 2 - n * np.log(r) - np.log(r - 1.0)
    return float(np.exp(logb.min()))


def _degree(c: float, target: float) -> int:
    """The smallest degree n ≤ 160 whose :func:`_cheb_error` bound is ≤ ``target`` (160 if none)."""
    if c == 0.0:
        return 0
    r = _RHO
    base = math.log(4.0) + (c * (r - 1.0 / r) / 2.0) ** 2 - np.log(r - 1.0)  # (ρ,)
    best = (base[None, :] - _NS[1:, None] * np.log(r)[None, :]).min(axis=1)  # (n,) minimised over ρ
    ok = np.flatnonzero(best <= math.log(target))
    return int(ok[0] + 1) if len(ok) else _N_MAX


def _lebesgue(n: int) -> float:
    """Upper bound of the Lebesgue constant of n + 1 Chebyshev points: (2/π) log(n + 1) + 1."""
    return 2.0 / math.pi * math.log(n + 1.0) + 1.0


# ---------------------------------------------------------------------------- the disk cache
def _digest(arrays: dict) -> str:
    h = hashlib.sha256()
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(k.encode())
        h.update(str(a.dtype).encode())
        h.update(np.asarray(a.shape, np.int64).tobytes())
        h.update(a.tobytes())
    return h.hexdigest()


def cache_key(mesh: Mesh, W: np.ndarray, params: dict) -> str:
    """Content hash of the mesh, the weights, the parameters and :data:`ALGORITHM_VERSION`."""
    w = hashlib.sha256(np.ascontiguousarray(W, np.float64).tobytes()).hexdigest()
    blob = json.dumps({"mesh": mesh.content_hash, "weights": w, "shape": list(np.shape(W)), "params": params,
                       "version": ALGORITHM_VERSION}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def cache_path(mesh: Mesh, W: np.ndarray, params: dict, cache_dir=None) -> Path:
    """Where the centres of this setup live: ``<cache>/cor/<key>.npz``."""
    cdir = default_cache_dir() if cache_dir is None else Path(cache_dir)
    return cdir / "cor" / f"{cache_key(mesh, W, params)[:40]}.npz"


def _cache_read(path: Path, n: int):
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: np.array(z[k]) for k in ("centers", "fallback", "bound")}
            digest = str(z["digest"])
            info = json.loads(str(z["info"]))
    except Exception as e:  # noqa: BLE001 - any unreadable cache file is rebuilt
        log.warning("CoR cache %s is unreadable (%s); rebuilding it", path, type(e).__name__)
        return None
    if _digest(arrays) != digest or arrays["centers"].shape != (n, 3):
        log.warning("CoR cache %s failed its checksum; rebuilding it", path)
        return None
    return arrays, info


def _cache_write(path: Path, arrays: dict, info: dict) -> None:
    buf = io.BytesIO()
    np.savez(buf, digest=np.array(_digest(arrays)), info=np.array(json.dumps(info)), **arrays)
    write_bytes_atomic(path, buf.getvalue())


def cached_centers(mesh: Mesh, W: np.ndarray, *, sigma: float = 0.1, subdivide: float | None = 0.1,
                   tol: float = 1e-6, cache: bool | str | os.PathLike = True) -> tuple[np.ndarray, np.ndarray, dict]:
    """:func:`cor_centers` of ``mesh`` and ``W``, read from / written to the disk cache.

    ``cache``: ``True`` — :func:`skelbench.skeleton.skeletal_mesh.default_cache_dir`; a path — there;
    ``False`` — computed afresh.  ``info["from_cache"]`` says which happened.
    """
    params = {"sigma": float(sigma), "subdivide": None if not subdivide else float(subdivide), "tol": float(tol)}
    path = cache_path(mesh, W, params, None if cache is True else cache) if cache else None
    if path is not None and path.exists():
        hit = _cache_read(path, mesh.n_vertices)
        if hit is not None:
            arrays, info = hit
            return arrays["centers"], arrays["fallback"], {**info, "bound": arrays["bound"], "from_cache": True}
    t0 = time.perf_counter()
    centers, fallback, info = cor_centers(mesh.V, mesh.F, W, sigma, subdivide, tol)
    info = {**info, "t_centers_s": time.perf_counter() - t0, "from_cache": False}
    if path is not None:
        try:
            _cache_write(path, {"centers": centers, "fallback": fallback, "bound": info["bound"]},
                         {k: v for k, v in info.items() if k not in ("bound", "from_cache")})
        except OSError as e:
            log.warning("could not write the CoR cache %s (%s); continuing without it", path, e)
    return centers, fallback, info


# ---------------------------------------------------------------------------- per pose
def _hemisphere_signs(q: np.ndarray) -> np.ndarray:
    """``S[p, j] = sign(q_j · q_p)`` (0 → +1), (B, B): bone j's sign for a vertex whose heaviest bone is p."""
    S = np.sign(q @ q.T)
    S[S == 0] = 1.0
    return S


def cor_skin(V, W, centers, pivot, R, t, *, kernel: str = "numba") -> np.ndarray:
    """``v'_i = R_i (v_i − p*_i) + Σ_j w_ij (R_j p*_i + t_j)`` with ``R_i`` the matrix of the
    normalised sign-aligned quaternion blend (Le & Hodgins 2016, Algorithm 1).

    Parameters
    ----------
    V, centers : (n, 3) float64; W : (n, B) weights; pivot : (n,) int64, each vertex's heaviest bone
    (the hemisphere of its blend); R : (B, 3, 3), t : (B, 3) bone transforms;
    kernel : ``numba`` (:func:`cor_kernel`) or ``numpy`` (the reference).

    Returns
    -------
    (n, 3) float64.
    """
    q = matrix_quaternions(R)
    S = _hemisphere_signs(q)
    if kernel == "numba":
        out = np.empty((len(V), 3))
        cor_kernel(np.ascontiguousarray(V), np.ascontiguousarray(W), np.ascontiguousarray(centers),
                   np.ascontiguousarray(pivot), np.ascontiguousarray(q), S, np.ascontiguousarray(R),
                   np.ascontiguousarray(t), out)
        return out
    if kernel != "numpy":
        raise SkelbenchError(f"unknown CoR kernel {kernel!r}; use 'numba' or 'numpy'")
    qb = (W * S[pivot]) @ q
    Ri = quaternion_matrices(qb)
    return np.einsum("nij,nj->ni", Ri, V - centers) + lbs(centers, W, R, t, kernel="numpy")


class CoR(Method):
    """Optimized centres of rotation skinning (Le & Hodgins 2016) with the setup's ``W_mesh``.

    Parameters
    ----------
    sigma : float
        The similarity's width σ (the paper: 0.1).
    subdivide : float or None
        The paper's refinement threshold ε on the weight difference across an edge (0.1); None: off.
    tolerance : float
        Relative budget of the accelerated precomputation (module docstring); the centres'
        a-posteriori bound is in the state's ``info``.
    cache : bool
        Keep the centres in the disk cache (keyed by the mesh, weights and these parameters).
    kernel : {"numba", "numpy"}
        The per-pose pass: compiled, or the numpy reference.
    """

    def __init__(self, sigma: float = 0.1, subdivide: float | None = 0.1, tolerance: float = 1e-6,
                 cache: bool = True, kernel: str = "numba"):
        try:
            self.sigma = float(sigma)
            self.subdivide = None if subdivide in (None, 0, False) else float(subdivide)
            self.tolerance = float(tolerance)
        except (TypeError, ValueError):
            raise ConfigError(f"cor: sigma, subdivide and tolerance must be numbers, got {sigma!r}, {subdivide!r}, "
                              f"{tolerance!r}") from None
        if not (self.sigma > 0 and np.isfinite(self.sigma)):
            raise ConfigError(f"cor.sigma must be a positive number, got {sigma!r}")
        if self.subdivide is not None and not self.subdivide > 0:
            raise ConfigError(f"cor.subdivide must be a positive weight distance or null, got {subdivide!r}")
        if not 0 < self.tolerance < 1:
            raise ConfigError(f"cor.tolerance must be in (0, 1), got {tolerance!r}")
        if kernel not in ("numba", "numpy"):
            raise ConfigError(f"cor.kernel must be 'numba' or 'numpy', got {kernel!r}")
        self.cache, self.kernel = bool(cache), kernel

    def precompute(self, setup: Setup):
        W = np.ascontiguousarray(setup.W_mesh, dtype=np.float64)
        centers, fallback, info = cached_centers(setup.mesh, W, sigma=self.sigma, subdivide=self.subdivide,
                                                 tol=self.tolerance, cache=self.cache)
        return {"rig": setup.rig, "V": setup.mesh.V, "W": W, "centers": centers, "fallback": fallback,
                "pivot": W.argmax(axis=1).astype(np.int64), "info": {k: v for k, v in info.items() if k != "bound"}}

    def deform(self, state, pose: Pose) -> np.ndarray:
        R, t = forward_kinematics(state["rig"], pose)
        return cor_skin(state["V"], state["W"], state["centers"], state["pivot"], R, t, kernel=self.kernel)


# ---------------------------------------------------------------------------- compiled kernels (numba)
@njit(cache=True, fastmath=False, parallel=True)
def cor_kernel(V, W, C, pivot, q, S, R, t, out):
    """Per vertex: the sign-aligned quaternion blend, its rotation about the centre, plus the LBS
    of the centre — :func:`cor_skin`'s formula in one pass over the weights (zero weights skipped)."""
    B = W.shape[1]
    for i in prange(V.shape[0]):
        p = pivot[i]
        c0, c1, c2 = C[i, 0], C[i, 1], C[i, 2]
        qw = qx = qy = qz = 0.0
        y0 = y1 = y2 = 0.0
        for b in range(B):
            w = W[i, b]
            if w == 0.0:
                continue
            ws = w * S[p, b]
            qw += ws * q[b, 0]
            qx += ws * q[b, 1]
            qy += ws * q[b, 2]
            qz += ws * q[b, 3]
            y0 += w * (R[b, 0, 0] * c0 + R[b, 0, 1] * c1 + R[b, 0, 2] * c2 + t[b, 0])
            y1 += w * (R[b, 1, 0] * c0 + R[b, 1, 1] * c1 + R[b, 1, 2] * c2 + t[b, 1])
            y2 += w * (R[b, 2, 0] * c0 + R[b, 2, 1] * c1 + R[b, 2, 2] * c2 + t[b, 2])
        nq = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw / nq, qx / nq, qy / nq, qz / nq
        d0, d1, d2 = V[i, 0] - c0, V[i, 1] - c1, V[i, 2] - c2
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = quaternion_matrix_entries(qw, qx, qy, qz)
        out[i, 0] = r00 * d0 + r01 * d1 + r02 * d2 + y0
        out[i, 1] = r10 * d0 + r11 * d1 + r12 * d2 + y1
        out[i, 2] = r20 * d0 + r21 * d1 + r22 * d2 + y2


@njit(cache=True, parallel=True)
def splat_kernel(xi, eta, Q, starts, nodes, bw, out):
    """``out[c, i, j, :] += ℓ_i(ξ_t) ℓ_j(η_t) Q_t`` for the points t of cell c (``starts[c]:starts[c+1]``
    of the cell-sorted arrays), ℓ the barycentric Lagrange basis of ``nodes`` on [0, 1] — the
    compiled :func:`pseudo_particles` (``kernel="numpy"`` is the reference); parallel over cells."""
    m = nodes.shape[0]
    for c in prange(starts.shape[0] - 1):
        lx = np.empty(m)
        ly = np.empty(m)
        for t in range(starts[c], starts[c + 1]):
            _bary(xi[t], nodes, bw, lx)
            _bary(eta[t], nodes, bw, ly)
            for i in range(m):
                for j in range(m):
                    w = lx[i] * ly[j]
                    for k in range(4):
                        out[c, i, j, k] += w * Q[t, k]


@njit(cache=True)
def _bary(x, nodes, bw, out):
    """The Lagrange basis of ``nodes`` at ``x`` into ``out`` (barycentric formula; exact at a node)."""
    s = 0.0
    for i in range(nodes.shape[0]):
        d = x - nodes[i]
        if d == 0.0:
            for k in range(nodes.shape[0]):
                out[k] = 0.0
            out[i] = 1.0
            return
        out[i] = bw[i] / d
        s += out[i]
    for i in range(nodes.shape[0]):
        out[i] /= s
