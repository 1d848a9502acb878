"""Benchmark records of issue 17's limits, each a ratio against its limit kernel measured in the
same run (alternating blocks, :func:`benchmarks.__main__.measure_pair`):

* ``skeleton deform/arap`` — the ARAP skeleton deformer's pose against (iterations it ran × one
  bare solve of its own factor); limit 3;
* ``metrics (exact eps + self-intersections)`` — the exact ε (eq. 6) and the self-intersection
  count of the variational result against one 1-NN kd-tree query of the same points; limit 4
  (with its two parts, and libigl's self-intersection routine, as extra records);
* ``deform/homotopy`` — a pose of the YBS03-like homotopy against one bare 3-RHS solve of the
  stitching factor; limit 200, at 19.6K and at 346K;
* ``skeleton (delaunay=…)`` — the extraction with Qhull's and with TetGen's Delaunay against a
  bare Qhull Delaunay of the same points (TetGen: libigl's copyleft module igl.copyleft.tetgen,
  AGPL-3.0; the record is skipped when the libigl build lacks it).

:func:`records` is what ``make bench`` appends; :func:`evolution_growth` and
:func:`dense_skeleton` serve the scaling study and the DSS table.  Not a test: nothing here
asserts on time.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay, cKDTree

from benchmarks.__main__ import case, measure_pair, method

#: the limits of issue 17 (ratio against the baseline named in each record)
LIMITS = {"skeleton deform/arap": 3.0, "metrics (exact eps + self-intersections)": 4.0, "deform/homotopy": 200.0}


def _record(name, mesh, stage, t, tb, peak, baseline, **extra) -> dict:
    out = {"stage": stage, "mesh": name, "triangles": int(mesh.n_faces), "median_s": t, "peak_mb": peak,
           "baseline": baseline, "baseline_s": tb, "ratio": t / tb if tb > 0 else None}
    if stage in LIMITS:
        out["limit"] = LIMITS[stage]
    out.update(extra)
    return out


def _label(mesh, family: str) -> str:
    n = mesh.n_faces
    return f"{family} {n // 1000}.{(n % 1000) // 100}K" if n < 100_000 else f"{family} {round(n / 1000)}K"


def arap_record(name, setup, pose, repeats: int = 3) -> dict:
    """The ARAP skeleton deformer's pose against (iterations × one bare solve of its factor)."""
    from skelbench.rigging.skeleton_deformer import SkeletalARAP

    d = SkeletalARAP()
    st = d.precompute(setup)
    R, t = setup.bone_transforms(pose)
    _, info = d.deform(st, R, t)
    k = int(info["arap_iterations"])
    a = st["problem"]
    Y = np.ascontiguousarray(np.random.default_rng(0).normal(size=(len(a.free), 3)))

    def limit():
        for _ in range(k):
            a.factor.solve(Y)

    ts, tb, peak = measure_pair(lambda: d.deform(st, R, t), limit, repeats)
    return _record(name, setup.mesh, "skeleton deform/arap", ts, tb, peak,
                   f"{k} x one bare solve of its factor ({len(a.free)} free vertices)", arap_iterations=k,
                   arap_converged=bool(info["arap_converged"]))


def metric_records(name, setup, X, Sd, repeats: int = 3) -> list[dict]:
    """The metrics (exact ε and self-intersections) against one 1-NN kd-tree query; the parts."""
    from skelbench.evaluation.metrics import epsilon_stats
    from skelbench.geometry.intersections import self_intersections

    mesh, rad = setup.mesh, setup.skel.radii
    F = mesh.F
    knn = lambda: cKDTree(Sd).query(X, k=1, workers=-1)  # noqa: E731
    out = []
    t, tb, peak = measure_pair(lambda: (epsilon_stats(X, Sd, rad), self_intersections(X, F)), knn, repeats)
    out.append(_record(name, mesh, "metrics (exact eps + self-intersections)", t, tb, peak, "1-NN kd-tree query",
                       self_intersections=self_intersections(X, F)))
    for stage, fn in (("metrics: exact eps (union_f)", lambda: epsilon_stats(X, Sd, rad)),
                      ("metrics: self-intersections", lambda: self_intersections(X, F)),
                      ("metrics: self-intersections (libigl, the reference)", lambda: self_intersections(X, F, method="igl"))):
        t, tb, peak = measure_pair(fn, knn, repeats)
        out.append(_record(name, mesh, stage, t, tb, peak, "1-NN kd-tree query"))
    return out


def homotopy_record(name, setup, pose, repeats: int = 1) -> dict:
    """A pose of the homotopy against one bare 3-RHS solve of the stitching factor."""
    from skelbench.reconstruction.variational import precompute

    h = method("homotopy")
    st = h.precompute(setup)
    pre = precompute(setup.mesh, setup.skel)
    Y = np.ascontiguousarray(np.random.default_rng(0).normal(size=(setup.mesh.n_vertices, 3)))
    t, tb, peak = measure_pair(lambda: h.deform(st, pose), lambda: pre.factor.solve(Y), repeats)
    return _record(name, setup.mesh, "deform/homotopy", t, tb, peak, "3-RHS solve")


