"""Motion sequences (skelbench.rigging.motion): keyframes with slerp and easing, BVH read/write with
a joint map, root motion and rest-direction alignment, the shipped conf/motion entries, the errors."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import NO_DATA, have_data, requires_data
from helpers import ROOT
from skelbench.errors import RigError
from skelbench.geometry.rotations import axis_angle, matrix_axis_angle, quaternion_matrices
from skelbench.geometry.shapes import ellipsoid
from skelbench.harness.config import entries, load_entry
from skelbench.rigging.motion import (EASINGS, ROOT_JOINT, Sequence, check_motion_rig, from_keyframes, load_motion,
                                      read_bvh, sequence_transforms, write_bvh)
from skelbench.rigging.rig import Pose, build_figure, forward_kinematics, load_rig

DATA = ROOT / "tests" / "data" / "motion"
BIPED_MAP = {"Hips": ["spine", "pelvis_l"], "Spine": ["neck", "clavicle"], "Neck": None, "LeftArm": "upper_arm",
             "LeftForeArm": "forearm", "LeftUpLeg": "thigh", "LeftLeg": "shin"}


def auto_rig():
    """The automatic two-bone figure (conf/rig/auto.yaml) on a small ellipsoid of Fig. 13's proportions."""
    V = ellipsoid(40, 21, axes=(1.0, 0.5, 0.25)).V
    return build_figure(V, **load_entry("rig", "auto")["figure"])


def builtin(name):
    return build_figure(None, "builtin", name=name)


def biped():
    return load_rig(DATA / "biped.yaml")


def bend(easing="linear", angle=60.0, frames=61, **extra):
    return {"kind": "keyframes", "fps": 30, "frames": frames, "easing": easing,
            "keys": [{"time": 0.0, "bones": {}},
                     {"time": 2.0, "bones": {"right": {"axis": [0, 1, 0], "angle_deg": angle}}}], **extra}


def random_rotation(seed):
    Q = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))[0]
    return Q * np.sign(np.linalg.det(Q))


def angles_deg(R):
    return np.rad2deg(matrix_axis_angle(R)[1])


def bvh_frames(path):
    """The motion lines of a BVH file as numbers (an independent reading of the file)."""
    lines = Path(path).read_text().splitlines()
    i = next(i for i, s in enumerate(lines) if s.startswith("Frame Time"))
    return np.loadtxt(lines[i + 1:], ndmin=2)


def euler(order, degs):
    """Local rotation of BVH rotation channels ``order`` (e.g. 'ZXY') with angles in degrees: the
    product of the elementary rotations in the order listed."""
    R = np.eye(3)
    for ax, a in zip(order, degs):
        R = R @ axis_angle(np.eye(3)["XYZ".index(ax)], a)
    return R


# ---------------------------------------------------------------------------- keyframes
def test_keyframes_pass_through_their_keys_exactly():
    rig = builtin("homer")
    M = random_rotation(3)
    keys = [{"time": 0.0, "bones": {"head": {"axis": [0, 1, 0], "angle_deg": 25}}, "translation": [0.0, 0.01, 0.0]},
            {"frame": 7, "bones": {"upper_arm_l": {"quaternion": [0.9, 0.1, -0.3, 0.2]},
                                   "head": {"matrix": M.tolist()}}},
            {"time": 0.5, "bones": {"forearm_l": {"axis": [0, 0, 1], "angle_deg": 35}}, "translation": [0.02, 0, 0]},
            {"time": 1.0, "bones": {}}]
    seq = from_keyframes(rig, {"fps": 30, "frames": 31, "easing": "smoothstep", "keys": keys}, name="k")
    for key in keys:
        k = key.get("frame", round(key.get("time", 0) * 30))
        p = Pose.from_spec(rig, {"bones": key["bones"], "translation": key.get("translation", [0, 0, 0])})
        np.testing.assert_array_equal(seq.rotations[k], p.rotations)  # the key's own matrices, bit for bit
        np.testing.assert_array_equal(seq.translations[k], p.translation)
    np.testing.assert_array_equal(seq.rotations[7][rig.index("head")], M)
    assert seq.bones == rig.names and len(seq) == 31 and seq.fps == 30.0
    np.testing.assert_allclose(seq.times, np.arange(31) / 30, rtol=0, atol=0)


