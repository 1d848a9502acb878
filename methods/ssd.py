"""SSD / linear blend skinning of the mesh [MTLT88, LCJ94] — the baseline of Figs. 12 and 13c.

``x'_i = Σ_b w_ib (R_b x_i + t_b)`` with the weights at the mesh vertices (SPEC §2a), as one
product of libigl's LBS matrix (precomputed, (n, 4B)) with the stacked bone transforms.
"""
from __future__ import annotations

import numpy as np

from skelbench.method import Method, Setup
from skelbench.rig import Pose, forward_kinematics
from skelbench.skinning import lbs_matrix, stack_transforms


class SSD(Method):
    name = "ssd"

    def precompute(self, setup: Setup):
        return {"rig": setup.rig, "M": lbs_matrix(setup.mesh.V, setup.W_mesh)}

    def deform(self, state, pose: Pose) -> np.ndarray:
        R, t = forward_kinematics(state["rig"], pose)
        return state["M"] @ stack_transforms(R, t)
