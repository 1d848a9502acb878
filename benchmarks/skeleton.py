"""Skeleton extraction against a bare ``scipy.spatial.Delaunay`` of the same points.

    python -m benchmarks.skeleton            # the 19.6K ellipsoid and the 346K Armadillo
    python -m benchmarks.skeleton --quick    # the 4.9K and 19.6K ellipsoids, 1 repeat

Target (issue 2 / 6): skeleton extraction ≤ 1.3 × the bare Delaunay.  Runs alternate the two so
machine drift hits both; the medians are compared.  Not a test: nothing asserts on time.
"""
from __future__ import annotations

import argparse
import statistics
import time

from scipy.spatial import Delaunay

from skelbench import extract_skeleton
from skelbench.shapes import armadillo_346k, ellipsoid_fig12, ellipsoid_fig13


def bench(mesh, repeats: int) -> dict:
    bare, ours, stages = [], [], []
    for _ in range(repeats):
        t = time.perf_counter()
        Delaunay(mesh.V)
        bare.append(time.perf_counter() - t)
        t = time.perf_counter()
        sk = extract_skeleton(mesh, cache=False, progress=False)
        ours.append(time.perf_counter() - t)
        stages.append(sk.info)
    b, o = statistics.median(bare), statistics.median(ours)
    return {"triangles": mesh.n_faces, "delaunay_s": b, "skeleton_s": o, "ratio": o / b,
            "poles_s": statistics.median(s["t_poles_s"] for s in stages)}


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small meshes, one repeat (CI)")
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args(argv)
    cases = [("ellipsoid 4.9K", ellipsoid_fig12), ("ellipsoid 19.6K", ellipsoid_fig13)] if a.quick else \
        [("ellipsoid 19.6K", ellipsoid_fig13), ("armadillo 346K", armadillo_346k)]
    reps = 1 if a.quick else a.repeats
    rows = []
    print(f"{'mesh':18s} {'triangles':>9s} {'Delaunay s':>10s} {'skeleton s':>10s} {'(poles s)':>9s} {'ratio':>6s}  target <= 1.3")
    for name, make in cases:
        r = {"mesh": name, **bench(make(), reps)}
        rows.append(r)
        print(f"{name:18s} {r['triangles']:9d} {r['delaunay_s']:10.3f} {r['skeleton_s']:10.3f} {r['poles_s']:9.3f} "
              f"{r['ratio']:6.2f}  {'met' if r['ratio'] <= 1.3 else 'MISSED'}")
    return rows


if __name__ == "__main__":
    main()
