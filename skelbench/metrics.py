"""Metrics of a deformed mesh against its deformed skeletal mesh (paper §4 and Fig. 13; SPEC §1.7).

* :func:`union_f` — the exact union-of-balls function ``f(z) = min_j (|z − c_j| − R_j)`` (eq. 6).
* :func:`epsilon` — ``ε = Σ_i |f(x_i)|`` over the vertices (Fig. 13's error, with absolute values:
  SPEC §1.7 gives the argument); :func:`epsilon_stats` adds the signed sum, the mean, the max
  and ε over the bounding-box diagonal.
* :func:`self_intersections` — intersecting face pairs (libigl's exact predicates).
* :func:`thickness_error`, :func:`volume`, :func:`volume_change`, :func:`detail_error`.

Every function is pure, takes plain arrays and never returns NaN: bad input raises
:class:`~skelbench.errors.SkelbenchError`.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from . import threads
from .errors import SkelbenchError
from .laplacian import cotan_laplacian
from .mesh import bbox_diagonal, signed_volume


# ---------------------------------------------------------------------------- input checks
def _points(name: str, a) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise SkelbenchError(f"{name} must have shape (n, 3), got {a.shape}")
    if not np.isfinite(a).all():
        raise SkelbenchError(f"{name} has NaN/Inf entries (first row {int(np.flatnonzero(~np.isfinite(a).all(1))[0])})")
    return a


def _balls(centers, radii) -> tuple[np.ndarray, np.ndarray]:
    c = _points("centers", centers)
    r = np.ascontiguousarray(radii, dtype=np.float64).reshape(-1)
    if r.shape != (len(c),):
        raise SkelbenchError(f"radii must have shape ({len(c)},), got {np.shape(radii)}")
    if not np.isfinite(r).all() or (r < 0).any():
        raise SkelbenchError("radii must be finite and >= 0")
    if len(c) == 0:
        raise SkelbenchError("the union of balls is empty (no centers)")
    return c, r


# ---------------------------------------------------------------------------- union of balls
def _bucket_edges(r: np.ndarray, ratio: float) -> np.ndarray:
    """Upper radius of each radius bucket: r_max, r_max/ratio, ... down to 1e-3·r_max."""
    rmax = float(r.max())
    if rmax <= 0:
        return np.array([0.0])
    k = int(np.ceil(np.log(1e3) / np.log(ratio)))
    return rmax / ratio ** np.arange(k + 1)


def union_f(points, centers, radii, *, kernel: str = "numba", return_index: bool = False):
    """The union-of-balls function of eq. (6), computed exactly.

    ``f(z) = min_j (|z − c_j| − R_j)``: negative inside the union of the balls ``B(c_j, R_j)``,
    zero on its boundary (eq. 7).

    Parameters
    ----------
    points : (q, 3) float64 query points z.
    centers : (n, 3) float64 ball centres; radii : (n,) float64 ≥ 0.
    kernel : ``"numba"`` (default: branch and bound over a tree of the balls, :mod:`skelbench.kernels`)
        or ``"numpy"`` (radius-bucketed kd-trees, the reference); both exact, tested equal.

    Returns
    -------
    f : (q,) float64
    index : (q,) int64, only with ``return_index`` — the minimising ball of each point.

    Notes
    -----
    A tree node is skipped when the distance from z to the box of its centres minus its largest
    radius is not below the best value found: no ball in it can be closer.  Queries run in the
    tree's spatial order (for the mesh vertices: the order of their own balls, which also give
    the first bound), in parallel.
    """
    if kernel == "numpy":
        return _union_f_buckets(points, centers, radii, return_index=return_index)
    if kernel != "numba":
        raise SkelbenchError(f"unknown union_f kernel {kernel!r}; use 'numba' or 'numpy'")
    from .kernels import _build_ball_tree, union_f_kernel

    Z = _points("points", points)
    c, r = _balls(centers, radii)
    q = len(Z)
    if q == 0:
        return (np.zeros(0), np.zeros(0, np.int64)) if return_index else np.zeros(0)
    tree = _build_ball_tree(c, r, 16)
    if q == len(c):  # the mesh vertices: ball i bounds point i, and the balls' order is spatial
        init, init_arg = np.linalg.norm(Z - c, axis=1) - r, np.arange(q)
        rank = np.empty(len(c), np.int64)
        rank[tree[0]] = np.arange(len(c))
        order = np.argsort(rank, kind="stable")
    else:
        init, init_arg = np.full(q, np.inf), np.zeros(q, np.int64)
        cell = np.floor((Z - Z.min(0)) / (np.ptp(Z, axis=0).max() / 32 + 1e-300)).astype(np.int64)
        order = np.argsort((cell[:, 0] * 33 + cell[:, 1]) * 33 + cell[:, 2], kind="stable")
    f, arg = np.empty(q), np.empty(q, np.int64)
    union_f_kernel(np.ascontiguousarray(Z[order]), c, r, *tree, init[order], init_arg[order], f, arg)
    out, out_arg = np.empty(q), np.empty(q, np.int64)
    out[order], out_arg[order] = f, arg
    return (out, out_arg) if return_index else out


def _union_f_buckets(points, centers, radii, *, ratio: float = 1.5, k0: int = 8, return_index: bool = False):
    """The numpy reference of :func:`union_f`.

    The balls are split into buckets of radius ``(r_b/ratio, r_b]``; in bucket ``b`` the ``K``
    nearest centres of ``z`` are searched, and every other centre of the bucket is at least
    ``d_K`` away, so its value is ``≥ d_K − r_b``.  ``K`` doubles for the points where that bound
    does not yet exceed the best value found.  No approximation is made: the result equals the
    brute-force minimum (tested).
    """
    Z = _points("points", points)
    c, r = _balls(centers, radii)
    best = np.full(len(Z), np.inf)
    arg = np.zeros(len(Z), np.int64)
    if len(Z) == 0:
        return (best, arg) if return_index else best
    if len(Z) == len(c):
        # ball i is a candidate of point i: a tight first bound when points are the mesh vertices
        best = np.linalg.norm(Z - c, axis=1) - r
        arg = np.arange(len(Z))
    edges = _bucket_edges(r, ratio)
    bucket = np.clip(np.searchsorted(-edges, -r, side="right") - 1, 0, len(edges) - 1)
    for b in np.unique(bucket):
        idx = np.flatnonzero(bucket == b)
        rb = float(r[idx].max())
        tree = cKDTree(c[idx])
        todo = np.arange(len(Z))
        K = min(k0, len(idx))
        while todo.size:
            d, j = tree.query(Z[todo], k=K, workers=threads.workers())
            d, j = d.reshape(len(todo), K), j.reshape(len(todo), K)
            vals = d - r[idx][j]
            a = vals.argmin(axis=1)
            val = vals[np.arange(len(todo)), a]
            better = val < best[todo]
            best[todo[better]] = val[better]
            arg[todo[better]] = idx[j[better, a[better]]]
            if K == len(idx):
                break
            todo = todo[best[todo] > d[:, -1] - rb]
            K = min(2 * K, len(idx))
    return (best, arg) if return_index else best


def epsilon(points, centers, radii) -> float:
    """ε = Σ_i |f(x_i)| (Fig. 13's approximation error, SPEC §1.7)."""
    return float(np.abs(union_f(points, centers, radii)).sum())


def epsilon_stats(points, centers, radii, *, scale: float | None = None) -> dict:
    """ε and its companions.

    Returns a dict with ``eps`` (Σ|f|), ``eps_signed`` (Σf), ``eps_mean`` (mean |f|),
    ``eps_max`` (max |f|) and ``eps_rel`` (ε / ``scale``; ``scale`` defaults to the bounding-box
    diagonal of ``points`` in their principal axes, :func:`skelbench.mesh.bbox_diagonal`, so ε is
    comparable across model sizes and unchanged by rigid motions).
    """
    f = union_f(points, centers, radii)
    if scale is None:
        scale = bbox_diagonal(points) if len(f) else 1.0
    return epsilon_of(f, scale)


def epsilon_of(f: np.ndarray, scale: float) -> dict:
    """The dict of :func:`epsilon_stats` from values ``f`` (q,) of eq. (6) already computed."""
    f = np.asarray(f, dtype=np.float64)
    if not (scale > 0):
        raise SkelbenchError(f"scale must be > 0, got {scale}")
    a = np.abs(f)
    return {
        "eps": float(a.sum()),
        "eps_signed": float(f.sum()),
        "eps_mean": float(a.mean()),
        "eps_max": float(a.max()),
        "eps_rel": float(a.sum() / scale),
    }


# ---------------------------------------------------------------------------- self-intersections
def self_intersection_pairs(V, F) -> np.ndarray:
    """Intersecting face pairs, shape (k, 2) int64, each row sorted, rows sorted.

    libigl's ``find_self_intersections`` (AABB tree, exact predicates).  Faces that share an edge
    or a vertex count only when they intersect beyond what they share (a fold).
    """
    import igl.predicates

    V = _points("V", V)
    F = np.ascontiguousarray(F, dtype=np.int64)
    if F.ndim != 2 or F.shape[1] != 3 or (F.size and (F.min() < 0 or F.max() >= len(V))):
        raise SkelbenchError("F must be (m, 3) indices into V")
    if len(F) == 0:
        return np.zeros((0, 2), np.int64)
    _, IF, _ = igl.predicates.find_self_intersections(V, F)
    IF = np.sort(np.asarray(IF, dtype=np.int64).reshape(-1, 2), axis=1)
    return np.unique(IF, axis=0) if len(IF) else IF


def self_intersections(V, F) -> int:
    """The number of intersecting face pairs (see :func:`self_intersection_pairs`)."""
    return int(len(self_intersection_pairs(V, F)))


def self_intersection_report(V, F, rest_pairs: np.ndarray | None = None) -> dict:
    """Pairs, faces involved and — given the rest pose's pairs — the new pairs.

    Returns ``{"self_intersections": int, "self_intersection_faces": int,
    "self_intersections_new": int}`` (the last equals the first when ``rest_pairs`` is None).
    """
    P = self_intersection_pairs(V, F)
    new = len(P)
    if rest_pairs is not None and len(P):
        R = np.asarray(rest_pairs, dtype=np.int64).reshape(-1, 2)
        if len(R):
            m = int(max(P.max(), R.max())) + 1
            new = int(np.isin(P[:, 0] * m + P[:, 1], np.sort(R, axis=1) @ np.array([m, 1]), invert=True).sum())
    return {
        "self_intersections": int(len(P)),
        "self_intersection_faces": int(len(np.unique(P))) if len(P) else 0,
        "self_intersections_new": int(new),
    }


# ---------------------------------------------------------------------------- thickness, volume, detail
def thickness_error(points, centers, radii, *, scale: float | None = None) -> dict:
    """Distance of each vertex to its *own* (deformed) ball surface, ``| |x_i − s_i| − R_i |``.

    The paper's claim is thickness preservation: a vertex should stay on its own medial sphere.
    Returns ``thickness_mean``, ``thickness_max`` and ``thickness_rel`` (mean / ``scale``,
    default the bbox diagonal of ``points``).
    """
    X = _points("points", points)
    c, r = _balls(centers, radii)
    if len(c) != len(X):
        raise SkelbenchError(f"thickness needs one ball per vertex: {len(X)} points, {len(c)} balls")
    e = np.abs(np.linalg.norm(X - c, axis=1) - r)
    if scale is None:
        scale = bbox_diagonal(X)
    return {"thickness_mean": float(e.mean()), "thickness_max": float(e.max()), "thickness_rel": float(e.mean() / scale)}


def volume(V, F) -> float:
    """Enclosed volume of a closed mesh (divergence theorem; ``igl.volume`` is for tets)."""
    return signed_volume(_points("V", V), np.asarray(F, dtype=np.int64))


def volume_change(V_rest, V_def, F) -> float:
    """Relative volume change ``(vol(V_def) − vol(V_rest)) / vol(V_rest)``."""
    v0 = volume(V_rest, F)
    if not v0 > 0:
        raise SkelbenchError(f"the rest mesh must enclose a positive volume, got {v0}")
    return (volume(V_def, F) - v0) / v0


def _first_fundamental_forms(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Per-face first fundamental forms (m, 2, 2) in the edge basis ``(v1 − v0, v2 − v0)``."""
    E = np.stack([V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]], axis=1)  # (m, 2, 3)
    return np.einsum("mid,mjd->mij", E, E)


def area_distortion(V_rest, V_def, F) -> float:
    """Area distortion ``Σ_f |A^d_f − A_f| / Σ_f A_f`` (the area-weighted mean of |A^d/A − 1|).

    Well defined on a skeletal mesh, whose zero-area triangles weigh nothing; 0 for any rigid
    motion and for any area-preserving (e.g. bending) deformation (paper §5, Appendix A).
    """
    V0, V1, F = _pair("area_distortion", V_rest, V_def, F)
    A0 = 0.5 * np.linalg.norm(np.cross(V0[F[:, 1]] - V0[F[:, 0]], V0[F[:, 2]] - V0[F[:, 0]]), axis=1)
    A1 = 0.5 * np.linalg.norm(np.cross(V1[F[:, 1]] - V1[F[:, 0]], V1[F[:, 2]] - V1[F[:, 0]]), axis=1)
    total = A0.sum()
    if not total > 0:
        raise SkelbenchError("area_distortion: the rest mesh has zero area")
    return float(np.abs(A1 - A0).sum() / total)


def metric_distortion(V_rest, V_def, F, *, min_area: float = 1e-12) -> float:
    """First-fundamental-form distortion: the area-weighted mean over faces of ``‖G⁻½ G^d G⁻½ − I‖_F``.

    ``G``, ``G^d`` (2×2) are a face's first fundamental forms at rest and deformed (so the norm
    is that of the Green strain times 2, ``√((σ₁² − 1)² + (σ₂² − 1)²)`` for the singular values σ
    of the face's deformation).  0 exactly for isometric (bending) deformations, which the paper's
    §5 asks of the skeletal mesh.  Faces whose rest area is below ``min_area`` × the mean (a
    skeletal mesh's degenerate triangles) carry no weight and are skipped.
    """
    V0, V1, F = _pair("metric_distortion", V_rest, V_def, F)
    G0, G1 = _first_fundamental_forms(V0, F), _first_fundamental_forms(V1, F)
    det0 = G0[:, 0, 0] * G0[:, 1, 1] - G0[:, 0, 1] ** 2
    A0 = 0.5 * np.sqrt(np.maximum(det0, 0.0))
    if not A0.sum() > 0:
        raise SkelbenchError("metric_distortion: the rest mesh has zero area")
    keep = A0 > min_area * A0.mean()
    G0, G1, A0 = G0[keep], G1[keep], A0[keep]
    # S − I = L⁻¹ (G^d − G) L⁻ᵀ with G = L Lᵀ (2×2 Cholesky): the difference first, so a rigid motion gives ~1e-16
    l11 = np.sqrt(G0[:, 0, 0])
    l21 = G0[:, 0, 1] / l11
    l22 = np.sqrt(np.maximum(G0[:, 1, 1] - l21 ** 2, 1e-300))
    Linv = np.zeros_like(G0)
    Linv[:, 0, 0], Linv[:, 1, 1], Linv[:, 1, 0] = 1 / l11, 1 / l22, -l21 / (l11 * l22)
    D = Linv @ (G1 - G0) @ np.transpose(Linv, (0, 2, 1))
    d = np.linalg.norm(D, axis=(1, 2))
    return float((A0 * d).sum() / A0.sum())


def _pair(what: str, V_rest, V_def, F):
    V0, V1 = _points("V_rest", V_rest), _points("V_def", V_def)
    if V0.shape != V1.shape:
        raise SkelbenchError(f"{what}: rest and deformed vertices differ in shape: {V0.shape} vs {V1.shape}")
    F = np.asarray(F, dtype=np.int64)
    if F.ndim != 2 or F.shape[1] != 3 or (F.size and (F.min() < 0 or F.max() >= len(V0))):
        raise SkelbenchError(f"{what}: faces must be (m, 3) indices into {len(V0)} vertices")
    return V0, V1, F


def _fit_rotations(V0: np.ndarray, V1: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Per-vertex best rotation of the 1-ring edges (the ARAP local step, uniform weights), (n, 3, 3)."""
    E = F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    i, j = E[:, 0], E[:, 1]
    e0, e1 = V0[j] - V0[i], V1[j] - V1[i]
    outer = np.einsum("ka,kb->kab", e0, e1).reshape(-1, 9)
    n = len(V0)
    C = np.stack([np.bincount(i, weights=outer[:, k], minlength=n) for k in range(9)], axis=1).reshape(n, 3, 3)
    U, _, Vt = np.linalg.svd(C)
    R = np.einsum("nji,nkj->nik", Vt, U)  # V Uᵀ
    flip = np.linalg.det(R) < 0
    if flip.any():
        U[flip, :, 2] *= -1
        R[flip] = np.einsum("nji,nkj->nik", Vt[flip], U[flip])
    return R


def detail_error(V_rest, V_def, F) -> float:
    """Relative differential-coordinate error ``Σ_i |δ^d_i − R_i δ_i| / Σ_i |δ_i|``.

    ``δ = L x`` are the cotan differential coordinates of the rest mesh, ``δ^d`` those of the
    deformed mesh and ``R_i`` the best rotation of vertex i's 1-ring.  0 for any rigid motion;
    it measures how well fine detail survives the deformation (SPEC §1.7's caution: ε alone
    does not see detail).
    """
    V0, V1 = _points("V_rest", V_rest), _points("V_def", V_def)
    F = np.ascontiguousarray(F, dtype=np.int64)
    if V0.shape != V1.shape:
        raise SkelbenchError(f"rest and deformed vertices differ in shape: {V0.shape} vs {V1.shape}")
    L = cotan_laplacian(V0, F)
    d0, d1 = L @ V0, L @ V1
    R = _fit_rotations(V0, V1, F)
    num = np.linalg.norm(d1 - np.einsum("nab,nb->na", R, d0), axis=1).sum()
    den = np.linalg.norm(d0, axis=1).sum()
    return float(num / den) if den > 0 else 0.0
