"""Every config-group entry composes and instantiates (shape entries: tests/test_app.py)."""
from __future__ import annotations

import importlib

import numpy as np
import pytest

from conftest import NO_DATA, have_data
from helpers import RIG_MESH, ROOT
from skelbench.rigging.rig import Pose, build_figure
from skelbench.geometry.shapes import ellipsoid


def compose(overrides, hydra=False):
    from hydra import compose as hcompose
    from hydra import initialize_config_dir

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return hcompose(config_name="config", overrides=overrides, return_hydra_config=hydra)


def entries(group):
    return sorted(p.stem for p in (ROOT / "conf" / group).glob("*.yaml"))


def to_dict(node):
    from omegaconf import OmegaConf

    return OmegaConf.to_container(node, resolve=True)


@pytest.mark.parametrize("rig", entries("rig"))
def test_every_rig_builds_a_figure_and_weights(rig):
    from skelbench import extract_skeleton
    from skelbench.rigging.skinning import setup_weights

    cfg = compose([f"rig={rig}"] + ([f"rig.figure.path={ROOT}/tests/data/chain.yaml"] if rig == "file" else []))
    fig = to_dict(cfg.rig.figure)
    if fig["kind"] in ("registry", "builtin"):
        if not have_data():
            pytest.skip(NO_DATA)
        from skelbench.geometry import data

        mesh = data.load(RIG_MESH[rig])  # the registry mesh the figure's coordinates belong to
    else:
        mesh = ellipsoid(30, 16)
    r = build_figure(mesh.V, **fig)
    from skelbench.rigging.rig import check_rig

    check_rig(mesh, r)  # every bone of every shipped figure is inside its mesh
    skel = extract_skeleton(mesh)
    W_mesh, W_skel = setup_weights(mesh.V, mesh.F, skel.centers, r, **to_dict(cfg.rig.weights))
    assert W_mesh.shape == (mesh.n_vertices, r.n_bones) and W_skel.shape == W_mesh.shape
    np.testing.assert_allclose(W_mesh.sum(axis=1), 1.0, atol=1e-12)
    # every bone of a shipped figure leads somewhere: its largest weight (measured minimum over the
    # bones: Homer 0.40, dragon 0.46, horse 0.40, Armadillo 0.22 (neck), libigl's elephant 0.074
    # (its short spine bones), arm and the two-bone figures higher)
    floor = 0.3 if rig in ("homer", "dragon", "horse") else 0.05
    assert W_mesh.max(axis=0).min() > floor, r.names[int(W_mesh.max(axis=0).argmin())]


@pytest.mark.parametrize("pose", entries("pose"))
def test_every_pose_is_valid_for_its_rig(pose):
    from skelbench.rigging.rig import two_bone_rig

    owner = pose.split("_")[0]  # a character's poses are named <rig>_<pose>
    if (ROOT / "conf" / "rig" / f"{owner}.yaml").exists():
        fig = to_dict(compose([f"rig={owner}"]).rig.figure)
        if fig["kind"] == "registry" and not have_data():
            pytest.skip(NO_DATA)
        rig = build_figure(None, **fig)
    else:
        rig = two_bone_rig(ellipsoid(20, 11).V)
    p = Pose.from_spec(rig, to_dict(compose([f"pose={pose}"]).pose))
    assert p.rotations.shape == (rig.n_bones, 3, 3)


@pytest.mark.parametrize("dss", entries("dss"))
def test_every_dss_entry_composes(dss):
    cfg = compose([f"dss={dss}"])
    assert cfg.dss.enabled == (dss == "on")


@pytest.mark.parametrize("method", entries("method"))
def test_every_method_instantiates(method):
    from skelbench.harness.app import job_from_config
    from skelbench.method import Method

    m = job_from_config(compose([f"method={method}"], hydra=True)).build_method()
    assert isinstance(m, Method) and m.name == method


@pytest.mark.parametrize("experiment", entries("experiment"))
def test_every_experiment_composes_with_a_method_sweep(experiment):
    cfg = compose([f"experiment={experiment}"], hydra=True)
    methods = str(cfg.hydra.sweeper.params.method).split(",")
    assert set(methods) <= set(entries("method")) and len(methods) >= 5
    assert cfg.results_dir == f"results/{experiment}"


@pytest.mark.parametrize("launcher", entries("hydra/launcher"))
def test_every_launcher_composes_and_its_plugin_imports(launcher):
    cfg = compose([f"hydra/launcher={launcher}"], hydra=True)
    module, _, cls = cfg.hydra.launcher._target_.rpartition(".")
    assert hasattr(importlib.import_module(module), cls)


def test_every_skeleton_entry_composes():
    import inspect

    from skelbench import extract_skeleton

    for s in entries("skeleton"):
        assert set(to_dict(compose([f"skeleton={s}"]).skeleton)) <= set(inspect.signature(extract_skeleton).parameters)