def test_intermediate_frames_are_rotations_and_the_midpoint_is_the_half_angle():
    rig = auto_rig()
    seq = from_keyframes(rig, bend("linear"))
    R = seq.rotations
    np.testing.assert_allclose(np.swapaxes(R, -1, -2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-14)
    np.testing.assert_allclose(R[30, 1], axis_angle([0, 1, 0], 30.0), atol=1e-15)  # slerp midpoint = half angle
    np.testing.assert_allclose(angles_deg(R[:, 1]), np.arange(61), atol=1e-11)  # linear: 1° per frame
    axes = matrix_axis_angle(R[1:, 1])[0]
    np.testing.assert_allclose(axes, np.tile([0, 1, 0], (60, 1)), atol=1e-12)  # one fixed axis
    np.testing.assert_array_equal(R[:, 0], np.broadcast_to(np.eye(3), (61, 3, 3)))  # the bone no key moves


@pytest.mark.parametrize("name", sorted(EASINGS))
def test_easing_endpoints_and_profile(name):
    e = EASINGS[name]
    s = np.linspace(0.0, 1.0, 201)
    w = e(s)
    assert e(np.array(0.0)) == 0.0 and e(np.array(1.0)) == 1.0  # exactly
    assert (np.diff(w) >= -1e-15).all() and w.min() >= 0.0 and w.max() <= 1.0  # monotone, in [0, 1]
    # a 0° → 60° segment over 60 frames turns by 60·e(k/60) at frame k (slerp about one axis)
    seq = from_keyframes(auto_rig(), bend(name))
    np.testing.assert_allclose(angles_deg(seq.rotations[:, 1]), 60.0 * e(np.arange(61) / 60), atol=1e-11)


def test_smooth_easings_have_zero_velocity_at_the_keys():
    for name in ("smoothstep", "ease_in_out", "smootherstep", "sine"):
        a = angles_deg(from_keyframes(auto_rig(), bend(name, frames=61)).rotations[:, 1])
        assert a[1] - a[0] < 0.05 and a[60] - a[59] < 0.05, name  # linear: 1° a frame


def test_a_key_easing_applies_to_the_segment_it_starts():
    spec = {"fps": 10, "easing": "linear",
            "keys": [{"frame": 0, "bones": {}},
                     {"frame": 10, "easing": "hold", "bones": {"right": {"axis": [0, 1, 0], "angle_deg": 40}}},
                     {"frame": 20, "bones": {}}]}
    seq = from_keyframes(auto_rig(), spec)
    assert len(seq) == 21  # a frame count, not a time: the spec sets no length, so it ends at the last key (frame 20)
    a = angles_deg(seq.rotations[:, 1])
    np.testing.assert_allclose(a[:11], 4.0 * np.arange(11), atol=1e-11)  # linear into key 1
    np.testing.assert_allclose(a[10:20], 40.0, atol=1e-11)  # held until key 2
    assert a[20] == 0.0


def test_frames_outside_the_keys_hold_them_and_duration_counts_frames():
    def key(t, a):
        return {"time": t, "bones": {"right": {"axis": [0, 1, 0], "angle_deg": a}}}

    spec = {"fps": 20, "duration": 1.5, "keys": [key(0.25, 10), key(0.75, 20)]}
    seq = from_keyframes(auto_rig(), spec)
    assert len(seq) == 31  # 1.5 s at 20 fps, both ends
    a = angles_deg(seq.rotations[:, 1])
    np.testing.assert_allclose(a[:6], 10.0, atol=1e-11)
    np.testing.assert_allclose(a[15:], 20.0, atol=1e-11)


def test_slerp_takes_the_short_way_and_ignores_the_quaternion_sign():
    rig = auto_rig()
    spec = {"fps": 10, "keys": [{"frame": 0, "bones": {"right": {"quaternion": [1, 0, 0, 0]}}},
                                {"frame": 10, "bones": {"right": {"quaternion": [-1, 0, 0, 0]}}}]}
    np.testing.assert_allclose(from_keyframes(rig, spec).rotations[:, 1], np.broadcast_to(np.eye(3), (11, 3, 3)),
                               atol=1e-15)
    spec = {"fps": 10, "keys": [{"frame": 0, "bones": {}},
                                {"frame": 10, "bones": {"right": {"axis": [0, 1, 0], "angle_deg": 350}}}]}
    R = from_keyframes(rig, spec).rotations[:, 1]
    np.testing.assert_allclose(R[5], axis_angle([0, 1, 0], -5.0), atol=1e-15)  # −10° the short way, not +175°


def test_poses_and_vectorised_transforms_match_forward_kinematics():
    rig = builtin("armadillo")
    seq = load_motion(rig, load_entry("motion", "armadillo_gymnastics"))
    poses = seq.poses()
    assert len(poses) == len(seq) and all(isinstance(p, Pose) for p in poses)
    np.testing.assert_array_equal(seq.pose(-1).rotations, seq.rotations[-1])
    R, t = sequence_transforms(rig, seq)
    for k in (0, 11, 30, len(seq) - 1):
        Rk, tk = forward_kinematics(rig, seq.pose(k))
        np.testing.assert_allclose(R[k], Rk, atol=1e-15)
        np.testing.assert_allclose(t[k], tk, atol=1e-15)
    with pytest.raises(RigError, match="has frames 0..72"):
        seq.pose(73)


# ---------------------------------------------------------------------------- BVH write → read
def _roundtrip(rig, seq, tmp_path):
    path = write_bvh(seq, rig, tmp_path / "m.bvh")
    back = read_bvh(path, rig, root_motion=True, root_origin="rest")
    assert len(back) == len(seq) and back.fps == pytest.approx(seq.fps, rel=1e-15) and back.bones == rig.names
    return back


def _random_sequence(rig, T=20, seed=0):
    rng = np.random.default_rng(seed)
    Q = quaternion_matrices(rng.normal(size=(T, rig.n_bones, 4)))
    # the ZXY order's gimbal lock on every bone: written in ZXY, frame 5 would read back 1.7e-9 off (pybvh's
    # extraction switches to its locked branch below cos 1e-7); the writer picks a better order per bone
    Q[3] = axis_angle([1, 0, 0], 90.0)
    Q[4] = axis_angle([0, 0, 1], -90.0)
    Q[5] = axis_angle([1, 0, 0], 89.9999999)
    return Sequence("random", 24.0, np.arange(T) / 24.0, Q, rng.normal(size=(T, 3)), bones=rig.names)


RIGS = {"auto": auto_rig, "homer": lambda: builtin("homer"), "armadillo": lambda: builtin("armadillo"),
        "elephant": lambda: build_figure(None, **load_entry("rig", "elephant")["figure"])}
MOTION_OF = {"auto": "ellipsoid_twist", "homer": "homer_wave", "armadillo": "armadillo_gymnastics",
             "elephant": "elephant_walk"}


@pytest.mark.parametrize("rig_name", [pytest.param(r, marks=requires_data) if r == "elephant" else r for r in RIGS])
def test_bvh_round_trip_on_each_shipped_rig(rig_name, tmp_path):
    rig = RIGS[rig_name]()
    for seq in (load_motion(rig, load_entry("motion", MOTION_OF[rig_name])), _random_sequence(rig)):
        back = _roundtrip(rig, seq, tmp_path)
        # measured: 3e-15 (random rotations, Homer), 2e-16 (shipped motions); acceptance: 1e-9
        assert np.abs(back.rotations - seq.rotations).max() <= 1e-9
        assert np.abs(back.translations - seq.translations).max() <= 1e-12  # 17 digits: exact up to rounding
        np.testing.assert_allclose(back.times, seq.times, rtol=1e-15, atol=1e-15)


def test_written_bvh_is_a_standard_hierarchy(tmp_path):
    rig = builtin("homer")
    seq = load_motion(rig, load_entry("motion", "homer_wave"))
    text = write_bvh(seq, rig, tmp_path / "h.bvh").read_text()
    assert text.startswith(f"HIERARCHY\nROOT {ROOT_JOINT}\n") and f"Frames: {len(seq)}\n" in text
    assert text.count("JOINT ") == rig.n_bones and text.count("End Site") == int(sum(
        1 for b in range(rig.n_bones) if b not in rig.parents))
    import pybvh

    bvh = pybvh.read_bvh_file(tmp_path / "h.bvh", world_up="+y")
    pos = bvh.node_positions()  # pybvh's own forward kinematics of the written file
    R, t = sequence_transforms(rig, seq)
    for b, name in enumerate(rig.names):  # every joint of the file is where the figure puts its bone's head
        np.testing.assert_allclose(pos[:, bvh.node_index[name]], R[:, b] @ rig.heads[b] + t[:, b], atol=1e-12)
    # and a read without root motion keeps the rotations, with zero translation
    plain = read_bvh(tmp_path / "h.bvh", rig)
    np.testing.assert_array_equal(plain.translations, 0.0)
    assert np.abs(plain.rotations - seq.rotations).max() < 1e-12


# ---------------------------------------------------------------------------- BVH read
def test_bvh_joint_rotations_follow_the_channel_order():
    rig = biped()
    seq = read_bvh(DATA / "biped.bvh", rig, joint_map=BIPED_MAP)
    F = bvh_frames(DATA / "biped.bvh")
    cols = {"Hips": (3, "ZXY"), "Spine": (6, "ZXY"), "Neck": (9, "ZXY"), "LeftArm": (12, "XYZ"),
            "LeftForeArm": (15, "XYZ"), "LeftUpLeg": (18, "ZYX"), "LeftLeg": (21, "ZYX")}
    L = {j: np.stack([euler(o, f[c:c + 3]) for f in F]) for j, (c, o) in cols.items()}
    for bone, joint in [("spine", "Hips"), ("pelvis_l", "Hips"), ("neck", "Spine"), ("clavicle", "Spine"),
                        ("upper_arm", "LeftArm"), ("forearm", "LeftForeArm"), ("thigh", "LeftUpLeg"),
                        ("shin", "LeftLeg")]:
        # the BVH hierarchy matches the figure's: each bone's local rotation is its joint's (Q_b = L_j)
        np.testing.assert_allclose(seq.rotations[:, rig.index(bone)], L[joint], atol=1e-14, err_msg=bone)
    assert seq.fps == 30.0 and len(seq) == 4  # Frame Time 0.0333333 is 30 fps (pybvh snaps truncated 1/N)
    np.testing.assert_array_equal(seq.translations, 0.0)


def test_bvh_several_joints_on_one_bone_compose_along_the_chain():
    rig = biped()
    seq = read_bvh(DATA / "biped.bvh", rig, joint_map={**BIPED_MAP, "Neck": "neck"})  # Spine and Neck → neck
    F = bvh_frames(DATA / "biped.bvh")
    want = np.stack([euler("ZXY", f[6:9]) @ euler("ZXY", f[9:12]) for f in F])
    np.testing.assert_allclose(seq.rotations[:, rig.index("neck")], want, atol=1e-14)


def test_bvh_root_motion():
    rig = biped()
    F = bvh_frames(DATA / "biped.bvh")
    seq = read_bvh(DATA / "biped.bvh", rig, joint_map=BIPED_MAP, root_motion=True, scale=0.01)
    np.testing.assert_allclose(seq.translations, 0.01 * (F[:, :3] - F[0, :3]), atol=1e-15)  # from the first frame
    seq = read_bvh(DATA / "biped.bvh", rig, joint_map=BIPED_MAP, root_motion=True, scale=0.01, root_origin="rest")
    np.testing.assert_allclose(seq.translations, 0.01 * (F[:, :3] - [0, 100, 0]), atol=1e-15)  # from the OFFSET
    np.testing.assert_allclose(seq.translations[2], [0.02, 0.01, 0.1], atol=1e-15)
    # the figure's root moves with the BVH root: the pelvis is translated, rotated about itself
    R, t = sequence_transforms(rig, seq)
    np.testing.assert_allclose(R[:, 0] @ rig.heads[0] + t[:, 0], rig.heads[0] + seq.translations, atol=1e-15)


def test_bvh_alignment_points_every_bone_along_its_bvh_segment():
    import pybvh

    rig = biped()
    seq = read_bvh(DATA / "biped.bvh", rig, joint_map=BIPED_MAP, align=True)
    bvh = pybvh.read_bvh_file(DATA / "biped.bvh", world_up="+y")
    P = bvh.node_positions()  # pybvh's forward kinematics: the reference
    R, _ = sequence_transforms(rig, seq)
    seg = {"spine": ("Hips", "Spine"), "pelvis_l": ("Hips", "LeftUpLeg"), "neck": ("Spine", "Neck"),
           "clavicle": ("Spine", "LeftArm"), "upper_arm": ("LeftArm", "LeftForeArm"),
           "forearm": ("LeftForeArm", "EndSiteLeftForeArm"), "thigh": ("LeftUpLeg", "LeftLeg"),
           "shin": ("LeftLeg", "EndSiteLeftLeg")}
    for bone, (a, b) in seg.items():
        i = rig.index(bone)
        d = P[:, bvh.node_index[b]] - P[:, bvh.node_index[a]]
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        fig = R[:, i] @ (rig.tails[i] - rig.heads[i])
        np.testing.assert_allclose(fig / np.linalg.norm(fig, axis=1, keepdims=True), d, atol=1e-14, err_msg=bone)
    # at the BVH's rest frame the figure's hanging arm is lifted into the BVH's T-pose
    i = rig.index("upper_arm")
    np.testing.assert_allclose(R[0, i] @ [0, -1, 0], [1, 0, 0], atol=1e-15)
    # without alignment the arm keeps hanging at rest (Q = L = I at frame 0)
    np.testing.assert_array_equal(read_bvh(DATA / "biped.bvh", rig, joint_map=BIPED_MAP).rotations[0],
                                  np.broadcast_to(np.eye(3), (rig.n_bones, 3, 3)))


def test_bvh_frame_selection():
    rig = biped()
    full = read_bvh(DATA / "biped.bvh", rig, joint_map=BIPED_MAP)
    part = read_bvh(DATA / "biped.bvh", rig, joint_map=BIPED_MAP, start=1, step=2)
    assert len(part) == 2 and part.fps == 15.0
    np.testing.assert_array_equal(part.rotations, full.rotations[1::2])


def test_load_motion_reads_bvh_entries(tmp_path, monkeypatch):
    rig = biped()
    (tmp_path / "walk.bvh").write_bytes((DATA / "biped.bvh").read_bytes())
    monkeypatch.chdir(tmp_path)  # motion.path relative to the working folder
    spec = {**load_entry("motion", "bvh"), "path": "walk.bvh", "joint_map": BIPED_MAP, "root_motion": True,
            "scale": 0.01}
    seq = load_motion(rig, spec)
    assert seq.name == "walk" and len(seq) == 4
    np.testing.assert_allclose(seq.translations[-1], [0, 0, 0.15], atol=1e-15)
    assert load_motion(rig, spec, name="w").name == "w"


# ---------------------------------------------------------------------------- shipped entries
MOTIONS = [m for m in entries("motion") if m != "bvh"]


def _rig_for(spec):
    name = spec["rig"] if isinstance(spec["rig"], str) else spec["rig"][0]
    fig = load_entry("rig", name)["figure"]
    if fig["kind"] == "registry" and not have_data():
        pytest.skip(NO_DATA)
    return build_figure(ellipsoid(40, 21, axes=(1.0, 0.5, 0.25)).V if fig["kind"] == "two_bone" else None, **fig)


@pytest.mark.parametrize("motion", MOTIONS)
def test_every_shipped_motion_loads_for_its_rig(motion):
    spec = load_entry("motion", motion)
    rigs = [spec["rig"]] if isinstance(spec["rig"], str) else spec["rig"]
    assert motion.split("_")[0] in ("ellipsoid", *rigs)  # named <rig>_<gesture> (the ellipsoid: rig auto)
    assert all((ROOT / "conf" / "rig" / f"{r}.yaml").exists() for r in rigs)
    rig = _rig_for(spec)
    seq = load_motion(rig, spec, name=motion)
    assert len(seq) >= 60 and seq.fps == 30.0 and seq.n_bones == rig.n_bones and seq.name == motion
    R = seq.rotations  # (the Sequence refuses non-rotations; the margin here is rounding)
    assert np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max() < 1e-14 and np.linalg.det(R).min() > 1 - 1e-14
    for k in (0, -1):  # every shipped motion starts and ends at rest (a loop for the videos)
        np.testing.assert_array_equal(R[k], np.broadcast_to(np.eye(3), R[k].shape))
    assert np.abs(np.diff(R, axis=0)).max() < 0.1  # no jumps: measured max 0.078 a frame (elephant, Homer), a flip ~1
    check_motion_rig(spec, rigs[0], motion)


def test_ellipsoid_motions_bend_and_twist_the_right_bone():
    rig = auto_rig()
    b = rig.index("right")
    bend_ = load_motion(rig, load_entry("motion", "ellipsoid_bend"))
    np.testing.assert_array_equal(bend_.rotations[30, b], axis_angle([0, 1, 0], 60.0))
    assert angles_deg(bend_.rotations[:, b]).max() == pytest.approx(60.0, abs=1e-12)
    twist = load_motion(rig, load_entry("motion", "ellipsoid_twist"))
    axis, ang = matrix_axis_angle(twist.rotations[1:60, b])
    d = (rig.tails[b] - rig.heads[b]) / np.linalg.norm(rig.tails[b] - rig.heads[b])
    assert np.abs(np.cross(axis, d)).max() < 1e-12  # about the bone's own axis: a twist
    assert np.rad2deg(ang).max() == pytest.approx(90.0, abs=1e-12)


# ---------------------------------------------------------------------------- errors
def _keys(*keys, **extra):
    return {"kind": "keyframes", "fps": 30, "keys": list(keys), **extra}


R0 = {"time": 0.0, "bones": {}}
R1 = {"time": 1.0, "bones": {"right": {"axis": [0, 1, 0], "angle_deg": 30}}}
NOT_ROT = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.2, 1.0]]
KEYFRAME_ERRORS = [
    (_keys(R0, {"time": 1.0, "bones": {"right": {"matrix": NOT_ROT}}}), r"key 1 \(time 1 s\).*is not a rotation"),
    (_keys(R0, {"time": 1.0, "bones": {"right": {"quaternion": [0, 0, 0, 0]}}}), r"key 1 .*quaternion"),
    (_keys(R0, {"time": 1.0, "bones": {"right": {"axis": [0, 0, 0], "angle_deg": 5}}}), r"key 1 .*axis"),
    (_keys(R0, {"time": 1.0, "bones": {"elbow": {"axis": [0, 1, 0], "angle_deg": 5}}}),
     r"key 1 .*unknown bone 'elbow'"),
    (_keys(R0, R1, frames=0), "has zero frames"),
    (_keys(R0, R1, duration=0.0), "has zero frames"),
    (_keys(R0, R1, easing="bouncy"), "unknown easing 'bouncy'; use one of linear"),
    (_keys(R0, {**R1, "easing": "elastic"}), r"key 1 .*unknown easing 'elastic'"),
    (_keys(R1, R0), r"key 1 \(time 0 s\) is not after key 0 .*keys out of time order"),
    (_keys(R0, R1, {**R1}), r"key 2 .*keys out of time order"),
    (_keys(R0, {**R1, "time": 0.51}), "falls between frames 15 and 16 at 30 fps"),
    (_keys(R0, R1, frames=20), r"key 1 \(frame 30\) lies after the last frame \(19\)"),
    (_keys(R0, {"time": 1.0, "bones": {"right": {"axis": [0, 1, 0], "angle_deg": 180}}}), "turns by 180°"),
    (_keys(), "no keys"),
    (_keys(R0, {"time": 1.0, "bone": {}}), r"unknown fields \['bone'\]"),
    (_keys(R0, {"time": 1.0, "frame": 30}), "exactly one of time"),
    (_keys(R0, frames=3, duration=1.0), "frames or duration, not both"),
    (_keys(R0, fps=0), "fps must be > 0"),
    (_keys(R0, lenght=3), r"unknown keys \['lenght'\]"),
    ({"kind": "key_frames"}, "unknown kind 'key_frames'; use kind: keyframes or kind: bvh"),
    ({"kind": "bvh", "path": "???"}, "motion.path is not set"),
    ({"kind": "bvh", "path": "nowhere.bvh"}, "no such BVH file"),
    ({"kind": "bvh", "path": str(DATA / "biped.bvh"), "scale": 1, "joint_mapp": {}}, r"unknown keys \['joint_mapp'\]"),
]


