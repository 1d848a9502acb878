"""The benchmark suite runs in quick mode and writes well-formed JSON (no timing assertions)."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np

from conftest import ROOT

KEYS = {"stage", "mesh", "triangles", "median_s", "peak_mb", "baseline", "baseline_s", "ratio", "threads"}


def test_quick_benchmark_completes_and_its_json_is_well_formed(tmp_path):
    out = tmp_path / "latest.json"
    r = subprocess.run([sys.executable, "-m", "benchmarks", "--quick", "--out", str(out)], cwd=ROOT,
                       capture_output=True, text=True, env=os.environ.copy(), timeout=900)
    assert r.returncode == 0, r.stderr
    rows = json.loads(out.read_text())
    assert isinstance(rows, list) and len(rows) >= 12
    stages = {row["stage"] for row in rows}
    for s in ("skeleton", "factorisation", "deform/variational", "deform/ssd", "evolution iteration",
              "metrics (exact eps + self-intersections)", "DSS encode", "DSS decode"):
        assert s in stages, s
    for row in rows:
        assert KEYS <= set(row)
        assert row["median_s"] > 0 and row["baseline_s"] > 0 and row["ratio"] > 0 and row["peak_mb"] >= 0
        assert row["triangles"] == 4900
    baselines = {row["baseline"] for row in rows}
    assert "peer: libigl ARAP, one iteration" in baselines
    assert any(b.startswith("peer: libigl ARAP to convergence") for b in baselines)
    assert any(b.startswith("peer: libigl LBS") for b in baselines)
    assert "skeleton deform/arap (10 iterations)" in stages
    th = rows[0]["threads"]
    assert th["numba"] >= 1 and th["cores"] >= 1 and "kdtree_workers" in th


def test_quick_scaling_study_writes_exponents(tmp_path):
    r = subprocess.run([sys.executable, str(ROOT / "experiments" / "scaling" / "run.py"), "--quick", "--out", str(tmp_path)],
                       cwd=ROOT, capture_output=True, text=True, env=os.environ.copy(), timeout=900)
    assert r.returncode == 0, r.stderr
    d = json.loads((tmp_path / "scaling.json").read_text())
    stages = {e["stage"] for e in d["exponents"]}
    assert {"skeleton", "factorisation", "deform/variational", "deform/ssd", "evolution iteration", "metrics",
            "skeleton deform/arap", "evolution iteration (exact candidates)"} <= stages
    assert all(np.isfinite(e["time exponent"]) for e in d["exponents"])
    assert {row["triangles"] for row in d["rows"]} == {4900, 19600}
    for f in ("time.png", "memory.png", "report.md", "scaling.csv"):
        assert (tmp_path / f).stat().st_size > 0
