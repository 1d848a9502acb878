"""The cotan graph Laplacian of the paper (§3, eqs. 4–5).

``(L x)_i = Σ_j w_ij (x_i − x_j)`` with ``w_ij = cot α_ij + cot β_ij`` — no ½ and no area
weights.  ``igl.cotmatrix`` returns ``½(cot α + cot β)`` with the opposite sign (negative
semidefinite), so ``L = −2 · igl.cotmatrix`` (SPEC §9: mixing the two conventions silently
halves the stiffness).  ``L`` is symmetric positive semidefinite; ``I + L`` is SPD.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .errors import SkelbenchError


def cotan_laplacian(V: np.ndarray, F: np.ndarray) -> sp.csr_matrix:
    """The paper's cotan Laplacian ``L`` (n, n), symmetric PSD, rows summing to 0.

    Parameters
    ----------
    V : (n, 3) float64 vertex positions of the *original* mesh.
    F : (m, 3) int64 faces.

    Obtuse triangles give negative weights ``w_ij``; that is the cotan formula, kept as is (the
    diagonal then still dominates on any Delaunay-like mesh, and ``I + L`` stays SPD because
    ``L`` is PSD on every mesh with positive-area faces).
    """
    import igl

    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    L = (-2.0 * igl.cotmatrix(V, F)).tocsr()
    if not np.isfinite(L.data).all():
        raise SkelbenchError("cotan weights are not finite: the mesh has zero-area faces; validate it first")
    return L
