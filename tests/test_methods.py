"""The contract every method plugin keeps, parametrised over every yaml in conf/method/ and over
both skeleton deformers (SSD, ARAP): any method combines with either."""
from __future__ import annotations


import numpy as np
import pytest

from conftest import ROOT
from skelbench.method import Method
from skelbench.rig import Pose

METHODS = sorted(p.stem for p in (ROOT / "conf" / "method").glob("*.yaml"))


def compose(overrides):
    from hydra import compose as hcompose
    from hydra import initialize_config_dir

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return hcompose(config_name="config", overrides=overrides)


@pytest.fixture(scope="module", params=["ssd", "arap"])
def setup(small_setup, request):
    from skelbench.skeleton_deformer import DEFORMERS

    return small_setup.with_deformer(DEFORMERS[request.param]())


def method(name) -> Method:
    from skelbench.app import build_method

    return build_method(compose([f"method={name}"]))


def bend(rig, deg=40.0):
    return Pose.from_spec(rig, {"bones": {"right": {"axis": [0, 1, 0], "angle_deg": deg}}})


def test_every_method_module_has_a_yaml():
    mods = {p.stem for p in (ROOT / "methods").glob("*.py") if p.stem != "__init__"}
    targets = {(ROOT / "conf" / "method" / f"{n}.yaml").read_text().split("methods.")[1].split(".")[0] for n in METHODS}
    assert mods == targets


@pytest.mark.parametrize("name", METHODS)
def test_identity_pose_gives_the_rest_mesh(setup, name):
    m = method(name)
    V = m.deform(m.precompute(setup), Pose.identity(setup.rig))
    err = np.abs(V - setup.mesh.V).max() / setup.mesh.bbox_diagonal
    assert err <= m.rest_tolerance, (name, err)


@pytest.mark.parametrize("name", METHODS)
def test_rigid_motion_gives_that_rigid_motion(setup, name):
    m = method(name)
    st = m.precompute(setup)
    V_id = m.deform(st, Pose.identity(setup.rig))
    rng = np.random.default_rng(7)
    Q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    Q *= np.sign(np.linalg.det(Q))
    t = rng.normal(size=3)
    V = m.deform(st, Pose.rigid(setup.rig, Q, t))
    np.testing.assert_allclose(V, V_id @ Q.T + t, atol=1e-8 * setup.mesh.bbox_diagonal, rtol=0)


@pytest.mark.parametrize("name", METHODS)
def test_output_is_float64_n_by_3_deterministic_and_inputs_untouched(setup, name):
    m = method(name)
    pose = bend(setup.rig)
    snap = {k: np.array(getattr(setup, k)) for k in ("W_mesh", "W_skel")}
    V0, S0, R0 = np.array(setup.mesh.V), np.array(setup.skel.centers), np.array(pose.rotations)
    st = m.precompute(setup)
    a = m.deform(st, pose)
    b = m.deform(m.precompute(setup), pose)
    assert a.shape == setup.mesh.V.shape and a.dtype == np.float64 and np.isfinite(a).all()
    np.testing.assert_array_equal(a, b)  # deterministic: the same bits from a fresh precompute
    np.testing.assert_array_equal(setup.mesh.V, V0)
    np.testing.assert_array_equal(setup.skel.centers, S0)
    np.testing.assert_array_equal(pose.rotations, R0)
    for k, v in snap.items():
        np.testing.assert_array_equal(getattr(setup, k), v)


@pytest.mark.parametrize("name", METHODS)
def test_deform_verbose_agrees_with_deform(setup, name):
    m = method(name)
    st = m.precompute(setup)
    V, info = m.deform_verbose(st, bend(setup.rig))
    np.testing.assert_array_equal(V, m.deform(st, bend(setup.rig)))
    assert isinstance(info, dict)
