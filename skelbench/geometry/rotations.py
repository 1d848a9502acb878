"""Rotation algebra, in one place: matrices, unit quaternions ``[w, x, y, z]``, axis–angle, slerp
and the nearest rotation (polar factor).

Every function is vectorised over a leading axis where it says so (no Python loop over
vertices or bones) and refuses non-finite input with a :class:`~skelbench.errors.RigError`.
Conventions: a rotation matrix acts on column vectors, ``x' = R x``; a quaternion's
Hamilton product ``q ⊗ p`` composes ``R(q) R(p)``; ``q`` and ``−q`` are the same rotation.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from skelbench.errors import RigError


@njit(cache=True, inline="always")
def quaternion_matrix_entries(w, x, y, z):
    """The nine entries (row by row) of the rotation matrix of the unit quaternion ``[w, x, y, z]``,
    for compiled kernels (scalars in, scalars out; the caller normalises).  The same expressions
    as :func:`quaternion_matrices`."""
    return (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
            2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
            2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))


def axis_angle(axis, angle_deg: float) -> np.ndarray:
    """Rotation matrix (3, 3) about ``axis`` by ``angle_deg`` degrees (Rodrigues)."""
    a = np.asarray(axis, float)
    n = np.linalg.norm(a) if a.shape == (3,) else 0.0
    if a.shape != (3,) or not np.isfinite(a).all() or n == 0:
        raise RigError(f"a rotation axis must be a finite non-zero 3-vector, got {axis!r}")
    if not np.isfinite(angle_deg):
        raise RigError(f"rotation angle must be finite, got {angle_deg!r}")
    return axis_angle_matrices((a / n)[None], np.deg2rad([float(angle_deg)]))[0]


def axis_angle_matrices(axes: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) about unit ``axes`` (n, 3) by ``angles`` (n,) in radians."""
    k = np.asarray(axes, float)
    th = np.asarray(angles, float)
    K = np.zeros(k.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = k[..., 2], -k[..., 1], k[..., 0]
    s, c = np.sin(th)[..., None, None], np.cos(th)[..., None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def quaternion_matrix(q) -> np.ndarray:
    """Rotation matrix (3, 3) of a quaternion ``[w, x, y, z]`` (normalised; must be non-zero)."""
    q = np.asarray(q, float)
    if q.shape != (4,) or not np.isfinite(q).all() or np.linalg.norm(q) == 0:
        raise RigError(f"a quaternion must be a finite non-zero [w, x, y, z], got {q!r}")
    return quaternion_matrices(q[None])[0]


def quaternion_matrices(Q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4) (normalised here)."""
    Q = np.asarray(Q, float)
    Q = Q / np.linalg.norm(Q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(Q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def matrix_quaternions(R: np.ndarray) -> np.ndarray:
    """Unit quaternions ``[w, x, y, z]`` (..., 4) of rotation matrices (..., 3, 3) (Shepperd's
    method: the largest of the four squared components is taken from the diagonal, the others
    from off-diagonal sums, so every branch divides by a number ≥ ½)."""
    R = np.asarray(R, float)
    m = R.reshape(-1, 3, 3)
    tr = np.trace(m, axis1=1, axis2=2)
    d0, d1, d2 = m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]
    cand = np.stack([1.0 + tr, 1.0 + d0 - d1 - d2, 1.0 - d0 + d1 - d2, 1.0 - d0 - d1 + d2], axis=1)
    k = cand.argmax(axis=1)
    s = 2.0 * np.sqrt(np.maximum(cand[np.arange(len(m)), k], 1e-300))
    a21, a12, a02, a20, a10, a01 = m[:, 2, 1], m[:, 1, 2], m[:, 0, 2], m[:, 2, 0], m[:, 1, 0], m[:, 0, 1]
    q = np.empty((len(m), 4))
    rows = [
        np.stack([0.25 * s, (a21 - a12) / s, (a02 - a20) / s, (a10 - a01) / s], 1),
        np.stack([(a21 - a12) / s, 0.25 * s, (a01 + a10) / s, (a02 + a20) / s], 1),
        np.stack([(a02 - a20) / s, (a01 + a10) / s, 0.25 * s, (a12 + a21) / s], 1),
        np.stack([(a10 - a01) / s, (a02 + a20) / s, (a12 + a21) / s, 0.25 * s], 1),
    ]
    for b in range(4):  # the four branches, each vectorised over the matrices
        q[k == b] = rows[b][k == b]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(R.shape[:-2] + (4,))


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` of quaternion arrays (..., 4)."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, float), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, float), -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def same_hemisphere(Q: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``Q`` (..., 4) with each quaternion's sign flipped where its dot with ``ref`` (broadcast) is
    negative: the short way round, before a blend or a slerp (as DQS does)."""
    Q = np.asarray(Q, float)
    sign = np.sign(np.sum(Q * ref, axis=-1, keepdims=True))
    return Q * np.where(sign == 0, 1.0, sign)


def slerp(q0: np.ndarray, q1: np.ndarray, t) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions (..., 4) at ``t`` (broadcast), the
    short way round; exact at ``t = 0`` and ``t = 1`` (it returns the keys themselves there)."""
    q0 = np.asarray(q0, float)
    q1 = same_hemisphere(q1, q0)
    t = np.asarray(t, float)[..., None]
    dot = np.clip(np.sum(q0 * q1, axis=-1, keepdims=True), -1.0, 1.0)
    theta = np.arccos(dot)
    s = np.sin(theta)
    near = s < 1e-12  # (almost) the same rotation: linear interpolation is exact to rounding
    w0 = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / np.where(near, 1.0, s))
    w1 = np.where(near, t, np.sin(t * theta) / np.where(near, 1.0, s))
    q = w0 * q0 + w1 * q1
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(t == 0.0, q0, q)
    return np.where(t == 1.0, q1, q)


def matrix_axis_angle(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit axes (n, 3) and angles (n,) in [0, π] of rotation matrices (n, 3, 3); the axis of the
    identity is +x."""
    q = matrix_quaternions(R).reshape(-1, 4)
    q = q * np.where(q[:, :1] < 0, -1.0, 1.0)  # w >= 0: the angle in [0, π]
    s = np.linalg.norm(q[:, 1:], axis=1)
    ang = 2.0 * np.arctan2(s, q[:, 0])
    axis = np.divide(q[:, 1:], s[:, None], out=np.tile([1.0, 0.0, 0.0], (len(q), 1)), where=s[:, None] > 0)
    return axis, ang


def check_rotation(R, what: str = "rotation", tol: float = 1e-8) -> np.ndarray:
    """``R`` as a (3, 3) float64 array, refused unless orthonormal with det +1 (within ``tol``)."""
    R = np.asarray(R, float)
    if R.shape != (3, 3) or not np.isfinite(R).all():
        raise RigError(f"{what} must be a finite 3x3 matrix")
    err = np.abs(R.T @ R - np.eye(3)).max()
    if err > tol or np.linalg.det(R) < 0:
        raise RigError(f"{what} is not a rotation (|RᵀR − I| = {err:.2e}, det = {np.linalg.det(R):.3f}); "
                       "give an orthonormal matrix with det +1, or use axis/angle or a quaternion")
    return R


def closest_rotations(C: np.ndarray) -> np.ndarray:
    """The rotations nearest to the matrices ``C`` (…, 3, 3) in Frobenius norm: the polar factor
    ``U Vᵀ`` of ``C = U Σ Vᵀ`` with det +1 (U's last column flipped where needed)."""
    U, _, Vt = np.linalg.svd(C)
    d = np.sign(np.linalg.det(U @ Vt))
    d[d == 0] = 1.0
    U[..., :, 2] *= d[..., None]
    return U @ Vt