def skeleton_records(name, mesh, repeats: int = 1) -> list[dict]:
    """Extraction with Qhull's and with TetGen's Delaunay, each against a bare Qhull Delaunay."""
    from skelbench import extract_skeleton

    out = []
    for backend in ("qhull", "tetgen"):
        if backend == "tetgen":
            try:
                import igl.copyleft.tetgen  # noqa: F401
            except ImportError:
                continue
        t, tb, peak = measure_pair(lambda: extract_skeleton(mesh, cache=False, progress=False, delaunay=backend),
                                   lambda: Delaunay(mesh.V), repeats)
        out.append(_record(name, mesh, f"skeleton (delaunay={backend})", t, tb, peak, "bare Delaunay (Qhull)"))
    return out


def records(quick: bool) -> list[dict]:
    """Every record above: on the Fig. 12 ellipsoid (quick), else the Fig. 13 ellipsoid (the
    homotopy) and the 346K Armadillo (all of them)."""
    out = []
    if quick:
        setup, pose = case("ellipsoid_fig12", "auto", "bend30")
        sizes = [(setup, pose, True)]
    else:
        setup, pose = case("ellipsoid_fig13", "auto", "bend30")
        out.append(homotopy_record(_label(setup.mesh, "ellipsoid"), setup, pose))
        setup, pose = case("armadillo_346k", "armadillo", "armadillo_kick")
        sizes = [(setup, pose, False)]
    for setup, pose, small in sizes:
        name = _label(setup.mesh, "ellipsoid" if small else "armadillo")
        reps = 3 if small else 1
        out.append(arap_record(name, setup, pose, 3))  # 9 samples a side: a pose is 0.3 s
        var = method("variational")
        X = var.deform(var.precompute(setup), pose)
        out += metric_records(name, setup, X, setup.deformed_skeleton(pose), reps)
        out.append(homotopy_record(name, setup, pose))
        out += skeleton_records(name, setup.mesh)
    return out


# ---------------------------------------------------------------------------- for the studies
def evolution_growth(setup, pose, *, c: float = 3.0, max_iter: int = 50) -> dict:
    """Eq. (10)'s candidates and the evolution with the paper's rule and with the bounded one
    (``candidates="local"``: the search radius ``min(R_i, c ℓ_i)``, not the paper's), from the
    variational result of ``pose``.

    Returns a dict: ``candidates_paper`` / ``candidates_local`` (mean candidates per vertex),
    ``t_iter_paper_s`` / ``t_iter_local_s`` (median seconds of an iteration), ``iterations_*``,
    ``eps_start``, ``eps_paper``, ``eps_local`` (ε after the evolution) and ``eps_ratio_local``
    (ε local / ε paper).
    """
    from skelbench.reconstruction.evolution import evolve, local_radius

    var = method("variational")
    st = var.precompute(setup)
    X = var.deform(st, pose)
    Sd, R, F = setup.deformed_skeleton(pose), setup.skel.radii, setup.mesh.F
    tree = cKDTree(X)
    out = {"triangles": int(setup.mesh.n_faces), "c": float(c)}
    for rule, rad in (("paper", R), ("local", local_radius(X, F, R, c))):
        out[f"candidates_{rule}"] = float(tree.query_ball_point(X, rad, return_length=True, workers=-1).mean())
        _, hist = evolve(X, Sd, R, F, st["pre"].factor, candidates=rule, local_c=c, max_iter=max_iter, record=False,
                         progress=False)
        out[f"t_iter_{rule}_s"] = float(np.median([h["t_iter_s"] for h in hist[1:]])) if len(hist) > 1 else 0.0
        out[f"iterations_{rule}"] = len(hist) - 1
        out[f"eps_{rule}"] = hist[-1]["eps"]
        out["eps_start"] = hist[0]["eps"]
    out["eps_ratio_local"] = out["eps_local"] / out["eps_paper"] if out["eps_paper"] > 0 else None
    return out


def dense_skeleton(mesh=None) -> dict:
    """The DSS table's dense skeleton column with both Delaunay backends (the 346K Armadillo by
    default): ``t_qhull_s``, ``t_tetgen_s`` (extraction, no cache), their Delaunay parts, and how
    many poles differ (beyond 1e-12 of the diagonal) between the two."""
    from skelbench import extract_skeleton
    from skelbench.geometry.shapes import armadillo_346k

    mesh = armadillo_346k() if mesh is None else mesh
    a = extract_skeleton(mesh, cache=False, progress=False)
    b = extract_skeleton(mesh, cache=False, progress=False, delaunay="tetgen")
    d = np.linalg.norm(a.centers - b.centers, axis=1)
    return {"triangles": int(mesh.n_faces), "t_qhull_s": a.info["t_total_s"], "t_tetgen_s": b.info["t_total_s"],
            "t_delaunay_qhull_s": a.info["t_delaunay_s"], "t_delaunay_tetgen_s": b.info["t_delaunay_s"],
            "poles_differ": int((d > 1e-12 * mesh.bbox_diagonal).sum()), "max_pole_shift_rel": float(d.max() / mesh.bbox_diagonal)}


if __name__ == "__main__":  # a look at the records alone: python -m benchmarks.perf [--quick]
    import sys

    for r in records("--quick" in sys.argv):
        lim = f" (limit {r['limit']:g})" if "limit" in r else ""
        print(f"{r['stage']:52s} {r['mesh']:16s} {r['median_s']:9.4f} s  ratio {r['ratio']:8.2f}{lim}  "
              f"vs {r['baseline']} ({r['baseline_s']:.5f} s)")
