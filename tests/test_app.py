"""The ``skelbench`` command: the main job runs, bad input is one line and exit 2, every shape
config composes and builds."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import NO_DATA, ROOT, requires_data

EXE = Path(sys.executable).parent / "skelbench"


def run(*args, cwd=None):
    if not any(a.startswith("results_dir=") for a in args) and not any(a == "-m" for a in args):
        args = (*args, f"results_dir={Path(os.environ.get('TMPDIR', '/tmp')) / 'skelbench-test-results'}")
    return subprocess.run([str(EXE), *args], capture_output=True, text=True, cwd=cwd, env=os.environ.copy(), timeout=300)


def test_console_script_is_installed():
    assert EXE.exists(), "pip install -e . creates the skelbench console script"


def test_skeleton_task_runs_and_leaves_its_row(tmp_path):
    out = tmp_path / "run"
    r = run("task=skeleton", "shape=ellipsoid_fig12", f"hydra.run.dir={out}")
    assert r.returncode == 0, r.stderr
    assert "eps = sum|f|" in r.stdout and "2452 vertices, 4900 triangles" in r.stdout
    row = json.loads((out / "row.json").read_text())
    assert row["shape"] == "ellipsoid_fig12" and row["triangles"] == 4900
    assert row["eps"] <= 1e-6 * row["bbox_diagonal"] * row["vertices"]
    assert row["t_skeleton_s"] > 0 and row["self_intersections"] == 0


def one_line_error(r, fragment):
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("skelbench: error: "), r.stderr
    assert fragment in lines[0]
    assert "Traceback" not in r.stderr + r.stdout


def test_missing_mesh_file_is_one_line(tmp_path):
    one_line_error(run("shape=file", f"shape.path={tmp_path / 'nope.obj'}", f"hydra.run.dir={tmp_path}"), "no such file")


def test_garbage_mesh_file_is_one_line(tmp_path):
    p = tmp_path / "junk.off"
    p.write_text("not a mesh")
    one_line_error(run("shape=file", f"shape.path={p}", f"hydra.run.dir={tmp_path}"), "junk.off")


def test_open_mesh_file_is_one_line(tmp_path):
    p = tmp_path / "open.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    one_line_error(run("shape=file", f"shape.path={p}", f"hydra.run.dir={tmp_path}"), "open")


def test_foreign_targets_are_refused(tmp_path):
    one_line_error(run("shape=file", "shape._target_=os.system", "shape.path=x", f"hydra.run.dir={tmp_path}"),
                   "only skelbench.")


def test_unknown_skeleton_parameter_value_is_one_line(tmp_path):
    one_line_error(run("shape=ellipsoid_fig12", "skeleton.pole=nearest", f"hydra.run.dir={tmp_path}"), "pole variant")


def test_deform_run_writes_its_row_and_mesh(tmp_path):
    out, res = tmp_path / "run", tmp_path / "res"
    r = run("shape=ellipsoid", "shape.n_lon=40", "shape.n_lat=21", "method=ssd", f"results_dir={res}",
            f"hydra.run.dir={out}")
    assert r.returncode == 0, r.stderr
    row = json.loads((out / "row.json").read_text())
    for k in ("method", "shape", "pose", "status", "eps", "eps_signed", "eps_mean", "eps_rel", "self_intersections",
              "self_intersections_new", "t_skeleton_s", "t_precompute_s", "t_deform_s", "git_commit", "machine",
              "versions", "thickness_mean", "volume_change", "detail_error"):
        assert k in row, k
    assert (row["method"], row["shape"], row["pose"], row["status"]) == ("ssd", "ellipsoid", "bend30", "ok")
    assert (res / "rows" / f"{row['key']}.json").exists() and (res / "meshes" / f"{row['key']}.ply").exists()


def test_any_mesh_file_runs_with_the_automatic_rig(tmp_path):
    from skelbench import save_mesh
    from skelbench.geometry.shapes import capsule

    p = save_mesh(capsule(squash=0.5), tmp_path / "c.obj")
    r = run("shape=file", f"shape.path={p}", "method=variational", "pose=identity", f"results_dir={tmp_path / 'r'}",
            f"hydra.run.dir={tmp_path / 'o'}")
    assert r.returncode == 0, r.stderr
    row = json.loads((tmp_path / "o" / "row.json").read_text())
    assert row["status"] == "ok" and row["eps"] < 1e-6 * row["bbox_diagonal"] * row["vertices"]


def compose(overrides):
    from hydra import compose as hcompose
    from hydra import initialize_config_dir

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return hcompose(config_name="config", overrides=overrides)


SHAPES = sorted(p.stem for p in (ROOT / "conf" / "shape").glob("*.yaml"))
REGISTRY_SHAPES = {p.stem for p in (ROOT / "conf" / "shape").glob("*.yaml") if "skelbench.geometry.data.load" in p.read_text()}


@pytest.mark.parametrize("shape", [s for s in SHAPES if s not in ("file", "armadillo_346k")])
@pytest.mark.filterwarnings("ignore")
def test_every_shape_config_builds_a_valid_mesh(shape):
    from conftest import have_data
    from skelbench.harness.app import job_from_config

    if shape in REGISTRY_SHAPES and not have_data():
        pytest.skip(NO_DATA)
    m = job_from_config(compose([f"shape={shape}"])).build_shape()
    assert m.n_faces > 0 and m.signed_volume > 0


@requires_data
def test_file_shape_loads_a_path():
    from skelbench.harness.app import job_from_config
    from skelbench.geometry.data import fetch

    m = job_from_config(compose(["shape=file", f"shape.path={fetch('homer')}"])).build_shape()
    assert m.n_vertices == 6002


@pytest.mark.parametrize("skeleton", sorted(p.stem for p in (ROOT / "conf" / "skeleton").glob("*.yaml")))
def test_every_skeleton_config_is_accepted_by_extract_skeleton(skeleton):
    import inspect

    from omegaconf import OmegaConf

    from skelbench import extract_skeleton

    params = OmegaConf.to_container(compose([f"skeleton={skeleton}"]).skeleton)
    assert set(params) <= set(inspect.signature(extract_skeleton).parameters)


def test_unknown_config_choices_are_one_line(tmp_path):
    one_line_error(run("method=nope", f"hydra.run.dir={tmp_path}"), "unknown method 'nope'")
    one_line_error(run("method=varitional", f"hydra.run.dir={tmp_path}"), "unknown method 'varitional' (did you mean 'variational'?)")
    one_line_error(run("-m", "method=ssd", "shape=ellipsoid,nowhere", f"hydra.sweep.dir={tmp_path}"), "unknown shape 'nowhere'")


def test_a_rig_outside_the_mesh_is_one_line(tmp_path):
    p = tmp_path / "far.yaml"
    p.write_text("joints: {a: [5, 5, 5], b: [6, 5, 5]}\nbones: [{name: away, from: a, to: b}]\n")
    one_line_error(run("shape=ellipsoid", "rig=file", f"rig.figure.path={p}", "pose=identity", f"hydra.run.dir={tmp_path}"),
                   "lies entirely outside the mesh")


def test_a_bad_pose_is_one_line(tmp_path):
    one_line_error(run("shape=ellipsoid", "pose.bones.right.angle_deg=nan", f"hydra.run.dir={tmp_path}"), "finite")
    one_line_error(run("shape=ellipsoid", "+pose.bones.nope.angle_deg=3", "+pose.bones.nope.axis=[0,0,1]",
                       f"hydra.run.dir={tmp_path}"), "unknown bone 'nope'")


def test_a_bad_method_parameter_is_one_line(tmp_path):
    one_line_error(run("shape=ellipsoid", "method=homotopy", "method.levels=0", f"hydra.run.dir={tmp_path}"),
                   "homotopy needs levels >= 1")
