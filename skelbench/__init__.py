"""skelbench: a benchmark framework for skeleton-based mesh deformation.

Reproduces Yoshizawa, Belyaev, Seidel, *Skeleton-based variational mesh deformations*
(Eurographics 2007) and measures it against its peers.  The public API::

    mesh = skelbench.load_mesh("armadillo.obj")          # validated Mesh(V, F)
    skel = skelbench.extract_skeleton(mesh)               # SkeletalMesh(centers, radii, faces)
    f    = skelbench.union_f(points, skel.centers, skel.radii)
    eps  = skelbench.epsilon(points, skel.centers, skel.radii)
    k    = skelbench.self_intersections(V, F)

Every error a user can cause is a :class:`SkelbenchError` (a ``ValueError``).
"""
from .errors import ConfigError, DataError, MeshError, SkelbenchError, SkeletonError
from .mesh import Mesh, load_mesh, save_mesh, validate_mesh
from .metrics import epsilon, epsilon_stats, self_intersections, union_f
from .skeleton import SkeletalMesh, extract_skeleton

__version__ = "0.1.0"

__all__ = [
    "ConfigError", "DataError", "MeshError", "SkelbenchError", "SkeletonError",
    "Mesh", "load_mesh", "save_mesh", "validate_mesh",
    "SkeletalMesh", "extract_skeleton",
    "union_f", "epsilon", "epsilon_stats", "self_intersections",
]
