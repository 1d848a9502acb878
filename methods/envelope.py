"""The per-vertex envelope rule, eq. (2): ``x^d_i = s^d_i + R_i n^d_i`` (a reference, not stitched).

``n^d_i = normalize((Σ_{T∋i} M_T) N_i)``: the skeletal triangle maps ``M_T = Bd B0⁻¹`` of §3
(degenerate ones filled from their neighbours) summed over the triangles at ``i`` and applied to
the rest radial direction ``N_i`` (SPEC §3 step 1 [inf]).  Every vertex lands exactly on its own
sphere, so thickness is kept by construction; detail is not (SPEC §1.7's caution: its ε can beat
the stitched mesh's).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from skelbench.method import Method, Setup
from skelbench.reconstruction import face_neighbors, triangle_frames, triangle_maps
from skelbench.rig import Pose


def vertex_face_incidence(F: np.ndarray, n: int) -> sp.csr_matrix:
    """0/1 matrix (n, m): vertex i is a corner of face T."""
    m = len(F)
    return sp.csr_matrix((np.ones(3 * m), (F.ravel(), np.repeat(np.arange(m), 3))), shape=(n, m))


def transported_normals(state: dict, Sd: np.ndarray) -> np.ndarray:
    """``n^d_i`` (n, 3) of eq. (2) for the deformed skeletal vertices Sd."""
    M, _ = triangle_maps(None, Sd, state["F"], min_edge=state["min_edge"], neighbors=state["neighbors"],
                         rest=(state["B0_inv"], state["rest_ok"]))
    Mv = (state["incidence"] @ M.reshape(-1, 9)).reshape(-1, 3, 3)
    nd = np.einsum("nab,nb->na", Mv, state["N"])
    norm = np.linalg.norm(nd, axis=1, keepdims=True)
    return np.divide(nd, norm, out=state["N"].copy(), where=norm > 0)


def envelope_state(setup: Setup) -> dict:
    F = setup.mesh.F
    min_edge = 1e-9 * setup.mesh.bbox_diagonal
    B0, ok0 = triangle_frames(setup.skel.centers, F, min_edge=min_edge)
    return {"setup": setup, "F": F, "min_edge": min_edge, "B0_inv": np.linalg.inv(B0), "rest_ok": ok0,
            "neighbors": face_neighbors(F), "incidence": vertex_face_incidence(F, setup.mesh.n_vertices),
            "N": np.array(setup.skel.normals), "R": np.array(setup.skel.radii)}


class Envelope(Method):
    name = "envelope"

    def precompute(self, setup: Setup):
        setup.skeleton_state  # noqa: B018 - built once here
        return envelope_state(setup)

    def deform(self, state, pose: Pose) -> np.ndarray:
        Sd = state["setup"].deformed_skeleton(pose)
        return Sd + state["R"][:, None] * transported_normals(state, Sd)
