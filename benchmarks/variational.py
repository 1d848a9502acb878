"""The paper's method on the Fig. 13 case: precompute, per pose, per evolution iteration.

    python -m benchmarks.variational [--quick]

Ratios against limits measured in the same run (targets, issue 3 / 6):
* per pose (SSD of S + fragments + stitching solve) / one bare 3-RHS solve of the same factor — ≤ 3×;
* evolution iteration (eq. 10 candidates + solve) / (one 3-RHS solve + a kd-tree build and the
  radius query of eq. 10 on the same points) — ≤ 3×.
Medians of repeated runs; not a test.
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from scipy.spatial import cKDTree

from skelbench.cases import fig12, fig13, prepare
from skelbench.evolution import antigradient, paper_argmin
from skelbench.reconstruction import precompute, reconstruct
from skelbench.skinning import lbs_matrix, stack_transforms


def median_time(fn, repeats: int) -> float:
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def bench(case, repeats: int) -> dict:
    p = prepare(case)
    mesh, skel = case.mesh, p.skel
    t_pre = median_time(lambda: precompute(mesh, skel), max(3, repeats // 5))
    pre = precompute(mesh, skel)

    M_lbs = lbs_matrix(skel.centers, p.W_skel)  # a method's precompute: per pose one (n, 4B) product

    def pose():
        return reconstruct(pre, M_lbs @ stack_transforms(p.R, p.t))

    X = pose()
    Y = np.ascontiguousarray(np.random.default_rng(0).normal(size=(mesh.n_vertices, 3)))
    R = skel.radii
    t_pose = median_time(pose, repeats)
    t_solve = median_time(lambda: pre.factor.solve(Y), repeats)

    def iteration():
        return X + pre.factor.solve(antigradient(X, p.Sd, R, paper_argmin(X, p.Sd, R)))

    def limit():
        pre.factor.solve(Y)
        cKDTree(X).query_ball_point(X, R, return_sorted=False, workers=-1)

    t_iter = median_time(iteration, max(3, repeats // 5))
    t_lim = median_time(limit, max(3, repeats // 5))
    return {"mesh": case.name, "triangles": mesh.n_faces, "precompute_s": t_pre, "pose_s": t_pose,
            "solve_s": t_solve, "pose_ratio": t_pose / t_solve, "iteration_s": t_iter,
            "solve_kdtree_s": t_lim, "iteration_ratio": t_iter / t_lim}


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the Fig. 12 case, few repeats (CI)")
    ap.add_argument("--repeats", type=int, default=30)
    a = ap.parse_args(argv)
    cases = [fig12()] if a.quick else [fig12(), fig13()]
    rows = [bench(c, 5 if a.quick else a.repeats) for c in cases]
    print(f"{'case':6s} {'tri':>6s} {'precompute':>10s} {'per pose':>9s} {'3-RHS solve':>11s} {'ratio':>6s} "
          f"{'iteration':>9s} {'solve+kd':>9s} {'ratio':>6s}   (targets: ratios <= 3)")
    for r in rows:
        print(f"{r['mesh']:6s} {r['triangles']:6d} {r['precompute_s']:9.4f}s {r['pose_s']:8.4f}s {r['solve_s']:10.5f}s "
              f"{r['pose_ratio']:6.1f} {r['iteration_s']:8.4f}s {r['solve_kdtree_s']:8.4f}s {r['iteration_ratio']:6.2f}")
    return rows


if __name__ == "__main__":
    main()
