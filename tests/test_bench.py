"""The benchmark suite runs in quick mode and writes well-formed JSON (no timing assertions)."""
from __future__ import annotations

import json
import os
import subprocess
import sys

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
