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

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .errors import SkelbenchError
from .mesh import Mesh
from .rig import Pose, Rig, forward_kinematics
from .skeleton import SkeletalMesh
from .skeleton_deformer import SSD, SkeletonDeformer


@dataclass(frozen=True, eq=False)
class Setup:
    """What every method starts from (shared by all methods of a run or sweep).

    Attributes
    ----------
    mesh : the rest mesh M; skel : its skeletal mesh S (same connectivity); rig : the stick figure;
    W_mesh : (n, B) weights at the mesh vertices; W_skel : (n, B) weights at the skeletal vertices;
    skeleton_deformer : how the figure moves S (:mod:`skelbench.skeleton_deformer`; default the
    paper's SSD).
    """

    mesh: Mesh
    skel: SkeletalMesh
    rig: Rig
    W_mesh: np.ndarray
    W_skel: np.ndarray
    skeleton_deformer: SkeletonDeformer = field(default_factory=SSD)
    _last: dict = field(default_factory=dict, repr=False)

    def with_deformer(self, deformer: SkeletonDeformer) -> "Setup":
        """The same setup with another skeleton deformer (a fresh cache)."""
        return Setup(self.mesh, self.skel, self.rig, self.W_mesh, self.W_skel, deformer)

    @cached_property
    def skeleton_state(self):
        """The skeleton deformer's precomputation (built once; its time in ``t_skeleton_precompute_s``)."""
        t0 = time.perf_counter()
        state = self.skeleton_deformer.precompute(self)
        self._last["t_precompute_s"] = time.perf_counter() - t0
        return state

    def deformed_skeleton(self, pose: Pose) -> np.ndarray:
        """S^d (n, 3): the skeletal mesh moved by the figure in ``pose`` (paper §2: SSD with weights
        at ``s_i``, SPEC §2b; or the ARAP deformer).  The last pose's result is kept, so a method
        and the metrics that both ask for it pay once; a read-only array."""
        key = (pose.rotations.tobytes(), pose.translation.tobytes())
        if self._last.get("key") != key:
            R, t = forward_kinematics(self.rig, pose)
            state = self.skeleton_state
            t0 = time.perf_counter()
            Sd, info = self.skeleton_deformer.deform(state, R, t)
            Sd = np.asarray(Sd, dtype=np.float64)
            if Sd.shape != self.skel.centers.shape or not np.isfinite(Sd).all():
                raise SkelbenchError(f"skeleton deformer {self.skeleton_deformer.name} returned "
                                     f"{'NaN/Inf' if Sd.shape == self.skel.centers.shape else Sd.shape}")
            Sd.setflags(write=False)
            self._last.update(key=key, Sd=Sd, info=info, t_deform_s=time.perf_counter() - t0)
        return self._last["Sd"]

    def skeleton_report(self) -> dict:
        """Times and details of the skeleton deformer (precompute, and the last pose)."""
        out = {"skeleton_deformer": self.skeleton_deformer.name,
               "t_skeleton_precompute_s": self._last.get("t_precompute_s"),
               "t_skeleton_deform_s": self._last.get("t_deform_s")}
        out.update(self._last.get("info", {}))
        return out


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
