"""Motion jobs: precompute once, deform every frame; per-sequence metrics in the row, per-frame
values in the frames table; a frame equals the single pose; the flow's warm start."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import skelbench
from helpers import small_shape
from skelbench.errors import RigError

SKB = Path(sys.executable).parent / "skelbench"


def short(name: str, fps: float = 4.0) -> dict:
    """A shipped keyframed motion at a lower frame rate (its keys at 0, 1, 2 s fall on frames 0, 4, 8):
    the same motion in 9 frames, so the tests stay quick."""
    from skelbench.harness.config import load_entry

    spec = load_entry("motion", name)
    return {**spec, "fps": fps, "frames": int(2 * fps) + 1, "_name_": name}


def translation_motion(frames: int = 11) -> dict:
    """The whole figure translated at constant velocity (linear easing): zero acceleration."""
    return {"kind": "keyframes", "fps": 10, "frames": frames, "easing": "linear", "_name_": "slide",
            "keys": [{"time": 0.0, "bones": {}, "translation": [0.0, 0.0, 0.0]},
                     {"time": (frames - 1) / 10, "bones": {}, "translation": [0.7, -0.2, 0.1]}]}


@pytest.mark.parametrize("method", ["ssd", "variational", "dqs"])
def test_a_constant_velocity_translation_has_no_jitter_and_no_error(method):
    res = skelbench.run(shape=small_shape(), method=method, motion=translation_motion(), repeats=1)
    row = res.row
    assert row["frames"] == 11 and row["motion"] == "slide" and row["pose"] == ""
    # rigid motions are reproduced exactly (contract tests), so the second difference vanishes to rounding
    assert row["jitter"] < 1e-12 and row["jitter_skeleton"] < 1e-12
    assert row["eps_max"] < 1e-9 * row["vertices"] and row["frames_with_new_self_intersections"] == 0
    assert len(res.frames) == 11 and res.frame_V.shape == (11, res.mesh.n_vertices, 3)


def test_each_frame_equals_the_single_pose_and_the_row_summarises_the_frames():
    motion = short("ellipsoid_bend")
    res = skelbench.run(shape=small_shape(), method="variational", motion=motion, repeats=1)
    fr = res.frames
    assert len(fr) == 9 and res.row["frames"] == 9
    assert res.row["eps_mean"] == pytest.approx(fr["eps"].mean()) and res.row["eps_max"] == pytest.approx(fr["eps"].max())
    assert res.row["eps_max"] == pytest.approx(fr["eps"].iloc[4], rel=1e-12)  # the 60° key frame is the worst
    from skelbench.rigging.motion import load_motion

    setup = skelbench.build_setup(shape=small_shape())
    seq = load_motion(setup.rig, {k: v for k, v in motion.items() if k != "_name_"})
    for k in (0, 3, 4):
        single = skelbench.run(shape=small_shape(), method="variational", pose=seq.pose(k), repeats=1)
        np.testing.assert_array_equal(res.frame_V[k], single.V.astype(np.float32))
        assert fr["eps"].iloc[k] == pytest.approx(single.row["eps"], rel=1e-12)
    # the skeleton's own jitter is the motion's: the method adds little to it (measured 1.14x)
    assert res.row["jitter_skeleton"] > 0 and res.row["jitter"] < 2 * res.row["jitter_skeleton"]


def test_the_frames_are_timed_back_to_back_and_scored_in_a_second_pass(monkeypatch):
    """The timed frames run as a player runs them: no metrics (which evict the caches) between
    them; a second pass deforms the frames again and scores each."""
    import skelbench.evaluation.metrics as metrics
    from skelbench.method import Method

    log = []
    deform, score = Method.deform_next, metrics.score
    monkeypatch.setattr(Method, "deform_next", lambda self, *a: (log.append("deform"), deform(self, *a))[1])
    monkeypatch.setattr(metrics, "score", lambda *a, **k: (log.append("score"), score(*a, **k))[1])
    res = skelbench.run(shape=small_shape(), method="ssd", motion=short("ellipsoid_bend"), repeats=1)
    T = res.row["frames"]
    # the untimed warm-up frame, the timed pass, then deform + score per frame
    assert log == ["deform"] * (1 + T) + ["deform", "score"] * T
    assert (res.frames["t_frame_s"] > 0).all()


def test_the_flows_warm_start_starts_from_the_previous_frame():
    from skelbench.harness.config import load_entry

    motion = short("ellipsoid_bend", fps=8.0)
    fast = {**load_entry("method", "variational_evolved"), "record": False}  # no per-iteration ε: quicker
    cold = skelbench.run(shape=small_shape(), method={**fast, "_name_": "variational_evolved"}, motion=motion, repeats=1)
    warm = skelbench.run(shape=small_shape(), method={**fast, "warm_start": True, "_name_": "variational_evolved_warm"},
                         motion=motion, repeats=1)
    # the first frame has no previous frame: identical
    np.testing.assert_array_equal(cold.frame_V[0], warm.frame_V[0])
    # with the previous correction carried over the flow needs fewer iterations
    assert warm.frames["evolution_iterations"].sum() < cold.frames["evolution_iterations"].sum()
    # and lands about as close to the union of balls
    assert warm.row["eps_mean"] < 2 * cold.row["eps_mean"]
    assert warm.row["key"] != cold.row["key"]


def test_a_motion_for_another_rig_is_one_line():
    with pytest.raises(RigError, match="written for rig=elephant"):
        skelbench.run(shape=small_shape(), method="ssd", motion="elephant_walk", repeats=1)


def test_a_single_motion_run_on_the_command_line_succeeds(tmp_path):
    """`skelbench motion=...` (no -m) ends with the sequence's summary line and status 0."""
    cmd = [str(SKB), "shape=ellipsoid", "shape.n_lon=40", "shape.n_lat=21", "motion=ellipsoid_bend", "motion.fps=4",
           "motion.frames=9", "method=ssd", f"results_dir={tmp_path / 'res'}", f"hydra.run.dir={tmp_path / 'out'}",
           "timing.repeats=1"]
    r = subprocess.run(cmd, capture_output=True, text=True, env=os.environ.copy(), timeout=600)
    assert r.returncode == 0 and "error" not in r.stderr, r.stderr
    assert "9 frames  eps mean" in r.stdout, r.stdout


def test_the_command_line_runs_a_motion_and_writes_its_frames(tmp_path):
    res = tmp_path / "res"
    cmd = [str(SKB), "-m", "shape=ellipsoid", "shape.n_lon=40", "shape.n_lat=21", "motion=ellipsoid_twist",
           "motion.fps=4", "motion.frames=9", "method=ssd,dqs", f"results_dir={res}",
           f"hydra.sweep.dir={tmp_path / 'mr'}", "timing.repeats=1"]
    r = subprocess.run(cmd, capture_output=True, text=True, env=os.environ.copy(), timeout=600)
    assert r.returncode == 0 and "failed" not in r.stderr, r.stderr
    assert r.stdout.count("9 frames  eps mean") == 2, r.stdout
    rows = [json.loads(p.read_text()) for p in (res / "rows").glob("*.json")]
    assert sorted(x["method"] for x in rows) == ["dqs", "ssd"] and all(x["motion"] == "ellipsoid_twist" for x in rows)
    from skelbench.harness import records

    frames = records.collect_frames(res)
    assert len(frames) == 2 * 9 and set(frames["method"]) == {"ssd", "dqs"}
    assert (res / "report" / "frames.csv").exists()
    report = (res / "report" / "report.md").read_text()
    assert "ellipsoid_twist" in report and "jitter" in report