@pytest.mark.parametrize("spec,msg", KEYFRAME_ERRORS)
def test_motion_spec_errors_are_one_clear_line(spec, msg):
    with pytest.raises(RigError, match=msg) as e:
        load_motion(auto_rig(), spec)
    assert "\n" not in str(e.value)


BVH_ERRORS = [
    ({k: v for k, v in BIPED_MAP.items() if k != "LeftLeg"},
     r"BVH joint 'LeftLeg' is not in motion.joint_map and the rig has no bone of that name; map it "
     r"\(joint_map: \{LeftLeg: \w+\}\) or drop it \(joint_map: \{LeftLeg: null\}\)"),
    ({**BIPED_MAP, "LeftLeg": "calf"},
     r"maps BVH joint 'LeftLeg' to bone 'calf'.*which the rig lacks; its bones are spine"),
    ({**BIPED_MAP, "LeftFoot": "shin"}, r"names BVH joint 'LeftFoot'.*which the file lacks; its joints are Hips"),
    ({**BIPED_MAP, "LeftUpLeg": "neck"}, r"'Spine' and 'LeftUpLeg' both map to bone 'neck' but neither is an ancestor"),
]


@pytest.mark.parametrize("joint_map,msg", BVH_ERRORS)
def test_bvh_mapping_errors_are_one_clear_line(joint_map, msg):
    with pytest.raises(RigError, match=msg) as e:
        read_bvh(DATA / "biped.bvh", biped(), joint_map=joint_map)
    assert "\n" not in str(e.value)


