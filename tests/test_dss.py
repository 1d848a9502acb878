"""Displaced subdivision surfaces (docs/methods.md §5): encode, decode, deform the control mesh."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import NO_DATA, requires_data
import skelbench
from skelbench.geometry.dss import encode, encoding_error, subdivision_matrix, surface_distance
from skelbench.geometry.mesh import Mesh
from skelbench.reconstruction.variational import precompute, reconstruct
from skelbench.rigging.rig import Pose


def test_subdivision_matrix_equals_repeated_loop():
    import igl

    from skelbench.geometry.shapes import ellipsoid

    m = ellipsoid(12, 7)
    S, F2 = subdivision_matrix(m.F, m.n_vertices, 2)
    V2, G2 = igl.loop(m.V, m.F, 2)
    np.testing.assert_allclose(S @ m.V, V2, atol=1e-14)
    np.testing.assert_array_equal(F2, G2)


@pytest.fixture(scope="module")
def bunny():
    from conftest import have_data

    if not have_data():
        pytest.skip(NO_DATA)
    from skelbench.geometry import data

    m = data.load("bunny_3485v")
    return m, encode(m, target_faces=800, levels=2)


@requires_data
def test_encoding_is_accurate_and_closed(bunny):
    m, d = bunny
    assert d.control.n_faces == 800 and len(d.faces) == 800 * 16
    err = encoding_error(d, m)
    assert err["hausdorff_rel"] < 0.012 and err["rms_rel"] < 0.0012  # measured 0.0062 / 0.00058; margin 2x
    assert d.info["hits"] > 0.99  # measured 1.0: every vertex displaced by a ray hit


@requires_data
def test_identity_pose_through_the_control_mesh_reproduces_the_dense_mesh(bunny):
    """Encode → deform C0 with the identity pose (variational) → decode: the dense mesh within the encoding error."""
    from skelbench.rigging.rig import two_bone_rig

    m, d = bunny
    C0 = d.control
    setup = skelbench.build_setup(shape=C0, figure=two_bone_rig(C0.V), weights={"kind": "distance"})
    C = reconstruct(precompute(C0, setup.skel), setup.deformed_skeleton(Pose.identity(setup.rig)))
    np.testing.assert_allclose(C, C0.V, atol=1e-10)
    h, r = surface_distance(Mesh(d.decode(C), d.faces), m)
    err = encoding_error(d, m)
    assert h <= err["hausdorff_rel"] + 1e-9 and r <= err["rms_rel"] + 1e-9


def test_deforming_the_dss_follows_the_dense_deformation():
    """Fig. 13's bend on the dense ellipsoid vs on its DSS (1.2K control triangles, 2 Loop levels)."""
    dense = skelbench.build_setup(shape="ellipsoid_fig13").mesh
    d = encode(dense, target_faces=1200, levels=2)

    def deform(mesh):
        setup = skelbench.build_setup(shape=mesh, rig="auto")
        pose = Pose.from_spec(setup.rig, {"bones": {"right": {"axis": [0, 1, 0], "angle_deg": 30}}})
        return reconstruct(precompute(mesh, setup.skel), setup.deformed_skeleton(pose))

    Xd = Mesh(deform(dense), dense.F)
    Xs = Mesh(d.decode(deform(d.control)), d.faces)
    h, r = surface_distance(Xs, Xd)
    err = encoding_error(d, dense)
    # measured: encoding error 2.6e-4 / 7.4e-5 (Hausdorff / RMS of the diagonal); after the bend the DSS
    # and the dense result differ by 1.0e-2 / 1.9e-3 (the coarse skeleton bends differently); margin 2x
    assert r < 4e-3 and h < 2e-2, (h, r, err)


@requires_data
def test_armadillo_346k_is_the_loop_stand_in_or_the_verified_stanford_file(tmp_path, monkeypatch):
    import shutil

    from skelbench import DataError
    from skelbench.geometry import data
    from skelbench.geometry.shapes import armadillo_346k

    # a data folder holding a file named like the Stanford original but with other content: refused by hash
    for e in ("armadillo",):
        shutil.copy(data.fetch(e), tmp_path / data.REGISTRY[e].filename)
    (tmp_path / data.REGISTRY["armadillo_stanford"].filename).write_bytes(b"not the Stanford file")
    monkeypatch.setenv("SKELBENCH_DATA_DIR", str(tmp_path))
    with pytest.raises(DataError, match="expected"):
        armadillo_346k()
    (tmp_path / data.REGISTRY["armadillo_stanford"].filename).unlink()
    assert armadillo_346k().n_faces == 345928  # without it: one Loop step of the libigl Armadillo


def test_dss_is_one_override_on_any_shape(tmp_path):
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    exe = Path(sys.executable).parent / "skelbench"
    r = subprocess.run([str(exe), "shape=ellipsoid", "dss=on", "dss.target_faces=1000", "dss.levels=2",
                        "method=variational_evolved", f"results_dir={tmp_path / 'r'}", f"hydra.run.dir={tmp_path / 'o'}"],
                       capture_output=True, text=True, env=os.environ.copy(), timeout=300)
    assert r.returncode == 0, r.stderr
    row = json.loads((tmp_path / "o" / "row.json").read_text())
    assert row["dss"] is True and row["dss_control_faces"] == 1000 and row["dss_fine_faces"] == 16000
    assert row["triangles"] == 1000  # the method (and evolution 9) ran on the control mesh
    assert row["dss_hausdorff_rel"] < 0.01 and row["evolution_iterations"] >= 1
    assert (tmp_path / "r" / "meshes" / f"{row['key']}_fine.ply").exists()
