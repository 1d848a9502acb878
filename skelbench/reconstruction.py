"""Variational mesh reconstruction from a deformed skeletal mesh (paper §3, eqs. 2–5; SPEC §1.4–1.5).

For every triangle T = (i, j, k) the skeletal frames ``B0 = [v | t1 | t2]`` of S and ``Bd`` of S^d
(``t1 = (s_j − s_i)/|·|``, ``t2 = (s_k − s_i)/|·|``, ``v = t1 × t2``, not normalised, as printed)
give the local map ``M_T = Bd B0⁻¹``.  Each corner c ∈ {i, j, k} gets a fragment vertex
(eq. 3)::

    n^d_{c,T} = M_T (x_c − s_c) / |M_T (x_c − s_c)|,      x^F_{c,T} = s^d_c + R_c n^d_{c,T}

and the fragments are stitched by one sparse SPD solve ``(I + L) x^d = ỹ`` (eq. 5) with

    ỹ_i = Σ_{T∋i} [ w1 (x^F_{i,T} − x^F_{j,T}) + w2 (x^F_{i,T} − x^F_{k,T}) + x^F_{i,T} / N_i ],

``w1`` the cotangent of M's angle at k, ``w2`` at j, ``N_i`` the number of triangles at i.
``I + L`` depends only on M: it is factorised once in :func:`precompute` and reused for every
pose and every evolution step (:mod:`skelbench.evolution`).

Degenerate skeletal triangles (SPEC §1.4 pitfall: coincident poles at the rim of a sheet; about 2%
on the ellipsoid) — an edge shorter than ``1e-9`` × the bbox diagonal or ``|t1 × t2| < 1e-6``
(in S or in S^d) — have no frame.  Their ``M_T`` is the mean of the maps of their valid
edge-neighbours, spread outward ring by ring, and the mean of all valid maps for any left over
[inf].  The fallback keeps the invariants exact: S^d = S gives M = I, a rigid motion Q gives Q,
a uniform scaling gives I.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .errors import SkelbenchError
from .laplacian import Factor, factorize, stitch_matrix
from .mesh import Mesh
from .skeleton import SkeletalMesh

log = logging.getLogger(__name__)


def corner_cotangents(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Cotangent of the angle at each corner of each face, (m, 3)."""
    cots = np.empty(F.shape)
    for c in range(3):  # three corners, vectorised over faces
        i, j, k = F[:, c], F[:, (c + 1) % 3], F[:, (c + 2) % 3]
        u, v = V[j] - V[i], V[k] - V[i]
        cots[:, c] = np.einsum("ij,ij->i", u, v) / np.linalg.norm(np.cross(u, v), axis=1)
    return cots


def triangle_frames(S: np.ndarray, F: np.ndarray, *, min_edge: float, min_sine: float = 1e-6):
    """Frames ``[v | t1 | t2]`` (m, 3, 3) of the skeletal triangles and a validity mask (m,)."""
    e1, e2 = S[F[:, 1]] - S[F[:, 0]], S[F[:, 2]] - S[F[:, 0]]
    l1, l2 = np.linalg.norm(e1, axis=1), np.linalg.norm(e2, axis=1)
    l3 = np.linalg.norm(S[F[:, 2]] - S[F[:, 1]], axis=1)
    ok = (l1 > min_edge) & (l2 > min_edge) & (l3 > min_edge)
    t1 = np.divide(e1, l1[:, None], out=np.zeros_like(e1), where=ok[:, None])
    t2 = np.divide(e2, l2[:, None], out=np.zeros_like(e2), where=ok[:, None])
    v = np.cross(t1, t2)
    ok &= np.linalg.norm(v, axis=1) > min_sine
    return np.stack([v, t1, t2], axis=2), ok


def face_adjacency(F: np.ndarray) -> sp.csr_matrix:
    """0/1 matrix (m, m) of faces sharing an edge."""
    m = len(F)
    E = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    fid = np.repeat(np.arange(m), 3)
    order = np.lexsort((E[:, 1], E[:, 0]))
    E, fid = E[order], fid[order]
    same = (E[1:] == E[:-1]).all(axis=1)
    a, b = fid[:-1][same], fid[1:][same]
    A = sp.coo_matrix((np.ones(len(a)), (a, b)), shape=(m, m))
    return (A + A.T).tocsr()