def test_bvh_file_errors(tmp_path):
    text = (DATA / "biped.bvh").read_text()
    head = text[:text.index("Frames:")]
    (tmp_path / "empty.bvh").write_text(head + "Frames: 0\nFrame Time: 0.0333333\n")
    two = head.replace("CHANNELS 3 Zrotation Yrotation Xrotation", "CHANNELS 2 Zrotation Yrotation", 1)
    (tmp_path / "broken.bvh").write_text(two + "Frames: 1\nFrame Time: 0.04\n" + " ".join(["0"] * 23) + "\n")
    for name, msg in (("empty.bvh", "has zero frames"), ("broken.bvh", "not a BVH file pybvh can read")):
        with pytest.raises(RigError, match=msg) as e:
            read_bvh(tmp_path / name, biped(), joint_map=BIPED_MAP)
        assert "\n" not in str(e.value)
    with pytest.raises(RigError, match="select zero of the file's 4 frames"):
        read_bvh(DATA / "biped.bvh", biped(), joint_map=BIPED_MAP, start=9)
    with pytest.raises(RigError, match="unknown root_origin 'origin'"):
        read_bvh(DATA / "biped.bvh", biped(), joint_map=BIPED_MAP, root_origin="origin")


def test_sequence_errors():
    eye = np.broadcast_to(np.eye(3), (0, 2, 3, 3))
    with pytest.raises(RigError, match="has zero frames"):
        Sequence("s", 30, np.zeros(0), eye, np.zeros((0, 3)))
    R = np.repeat(np.eye(3)[None, None], 3, axis=0).repeat(2, axis=1)
    R[2, 1] = NOT_ROT
    with pytest.raises(RigError, match="frame 2, bone 1 is not a rotation"):
        Sequence("s", 30, np.arange(3) / 30, R, np.zeros((3, 3)))
    with pytest.raises(RigError, match="strictly increasing"):
        Sequence("s", 30, np.zeros(3), np.repeat(np.eye(3)[None, None], 3, axis=0), np.zeros((3, 3)))
    seq = from_keyframes(auto_rig(), bend())
    with pytest.raises(RigError, match="moves 2 bones, the rig has 17"):
        seq.check(builtin("homer"))
    with pytest.raises(RigError, match="moves 2 bones"):
        write_bvh(seq, builtin("homer"), "x.bvh")
    with pytest.raises(RigError, match="is written for rig=elephant, not rig=homer; choose rig=elephant"):
        check_motion_rig(load_entry("motion", "elephant_walk"), "homer", "elephant_walk")
    check_motion_rig(load_entry("motion", "ellipsoid_bend"), "auto_heat")  # a listed rig
    check_motion_rig(load_entry("motion", "bvh"), "homer")  # no rig: any
