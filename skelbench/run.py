"""One deformation job, without Hydra: precompute, deform, measure — the row of a run.

``app.py`` builds the pieces from the config and calls :func:`deform_and_measure`; a notebook
can call it directly with the same pieces.
"""
from __future__ import annotations

import time

import numpy as np

from .errors import SkelbenchError
from .method import Method, Setup
from .metrics import (area_distortion, detail_error, epsilon_of, metric_distortion, self_intersection_pairs,
                      self_intersection_report, thickness_error, union_f, volume_change)
from .rig import Pose


def deform_and_measure(setup: Setup, method: Method, pose: Pose, *, rest_pairs: np.ndarray | None = None) -> dict:
    """Run ``method`` on ``setup`` for ``pose`` and measure it against the deformed skeletal mesh.

    Returns a dict with ``row`` (the metrics and stage times), ``V`` (n, 3) the deformed mesh,
    ``Sd`` (n, 3) the deformed and ``S0`` the rest skeletal mesh, ``f`` (n,) the union-of-balls
    function at ``V``
    and ``info`` (what the method reported, e.g. the evolution history).
    """
    setup.skeleton_state  # noqa: B018 - the skeleton deformer's precompute, timed on its own
    t0 = time.perf_counter()
    state = method.precompute(setup)
    t1 = time.perf_counter()
    V, info = method.deform_verbose(state, pose)
    t2 = time.perf_counter()
    V = np.asarray(V, dtype=np.float64)
    mesh, skel = setup.mesh, setup.skel
    if V.shape != mesh.V.shape:
        raise SkelbenchError(f"method {method.name} returned shape {V.shape}, expected {mesh.V.shape}")
    if not np.isfinite(V).all():
        raise SkelbenchError(f"method {method.name} returned NaN/Inf vertices")
    Sd = setup.deformed_skeleton(pose)
    R = skel.radii
    S0 = skel.centers
    f = union_f(V, Sd, R)
    if rest_pairs is None:
        rest_pairs = self_intersection_pairs(mesh.V, mesh.F)
    si = self_intersection_report(V, mesh.F, rest_pairs)
    thick = thickness_error(V, Sd, R, scale=mesh.bbox_diagonal)
    row = {
        **epsilon_of(f, mesh.bbox_diagonal),  # f computed once above
        **si, "self_intersections_rest": int(len(rest_pairs)),
        **thick, "thickness_error": thick["thickness_rel"],
        "volume_change": volume_change(mesh.V, V, mesh.F),
        "area_distortion": area_distortion(mesh.V, V, mesh.F),
        "metric_distortion": metric_distortion(mesh.V, V, mesh.F),
        "skel_area_distortion": area_distortion(S0, Sd, mesh.F),
        "skel_metric_distortion": metric_distortion(S0, Sd, mesh.F),
        "detail_error": detail_error(mesh.V, V, mesh.F),
        "t_precompute_s": t1 - t0, "t_deform_s": t2 - t1,
        **setup.skeleton_report(),
    }
    hist = info.get("evolution")
    if hist:
        row["evolution_iterations"] = len(hist) - 1
        row["eps_before_evolution"] = hist[0]["eps"]
        steps = [h["t_iter_s"] for h in hist[1:]]
        row["t_evolution_iter_s"] = float(np.median(steps)) if steps else 0.0
    row["t_metrics_s"] = time.perf_counter() - t2
    return {"row": row, "V": V, "Sd": Sd, "S0": S0, "f": f, "info": info}
