"""Ray casting against a triangle mesh with open3d's ``RaycastingScene`` (Embree underneath).

Used for heat-weight visibility and DSS displacements.  open3d is imported only here and only
when a ray is cast; on a bare Debian machine its import needs ``libusb-1.0-0``, and the error
says so.
"""
from __future__ import annotations

import numpy as np

from .errors import SkelbenchError


def _o3d():
    try:
        import open3d as o3d
    except ImportError as e:  # pragma: no cover - depends on the machine
        hint = " (install Debian's libusb-1.0-0: apt-get install libusb-1.0-0)" if "libusb" in str(e) else ""
        raise SkelbenchError(f"open3d could not be imported: {e}{hint}") from None
    return o3d


def scene(V: np.ndarray, F: np.ndarray):
    """A ``RaycastingScene`` holding the mesh (float32, as open3d stores it)."""
    o3d = _o3d()
    sc = o3d.t.geometry.RaycastingScene()
    sc.add_triangles(np.ascontiguousarray(V, dtype=np.float32), np.ascontiguousarray(F, dtype=np.uint32))
    return sc


def first_hit_distance(V, F, origins, directions, *, sc=None) -> np.ndarray:
    """Distance along each unit ``direction`` to the first triangle hit (``inf`` for a miss), (k,)."""
    o3d = _o3d()
    sc = sc or scene(V, F)
    rays = np.concatenate([origins, directions], axis=1).astype(np.float32)
    out = sc.cast_rays(o3d.core.Tensor(rays))
    return out["t_hit"].numpy().astype(np.float64)
