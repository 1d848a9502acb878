"""The method plugin protocol: what every deformation method implements.

A method is a small object built by Hydra from ``conf/method/<name>.yaml`` (``_target_`` plus
its parameters).  It sees a :class:`Setup` — the mesh, its skeletal mesh, the stick figure and
the weights, all shared by every method of a sweep — and a :class:`~skelbench.rig.Pose`::

    state = method.precompute(setup)          # timed: t_precompute_s
    V     = method.deform(state, pose)        # timed: t_deform_s; (n, 3) float64, pure

``deform_verbose`` may also return an ``info`` dict (e.g. the evolution history); the default
wraps ``deform``.  A new method is one module in ``methods/`` and one yaml in ``conf/method/``:
the contract tests (tests/test_methods.py) pick it up automatically.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .mesh import Mesh
from .rig import Pose, Rig, forward_kinematics
from .skeleton import SkeletalMesh
from .skinning import lbs_matrix, stack_transforms


@dataclass(frozen=True, eq=False)
class Setup:
    """What every method starts from (shared by all methods of a run or sweep).

    Attributes
    ----------
    mesh : the rest mesh M; skel : its skeletal mesh S (same connectivity); rig : the stick figure;
    W_mesh : (n, B) weights at the mesh vertices; W_skel : (n, B) weights at the skeletal vertices.
    """

    mesh: Mesh
    skel: SkeletalMesh
    rig: Rig
    W_mesh: np.ndarray
    W_skel: np.ndarray

    @cached_property
    def skeleton_lbs(self) -> np.ndarray:
        """libigl's LBS matrix (n, 4B) of the skeletal vertices (built once)."""
        return lbs_matrix(self.skel.centers, self.W_skel)

    def deformed_skeleton(self, pose: Pose) -> np.ndarray:
        """S^d: SSD of the skeletal mesh with weights at ``s_i`` (paper §2; SPEC §2b), (n, 3)."""
        R, t = forward_kinematics(self.rig, pose)
        return self.skeleton_lbs @ stack_transforms(R, t)


class Method(ABC):
    """Base class of the plugins (the protocol with a default ``deform_verbose``).

    ``rest_tolerance``: how far (max |Δx| / bbox diagonal) the identity pose may leave the rest
    mesh — 1e-9 for every method that reproduces it; a reconstructed baseline that cannot
    (the homotopy's unanchored fairing) states its measured bound.  The contract tests use it.
    """

    name = "method"
    rest_tolerance = 1e-9

    @abstractmethod
    def precompute(self, setup: Setup):
        """Everything that does not depend on the pose (timed as ``t_precompute_s``)."""

    @abstractmethod
    def deform(self, state, pose: Pose) -> np.ndarray:
        """The deformed mesh vertices (n, 3) float64 for ``pose``; must not modify its inputs."""

    def deform_verbose(self, state, pose: Pose) -> tuple[np.ndarray, dict]:
        """``(V, info)``; methods with more to say (evolution history, timings) override it."""
        return self.deform(state, pose), {}

    def params(self) -> dict:
        """The method's parameters (recorded in each result row)."""
        return {k: v for k, v in vars(self).items() if not k.startswith("_")}
