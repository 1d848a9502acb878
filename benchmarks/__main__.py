"""The benchmark suite: every stage against its limit kernel, measured in the same run.

    make bench                                  # = python -m benchmarks: Fig. 13 ellipsoid and the 346K Armadillo
    python -m benchmarks --quick                # the Fig. 12 ellipsoid, few repeats (CI)

Beside the stages below it gathers the records of benchmarks/peers.py (CoR, delta mush, DDM
against the LBS product), benchmarks/perf.py (the limits of the ARAP skeleton deformer, the
metrics, the homotopy, and TetGen's Delaunay beside Qhull's), benchmarks/elastic.py (the elastic
reference of the bend) and benchmarks/motion.py (frame rates; a frame against a single pose).

Prints a table and writes ``reports/benchmarks/latest.json``: a list of records with ``stage``,
``mesh``, ``triangles``, ``median_s``, ``peak_mb`` (peak of the Python/numpy heap during the stage,
tracemalloc), ``baseline``, ``baseline_s``, ``ratio`` (median_s / baseline_s) and ``threads`` (the
thread counts in force).  Baselines:
skeleton → a bare ``scipy.spatial.Delaunay`` of the same points; factorisation → a bare cholespy
factor of the same matrix; per-pose deform → one bare 3-RHS solve of the same factor (variational)
or one LBS matrix product (the skinning-type methods); evolution iteration → one solve plus the
kd-tree build and radius query of eq. (10); metrics → one 1-NN kd-tree query of the points on the
centres; DSS decode → one sparse product with the subdivision matrix.  A stage and its limit
kernel are timed in alternating blocks (:func:`measure_pair`), so a slow spell of a shared
machine hits both sides of the ratio.  Peers (libigl ARAP one iteration / to convergence, libigl LBS) and the
ARAP skeleton deformer against the paper's SSD are extra records (:func:`peers`).  Not a test:
nothing here asserts on time.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
import tracemalloc
from pathlib import Path

import numpy as np
from scipy.spatial import Delaunay, cKDTree

ROOT = Path(__file__).resolve().parent.parent


def measure(fn, repeats: int) -> tuple[float, float]:
    """Steady-state median seconds over ``repeats`` measurements after the first call (the rows'
    own timing, :func:`skelbench.harness.timing.measure`), and the peak heap (MB) of one more
    traced run."""
    from skelbench.harness.timing import measure as steady

    return steady(fn, repeats).median_s, peak_mb(fn)


def peak_mb(fn) -> float:
    """Peak of the numpy/Python heap (MB, tracemalloc) during one more run of ``fn``."""
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1] / 2**20
    finally:
        tracemalloc.stop()


#: seconds each block waits before its warm-up, so that the thread pools of what ran before go
#: idle: OpenBLAS's workers spin for about 2²⁸ cycles (~0.1 s) after their last call, and on two
#: cores they take the cores from numba's threads (measured: a CoR pose at 19.6K, 0.2 ms alone,
#: 4–8 ms in the 0.1 s after its precompute's matrix products; in the last run 7.9 ms, 275x)
SETTLE_S = 0.25


def measure_pair(fn, base_fn, repeats: int, rounds: int = 3) -> tuple[float, float, float]:
    """Medians of ``fn`` and of its baseline, timed in alternating blocks (``rounds`` × [a pause
    of :data:`SETTLE_S`, one untimed warm-up, then ``repeats`` runs] of each), so that a slow
    spell of a shared machine hits both sides; blocks, not single calls, because switching
    between numba's and the BLAS thread pools call by call costs milliseconds that neither side
    pays in use.  Stages slower than a second get one round.  Also ``fn``'s peak heap (MB)."""
    ts, tb = [], []
    time.sleep(SETTLE_S)
    t = time.perf_counter()
    fn()
    if time.perf_counter() - t > 1.0:
        rounds = 1
    for r in range(rounds):
        for f, out in ((fn, ts), (base_fn, tb)):
            if r > 0 or f is base_fn:
                time.sleep(SETTLE_S)
                f()  # the untimed warm-up of each block (fn's first one is above)
            for _ in range(repeats):
                t = time.perf_counter()
                f()
                out.append(time.perf_counter() - t)
    return statistics.median(ts), statistics.median(tb), peak_mb(fn)


def method(name: str):
    """A method plugin built from its config (``conf/method/<name>.yaml``), named by it."""
    from skelbench.harness.job import Job

    return Job.resolve(method=name).build_method()


def case(shape: str, rig: str, pose: str):
    """``(setup, pose)`` of a case, built by the job's own assembly (:func:`skelbench.build_setup`)."""
    import skelbench
    from skelbench.harness.job import Job

    setup = skelbench.build_setup(shape=shape, rig=rig)
    return setup, Job.resolve(pose=pose).build_pose(setup.rig)


