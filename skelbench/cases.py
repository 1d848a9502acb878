"""Named, reusable deformation setups: a mesh, a stick figure, a pose and the weights.

* :func:`fig13` — the paper's Fig. 13: the 19,600-triangle ellipsoid 1 : 0.5 : 0.25, the
  automatic two-bone figure along the long axis jointed at the centre, the skeletal sheet bent
  ``bend_deg`` = 30° out of its plane (bone ``right`` rotated about the middle, y, axis), smooth
  logistic weights of width 0.5 (SPEC §8–9 [inf]: the paper gives neither angle nor weights).
* :func:`fig12` — the same on the 4,900-triangle ellipsoid.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .mesh import Mesh
from .rig import Pose, Rig, axis_angle, forward_kinematics, two_bone_rig
from .shapes import ellipsoid


@dataclass(frozen=True, eq=False)
class Case:
    """A deformation setup. ``weights`` = ``{"kind": ..., **params}`` for :mod:`skelbench.skinning`."""

    name: str
    mesh: Mesh
    rig: Rig
    pose: Pose
    weights: dict = field(default_factory=lambda: {"kind": "logistic", "width": 0.5})


def bend_pose(rig: Rig, bone: str, axis, angle_deg: float) -> Pose:
    """Identity everywhere except ``bone`` rotated by ``angle_deg`` about ``axis`` (at its head)."""
    R = Pose.identity(rig).rotations.copy()
    R[rig.index(bone)] = axis_angle(axis, angle_deg)
    return Pose(R)


def ellipsoid_bend(name: str, n_lon: int, n_lat: int, bend_deg: float, width: float = 0.5) -> Case:
    mesh = ellipsoid(n_lon, n_lat)
    rig = two_bone_rig(mesh.V)
    return Case(name, mesh, rig, bend_pose(rig, "right", (0.0, 1.0, 0.0), bend_deg), {"kind": "logistic", "width": width})


def fig13(bend_deg: float = 30.0) -> Case:
    """The Fig. 13 case (19,600 triangles, 30° bend)."""
    return ellipsoid_bend("fig13", 140, 71, bend_deg)


def fig12(bend_deg: float = 30.0) -> Case:
    """The Fig. 12 case (4,900 triangles, 30° bend)."""
    return ellipsoid_bend("fig12", 70, 36, bend_deg)


@dataclass(frozen=True, eq=False)
class Prepared:
    """A case with its skeleton, weights and posed bones: what every method starts from.

    ``Sd`` is the SSD of the skeletal mesh (§2b, weights at the skeletal vertices ``s_i``);
    ``W_mesh`` are the same weights evaluated at the mesh vertices (for SSD of the mesh).
    """

    case: Case
    skel: object
    W_skel: np.ndarray
    W_mesh: np.ndarray
    R: np.ndarray
    t: np.ndarray
    Sd: np.ndarray


def prepare(case: Case, skel=None, **skeleton_params) -> Prepared:
    """Extract (or take) the skeleton, evaluate the weights, run FK and the SSD of the skeletal mesh."""
    from .skeleton import extract_skeleton
    from .skinning import lbs, setup_weights

    skel = skel if skel is not None else extract_skeleton(case.mesh, **skeleton_params)
    W_mesh, W_skel = setup_weights(case.mesh.V, case.mesh.F, skel.centers, case.rig, **case.weights)
    R, t = forward_kinematics(case.rig, case.pose)
    return Prepared(case, skel, W_skel, W_mesh, R, t, lbs(skel.centers, W_skel, R, t))
