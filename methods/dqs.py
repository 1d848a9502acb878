"""Dual quaternion skinning (Kavan et al., I3D 2007; SPEC §6), after libigl's ``dqs.cpp``.

Each bone transform becomes a unit dual quaternion ``(q0, qε = ½ t q0)``; per vertex the
blend ``Σ ±w_b (q0_b, qε_b)`` flips signs to the hemisphere of the running ``b0`` (here: of the
vertex's heaviest bone), is normalised by ``|b0|``, and moves ``v`` by
``v' = v + 2 d0 × (d0 × v + a0 v) + 2 (a0 dε − aε d0 + d0 × dε)``.  No candy wrapper; a slight
bulge at joints.
"""
from __future__ import annotations

import numpy as np

from skelbench.method import Method, Setup
from skelbench.rig import Pose, forward_kinematics


def rotation_quaternions(R: np.ndarray) -> np.ndarray:
    """Unit quaternions ``[w, x, y, z]`` (B, 4) of rotation matrices (B, 3, 3) (Shepperd's method)."""
    B = len(R)
    q = np.empty((B, 4))
    tr = np.trace(R, axis1=1, axis2=2)
    cand = np.stack([tr, R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=1)
    k = cand.argmax(axis=1)
    for b in range(B):  # B bones (tens): the branch per bone is clearest
        m = R[b]
        if k[b] == 0:
            s = 2.0 * np.sqrt(1.0 + tr[b])
            q[b] = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
        elif k[b] == 1:
            s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
            q[b] = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
        elif k[b] == 2:
            s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
            q[b] = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
        else:
            s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
            q[b] = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternion arrays (..., 4)."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def dqs(V: np.ndarray, W: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Dual quaternion skinning of V (n, 3) with weights W (n, B) and bone transforms R, t."""
    q0 = rotation_quaternions(R)  # (B, 4)
    qe = 0.5 * quat_mul(np.concatenate([np.zeros((len(t), 1)), t], axis=1), q0)
    pivot = q0[W.argmax(axis=1)]  # (n, 4) the heaviest bone's rotation fixes the hemisphere
    sign = np.sign(pivot @ q0.T)  # (n, B)
    sign[sign == 0] = 1.0
    Ws = W * sign
    b0, be = Ws @ q0, Ws @ qe
    nrm = np.linalg.norm(b0, axis=1, keepdims=True)
    b0, be = b0 / nrm, be / nrm
    a0, d0 = b0[:, :1], b0[:, 1:]
    ae, de = be[:, :1], be[:, 1:]
    return V + 2.0 * np.cross(d0, np.cross(d0, V) + a0 * V) + 2.0 * (a0 * de - ae * d0 + np.cross(d0, de))


class DQS(Method):
    name = "dqs"

    def precompute(self, setup: Setup):
        return {"rig": setup.rig, "V": setup.mesh.V, "W": setup.W_mesh}

    def deform(self, state, pose: Pose) -> np.ndarray:
        R, t = forward_kinematics(state["rig"], pose)
        return dqs(state["V"], state["W"], R, t)