def suite(name: str, setup, pose, repeats: int, dss_faces: int, dss_levels: int, homotopy: bool = True) -> list[dict]:
    import cholespy

    from skelbench import extract_skeleton
    from skelbench.evaluation.metrics import epsilon_stats
    from skelbench.geometry.dss import encode
    from skelbench.geometry.intersections import self_intersections
    from skelbench.geometry.laplacian import stitch_matrix
    from skelbench.reconstruction.evolution import antigradient, paper_argmin
    from skelbench.reconstruction.variational import precompute
    from skelbench.rigging.skinning import lbs_matrix, stack_transforms

    out = []
    mesh, skel = setup.mesh, setup.skel

    def rec(stage, fn, baseline, base_fn, reps=repeats):
        t, tb, peak = measure_pair(fn, base_fn, reps)
        out.append({"stage": stage, "mesh": name, "triangles": int(mesh.n_faces), "median_s": t, "peak_mb": peak,
                    "baseline": baseline, "baseline_s": tb, "ratio": t / tb if tb > 0 else None})

    skel_reps = repeats if mesh.n_faces < 100_000 else max(1, min(repeats, 3))
    rec("skeleton", lambda: extract_skeleton(mesh, cache=False, progress=False), "bare Delaunay",
        lambda: Delaunay(mesh.V), skel_reps)
    A = stitch_matrix(mesh.V, mesh.F).tocoo()
    rec("factorisation", lambda: precompute(mesh, skel), "bare cholespy factor",
        lambda: cholespy.CholeskySolverD(A.shape[0], A.row.astype(np.int32), A.col.astype(np.int32), A.data,
                                         cholespy.MatrixType.COO))
    pre = precompute(mesh, skel)
    Y = np.ascontiguousarray(np.random.default_rng(0).normal(size=(mesh.n_vertices, 3)))
    R, t = setup.bone_transforms(pose)
    M = lbs_matrix(mesh.V, setup.W_mesh)
    T = stack_transforms(R, t)
    names = ["variational", "ssd", "dqs", "blending", "envelope"] + (["homotopy"] if homotopy else [])
    for m in map(method, names):
        st = m.precompute(setup)
        def deform(m=m, st=st):
            return m.deform(st, pose)

        if m.name == "variational":
            rec("deform/variational", deform, "3-RHS solve", lambda: pre.factor.solve(Y))
        else:
            rec(f"deform/{m.name}", deform, "LBS matrix product", lambda: M @ T, 1 if m.name == "homotopy" else repeats)
    Sd = setup.deformed_skeleton(pose)
    var = method("variational")
    X = var.deform(var.precompute(setup), pose)
    rad = skel.radii

    def iteration():
        return X + pre.factor.solve(antigradient(X, Sd, rad, paper_argmin(X, Sd, rad)))

    def limit():
        pre.factor.solve(Y)
        cKDTree(X).query_ball_point(X, rad, return_sorted=False, workers=-1)

    rec("evolution iteration", iteration, "solve + kd-tree radius query", limit)
    out += peers(name, mesh, setup, pose, pre, Y, M, T, repeats)
    rec("metrics (exact eps + self-intersections)",
        lambda: (epsilon_stats(X, Sd, rad), self_intersections(X, mesh.F)), "1-NN kd-tree query",
        lambda: cKDTree(Sd).query(X, k=1, workers=-1))
    dss = encode(mesh, target_faces=dss_faces, levels=dss_levels)
    C = dss.control.V
    rec("DSS encode", lambda: encode(mesh, target_faces=dss_faces, levels=dss_levels), "DSS subdivision product",
        lambda: dss.S @ C, 1)
    rec("DSS decode", lambda: dss.decode(C), "DSS subdivision product", lambda: dss.S @ C)
    return out