def triangle_maps(S0: np.ndarray, Sd: np.ndarray, F: np.ndarray, *, min_edge: float,
                  adjacency: sp.csr_matrix | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``M_T = Bd B0⁻¹`` per triangle (m, 3, 3) and the mask of triangles that had no frame."""
    B0, ok0 = triangle_frames(S0, F, min_edge=min_edge)
    Bd, okd = triangle_frames(Sd, F, min_edge=min_edge)
    ok = ok0 & okd
    M = np.repeat(np.eye(3)[None], len(F), axis=0)
    if ok.any():
        M[ok] = Bd[ok] @ np.linalg.inv(B0[ok])
    else:
        raise SkelbenchError("no skeletal triangle has a frame: the skeletal mesh is degenerate everywhere")
    bad = ~ok
    if bad.any():
        A = adjacency if adjacency is not None else face_adjacency(F)
        known = ok.copy()
        flat = M.reshape(-1, 9)
        for _ in range(32):  # ring by ring outward from the valid triangles
            todo = ~known
            if not todo.any():
                break
            cnt = A @ known.astype(float)
            acc = A @ (flat * known[:, None])
            fill = todo & (cnt > 0)
            if not fill.any():
                break
            flat[fill] = acc[fill] / cnt[fill, None]
            known |= fill
        if not known.all():
            flat[~known] = flat[ok].mean(axis=0)
        M = flat.reshape(-1, 3, 3)
    return M, bad


def fragments(X: np.ndarray, S0: np.ndarray, Sd: np.ndarray, R: np.ndarray, F: np.ndarray, M: np.ndarray,
              N0: np.ndarray) -> np.ndarray:
    """Fragment vertices ``x^F_{c,T}`` of eq. (3), shape (m, 3 corners, 3).

    ``N0`` (n, 3) are the unit radial directions ``(x − s)/R`` (the mesh normal where R = 0).
    """
    D = N0[F]  # (m, 3, 3): corner directions
    nd = np.einsum("mab,mcb->mca", M, D)
    norm = np.linalg.norm(nd, axis=2, keepdims=True)
    nd = np.divide(nd, norm, out=D.copy(), where=norm > 0)
    return Sd[F] + R[F][..., None] * nd


def stitch_rhs(XF: np.ndarray, F: np.ndarray, cot: np.ndarray, n: int) -> np.ndarray:
    """``ỹ`` of eq. (5) from the fragments (m, 3, 3), shape (n, 3)."""
    Ni = np.bincount(F.ravel(), minlength=n).astype(float)
    Y = np.zeros((n, 3))
    for c in range(3):  # corner c of every face is vertex i; j, k follow it
        i = F[:, c]
        xi, xj, xk = XF[:, c], XF[:, (c + 1) % 3], XF[:, (c + 2) % 3]
        w1, w2 = cot[:, (c + 2) % 3], cot[:, (c + 1) % 3]
        contrib = w1[:, None] * (xi - xj) + w2[:, None] * (xi - xk) + xi / Ni[i][:, None]
        for d in range(3):
            Y[:, d] += np.bincount(i, weights=contrib[:, d], minlength=n)
    return Y


@dataclass(frozen=True, eq=False)
class Precomputed:
    """What eq. (5) needs that does not depend on the pose: cotangents, the factor of I + L."""

    mesh: Mesh
    skel: SkeletalMesh
    cot: np.ndarray  # (m, 3)
    factor: Factor
    adjacency: sp.csr_matrix
    min_edge: float


def precompute(mesh: Mesh, skel: SkeletalMesh, *, backend: str = "auto") -> Precomputed:
    """Cotangents of M, face adjacency and the Cholesky factor of ``I + L`` (done once)."""
    if skel.n_vertices != mesh.n_vertices or not np.array_equal(skel.faces, mesh.F):
        raise SkelbenchError("the skeletal mesh must have the mesh's vertices and faces (extract it from this mesh)")
    cot = corner_cotangents(mesh.V, mesh.F)
    if not np.isfinite(cot).all():
        raise SkelbenchError("the mesh has zero-area faces (cotangents are infinite); validate it first")
    factor = factorize(stitch_matrix(mesh.V, mesh.F), backend=backend)
    return Precomputed(mesh, skel, cot, factor, face_adjacency(mesh.F), 1e-9 * mesh.bbox_diagonal)


def reconstruct(pre: Precomputed, Sd: np.ndarray, *, return_fragments: bool = False):
    """The deformed mesh ``x^d`` (n, 3) for the deformed skeletal vertices ``Sd`` (n, 3) (eq. 5).

    With ``return_fragments`` also returns ``(x^F (m, 3, 3), degenerate mask (m,))``.
    """
    Sd = np.asarray(Sd, dtype=np.float64)
    if Sd.shape != pre.skel.centers.shape or not np.isfinite(Sd).all():
        raise SkelbenchError(f"deformed skeletal vertices must be finite with shape {pre.skel.centers.shape}")
    M, bad = triangle_maps(pre.skel.centers, Sd, pre.mesh.F, min_edge=pre.min_edge, adjacency=pre.adjacency)
    XF = fragments(pre.mesh.V, pre.skel.centers, Sd, pre.skel.radii, pre.mesh.F, M, pre.skel.normals)
    Y = stitch_rhs(XF, pre.mesh.F, pre.cot, pre.mesh.n_vertices)
    X = pre.factor.solve(Y)
    if not np.isfinite(X).all():
        raise SkelbenchError("the stitching solve returned NaN/Inf")
    return (X, XF, bad) if return_fragments else X