def peers(name, mesh, setup, pose, pre, Y, M, T, repeats: int, max_iter: int = 100) -> list[dict]:
    """What a user would pick instead, on the same mesh and handles: libigl's ARAP of the surface
    (the vertices each bone holds: weight ≥ 0.95 of that bone; one iteration, and iterations until
    no vertex moves 1e-4 × the diagonal, at most ``max_iter``) and libigl's LBS; and the ARAP
    skeleton deformer against the paper's SSD of the skeletal mesh."""
    import igl

    from skelbench.rigging.rig import forward_kinematics
    from skelbench.rigging.skeleton_deformer import SkeletalARAP, SkeletalSSD
    from skelbench.rigging.skinning import lbs_matrix, stack_transforms

    out = []
    R, t = forward_kinematics(setup.rig, pose)
    V, F = mesh.V, mesh.F
    Wm = setup.W_mesh
    held = np.flatnonzero(Wm.max(axis=1) >= 0.95)
    bone = Wm[held].argmax(axis=1)
    b32 = held.astype(np.int32)
    bc = np.einsum("cij,cj->ci", R[bone], V[held]) + t[bone]
    U0 = M @ T  # started from LBS, as the skeleton deformer is

    def igl_pre():
        d = igl.ARAPData()
        d.energy = igl.ARAP_ENERGY_TYPE_SPOKES_AND_RIMS
        d.max_iter = 1
        igl.arap_precomputation(V, F, 3, b32, d)
        return d

    data = igl_pre()
    diag = float(np.linalg.norm(V.max(0) - V.min(0)))
    iters = {"n": 0}

    def converge():
        U = U0
        for k in range(1, max_iter + 1):
            Un = igl.arap_solve(bc, data, U)
            move = np.abs(Un - U).max()
            U = Un
            if move < 1e-4 * diag:
                break
        iters["n"] = k
        return U

    var = method("variational")
    st = var.precompute(setup)
    deform = lambda: var.deform(st, pose)  # noqa: E731
    t_var, peak_var = measure(deform, repeats)

    def row(stage, t, peak, baseline, tb, **extra):
        out.append({"stage": stage, "mesh": name, "triangles": int(mesh.n_faces), "median_s": t, "peak_mb": peak,
                    "baseline": baseline, "baseline_s": tb, "ratio": t / tb if tb > 0 else None, **extra})

    t1, _ = measure(lambda: igl.arap_solve(bc, data, U0), repeats)
    row("deform/variational", t_var, peak_var, "peer: libigl ARAP, one iteration", t1)
    reps = max(1, min(repeats, 2))
    tc, _ = measure(converge, reps)
    row("deform/variational", t_var, peak_var, f"peer: libigl ARAP to convergence ({iters['n']} iterations)", tc,
        peer_iterations=iters["n"])
    tp, _ = measure(igl_pre, reps)
    tv, pv = measure(lambda: var.precompute(setup), reps)
    row("precompute/variational", tv, pv, "peer: libigl ARAP precomputation", tp)
    ssd = method("ssd")
    s_st = ssd.precompute(setup)
    ts, ps = measure(lambda: ssd.deform(s_st, pose), repeats)
    L_igl = lbs_matrix(V, Wm)  # libigl's LBS: the (n, 4B) matrix once, one product per pose
    tl, _ = measure(lambda: L_igl @ stack_transforms(*forward_kinematics(setup.rig, pose)), repeats)
    row("deform/ssd", ts, ps, "peer: libigl LBS (igl.lbs_matrix once, then FK + one product per pose)", tl)
    sk = setup.with_deformer(SkeletalARAP())
    arap_st = sk.skeleton_deformer_state
    ssd_sk = setup.with_deformer(SkeletalSSD())
    ssd_st = ssd_sk.skeleton_deformer_state
    ta, pa = measure(lambda: sk.skeleton_deformer.deform(arap_st, R, t), reps)
    row("skeleton deform/arap (10 iterations)", ta, pa, "SSD of the skeletal mesh (the paper)",
        measure(lambda: ssd_sk.skeleton_deformer.deform(ssd_st, R, t), repeats)[0])
    return out


def threads() -> dict:
    """The thread counts the numbers were measured with (numba, kd-tree, BLAS/OpenMP pools)."""
    from skelbench.threads import report

    return report()


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the Fig. 12 ellipsoid, one repeat (CI)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default=str(ROOT / "reports" / "benchmarks" / "latest.json"))
    a = ap.parse_args(argv)
    from benchmarks import elastic, motion, peers, perf

    setup, pose = case("ellipsoid_fig12" if a.quick else "ellipsoid_fig13", "auto", "bend30")
    n = setup.mesh.n_faces
    name = f"ellipsoid {n // 1000}.{(n % 1000) // 100}K"
    rows = suite(name, setup, pose, 1 if a.quick else a.repeats, 600 if a.quick else 1200, 2)
    rows += peers.records(setup, pose, name, 1 if a.quick else a.repeats)
    if not a.quick:
        setup, pose = case("armadillo_346k", "armadillo", "armadillo_kick")
        rows += suite("armadillo 346K", setup, pose, 3, 5200, 3)
        rows += peers.records(setup, pose, "armadillo 346K", 3)
    rows += perf.records(a.quick)  # the issue-17 limits: ARAP, metrics, homotopy, TetGen beside Qhull
    rows += elastic.records(a.quick)  # the elastic reference of the bend
    rows += motion.records(a.quick)  # frame rates, and a frame against a single pose
    print(f"{'stage':42s} {'mesh':16s} {'tri':>7s} {'median s':>10s} {'peak MB':>8s} {'ratio':>7s}  baseline")
    for r in rows:
        ratio = f"{r['ratio']:7.2f}" if r.get("ratio") is not None else "      –"
        print(f"{r['stage']:42s} {r['mesh']:16s} {r['triangles']:7d} {r['median_s']:10.4f} {r['peak_mb']:8.1f} "
              f"{ratio}  {r['baseline']} ({r['baseline_s']:.4f} s)" + (f"  [limit {r['limit']}]" if r.get("limit") else ""))
    from skelbench.atomic import write_text_atomic

    th = threads()
    for r in rows:
        r.update(threads=th, quick=a.quick)
    write_text_atomic(a.out, json.dumps(rows, indent=1))
    print(f"written: {a.out}")
    return rows


if __name__ == "__main__":
    main()
