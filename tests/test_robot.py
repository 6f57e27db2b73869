"""URDF loading, name maps, morph(xi) scaling law, eta(xi), export and bad input."""

import dataclasses
import json
import re
import subprocess
import sys
import warnings
from pathlib import Path

import mujoco
import numpy as np
import pytest

from physics.mjcf import robot_spec
from physics.robot import (
    DesignError,
    RobotDescriptionError,
    NameMap,
    eta,
    joint_gain_scales,
    load_urdf,
    morph,
    parse_xi,
    validate_xi,
)
from physics.robots import get


def test_lite3_figures(lite3):
    cfg, robot = lite3
    assert robot.segment_length("FL", "thigh") == pytest.approx(0.200)
    assert robot.segment_length("HR", "shank") == pytest.approx(0.210)
    assert robot.total_mass() == pytest.approx(12.36, abs=1e-6)
    assert len(robot.actuated_joints()) == 12


def test_morph_lengths_masses_and_symmetry(lite3):
    _, robot = lite3
    xi = [0.6, 1.4, 1.2, 0.8]
    m = morph(robot, xi)
    for leg, (t, s) in {"FL": (0.6, 1.4), "FR": (0.6, 1.4), "HL": (1.2, 0.8), "HR": (1.2, 0.8)}.items():
        assert m.segment_length(leg, "thigh") == pytest.approx(0.200 * t)
        assert m.segment_length(leg, "shank") == pytest.approx(0.210 * s)
        names = robot.names.legs[leg]
        assert m.links[names.thigh].mass == pytest.approx(robot.links[names.thigh].mass * t)
        assert m.links[names.shank].mass == pytest.approx(robot.links[names.shank].mass * s)
        assert m.links[names.foot].mass == robot.links[names.foot].mass
    left, right = m.links["FL_SHANK"], m.links["FR_SHANK"]
    np.testing.assert_allclose(left.inertia, right.inertia)
    np.testing.assert_allclose(left.com, right.com)


def test_morph_inertia_matches_a_scaled_solid_cylinder(lite3):
    """The stretch law must reproduce the closed form for a rod: I_perp = m s (3 r^2 + (s L)^2) / 12."""
    _, robot = lite3
    mass, radius, length = 0.15, 0.016, 0.210  # shank figures of assets/robots/make_urdf.py
    for s in (0.6, 1.0, 1.4):
        shank = morph(robot, [1.0, s, 1.0, 1.0]).links["FL_SHANK"]
        perp = mass * s * (3 * radius**2 + (s * length) ** 2) / 12
        axial = mass * s * radius**2 / 2
        np.testing.assert_allclose(np.diag(shank.inertia), [perp, perp, axial], rtol=1e-9)
        np.testing.assert_allclose(shank.com, [0, 0, -0.5 * length * s])
        capsule = shank.shapes[0]
        assert capsule.size[1] == pytest.approx((length - 0.016 - 0.022) * s)


def test_eta_hand_values(lite3):
    cfg, _ = lite3
    assert eta(1.0, cfg.eta_coeffs) == pytest.approx(1.0)
    assert eta(0.6, cfg.eta_coeffs) == pytest.approx(0.64)
    assert eta(1.4, cfg.eta_coeffs) == pytest.approx(1.44)
    assert eta(2.0, (1.0, -2.0, 3.0, -4.0)) == pytest.approx(8 - 8 + 6 - 4)
    gains = joint_gain_scales(np.array([0.6, 1.4, 1.2, 0.8]), cfg.eta_coeffs)
    np.testing.assert_allclose(gains[:3], [0.64, 0.64, 1.44])  # FL hip, thigh (thigh xi), knee (shank xi)
    np.testing.assert_allclose(gains[9:], [1.21, 1.21, 0.81])  # HR


@pytest.mark.parametrize(
    "bad, fragment",
    [([2, 1, 1, 1], "front_thigh = 2"), ([1, 1, 1, 0.5], "hind_shank = 0.5"), ([1, 1, 1], "4 entries"), ([1, np.nan, 1, 1], "finite")],
)
def test_validate_xi_names_the_problem(bad, fragment):
    with pytest.raises(DesignError, match=fragment):
        validate_xi(bad)


def test_parse_xi():
    np.testing.assert_allclose(parse_xi("0.6, 1.4,1.2,0.8"), [0.6, 1.4, 1.2, 0.8])
    for text in ("1,1,1", "a,b,c,d", "1,1,1,1,1"):
        with pytest.raises(DesignError):
            parse_xi(text)


def test_second_robot_with_its_own_name_map():
    cfg = get("anymal_like")
    robot = cfg.load()
    assert robot.segment_length("FL", "thigh") == pytest.approx(0.35)
    assert robot.segment_length("HR", "shank") == pytest.approx(0.35)
    assert robot.names.legs["FL"].knee_joint == "LF_KFE"
    m = morph(robot, [1.4, 0.6, 1.0, 1.0])
    assert m.segment_length("FR", "thigh") == pytest.approx(0.49)
    with pytest.raises(KeyError, match="known robots"):
        get("spot")


def test_wrong_name_map_and_bad_urdf(tmp_path, lite3):
    cfg, _ = lite3
    legs = dict(cfg.names.legs)
    legs["FL"] = dataclasses.replace(legs["FL"], shank="FL_SHIN")
    with pytest.raises(RobotDescriptionError, match="FL shank link 'FL_SHIN'"):
        load_urdf(cfg.urdf, NameMap(cfg.names.base, legs))
    legs = dict(cfg.names.legs)
    legs["HL"] = dataclasses.replace(legs["HL"], knee_joint="HL_HipY_joint", thigh_joint="HL_Knee_joint")
    with pytest.raises(RobotDescriptionError, match="HL joint 'HL_Knee_joint' connects"):
        load_urdf(cfg.urdf, NameMap(cfg.names.base, legs))
    # another robot's map does not fit
    with pytest.raises(RobotDescriptionError, match="base link 'base'"):
        load_urdf(cfg.urdf, get("anymal_like").names)
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='a'>")
    with pytest.raises(RobotDescriptionError, match="malformed URDF"):
        load_urdf(broken, cfg.names)
    missing = cfg.urdf.read_text().replace('<link name="HR_FOOT">', '<link name="HR_TOE">').replace(
        '<child link="HR_FOOT"/>', '<child link="HR_TOE"/>'
    )
    path = tmp_path / "missing.urdf"
    path.write_text(missing)
    with pytest.raises(RobotDescriptionError, match="HR foot link 'HR_FOOT'"):
        load_urdf(path, cfg.names)
    with pytest.raises(RobotDescriptionError, match="name map must have"):
        NameMap.from_dict({"base": "TORSO", "legs": {}})


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "cli", *args], capture_output=True, text=True, timeout=300)


def test_cli_export_acceptance(tmp_path):
    out = tmp_path / "r.xml"
    result = _cli("export", "--xi", "0.6,1.4,1.2,0.8", "--out", str(out))
    assert result.returncode == 0, result.stderr
    model = mujoco.MjModel.from_xml_path(str(out))
    body = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n)  # noqa: E731
    for leg in ("FL", "FR"):
        assert np.linalg.norm(model.body_pos[body(f"{leg}_FOOT")]) == pytest.approx(1.4 * 0.21)
    for leg in ("HL", "HR"):
        assert np.linalg.norm(model.body_pos[body(f"{leg}_SHANK")]) == pytest.approx(1.2 * 0.20)
    np.testing.assert_allclose(model.body_mass[body("FL_SHANK")], model.body_mass[body("FR_SHANK")])
    np.testing.assert_allclose(model.body_inertia[body("HL_THIGH")], model.body_inertia[body("HR_THIGH")])

    urdf = tmp_path / "r.urdf"
    assert _cli("export", "--xi", "0.6,1.4,1.2,0.8", "--out", str(urdf)).returncode == 0
    again = load_urdf(urdf, get("lite3").names)
    assert again.segment_length("FL", "shank") == pytest.approx(1.4 * 0.21)


def test_cli_export_bad_input_keeps_existing_file(tmp_path):
    out = tmp_path / "x.xml"
    out.write_text("keep me")
    result = _cli("export", "--xi", "2,1,1,1", "--out", str(out))
    assert result.returncode != 0
    assert "front_thigh = 2 is outside [0.6, 1.4]" in result.stderr
    assert out.read_text() == "keep me"
    names = tmp_path / "names.json"
    names.write_text(json.dumps({"base": "TORSO", "legs": {}}))
    result = _cli("export", "--xi", "1,1,1,1", "--out", str(out), "--urdf", str(get("lite3").urdf), "--names", str(names))
    assert result.returncode != 0 and "name map" in result.stderr
    assert out.read_text() == "keep me"


def test_cli_export_other_urdf_with_name_map(tmp_path):
    cfg = get("anymal_like")
    names = tmp_path / "names.json"
    names.write_text(json.dumps({"base": cfg.names.base, "legs": {k: dataclasses.asdict(v) for k, v in cfg.names.legs.items()}}))
    out = tmp_path / "a.xml"
    result = _cli("export", "--xi", "1,1,1.4,1.4", "--out", str(out), "--urdf", str(cfg.urdf), "--names", str(names), "--robot", "anymal_like")
    assert result.returncode == 0, result.stderr
    model = mujoco.MjModel.from_xml_path(str(out))
    assert np.linalg.norm(model.body_pos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "RH_foot")]) == pytest.approx(0.49)


# ---------------------------------------------------------------------------------------------
# Real-world URDFs: an ANYbotics-style robot whose actuated joints are joined by fixed links, a
# thigh and a shank of two links each, missing origins and inertials, mesh collisions.

_LEGS = {"LF": (1, 1), "RF": (1, -1), "LH": (-1, 1), "RH": (-1, -1)}  # ANYmal prefix -> (x, y) sides
_CANONICAL = {"FL": "LF", "FR": "RF", "HL": "LH", "HR": "RH"}


def _origin(xyz, rpy="0 0 0"):
    return f'<origin xyz="{xyz}" rpy="{rpy}"/>'


def _inertial(mass, ixx, iyy, izz, ixy=0.0, origin=""):
    return (f'<inertial>{origin}<mass value="{mass}"/><inertia ixx="{ixx}" iyy="{iyy}" izz="{izz}" '
            f'ixy="{ixy}" ixz="0" iyz="0"/></inertial>')


def _collision(geometry, origin=""):
    return f"<collision>{origin}<geometry>{geometry}</geometry></collision>"


def _cylinder(z, radius, length):
    return _collision(f'<cylinder radius="{radius}" length="{length}"/>', _origin(f"0 0 {z}"))


def _link(name, *parts):
    return f'<link name="{name}">{"".join(parts)}</link>'


def _fixed(name, parent, child, origin="", extra=""):
    return f'<joint name="{name}" type="fixed"><parent link="{parent}"/><child link="{child}"/>{origin}{extra}</joint>'


def _revolute(name, parent, child, axis, origin=""):
    return (f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>{origin}'
            f'<axis xyz="{axis}"/><limit lower="-1.5" upper="1.5" effort="80" velocity="7.5"/></joint>')


def _anybotics_leg(p, sx, sy, shank_collision):
    """One leg: base -fixed-> HAA mount -HAA-> HIP -fixed-> hip_fixed -HFE-> THIGH -fixed->
    thigh_lower -KFE-> SHANK -fixed-> shank_fixed -fixed-> FOOT (thigh = shank = 0.3 m)."""
    links = [
        _link(f"{p}_HAA_mount", _collision('<box size="0.06 0.05 0.04"/>', _origin("0.02 0 0.01", "0 0.3 0"))),
        _link(f"{p}_HIP", _inertial(1.0, 0.002, 0.003, 0.0025, ixy=2e-4)),  # <inertial> without <origin>
        _link(f"{p}_hip_fixed", _inertial(0.3, 4e-4, 5e-4, 6e-4, origin=_origin(f"0.02 {sy * 0.03} 0", "0.2 0 0.1"))),
        _link(f"{p}_THIGH", _inertial(0.8, 0.004, 0.004, 0.001, origin=_origin("0 0 -0.07")),
              _cylinder(-0.075, 0.03, 0.12)),
        _link(f"{p}_thigh_lower", _inertial(0.5, 0.002, 0.002, 0.0005, origin=_origin("0 0.01 -0.08")),
              _cylinder(-0.075, 0.025, 0.1)),
        _link(f"{p}_SHANK", _inertial(0.3, 0.001, 0.001, 0.0002, origin=_origin("0 0 -0.05")),
              _cylinder(-0.05, 0.02, 0.08)),
        _link(f"{p}_shank_fixed", _inertial(0.2, 0.001, 0.001, 0.0001, origin=_origin("0 0 -0.1")), shank_collision),
        _link(f"{p}_FOOT", _collision('<sphere radius="0.03"/>')),  # no <inertial>, no <origin>
    ]
    joints = [
        _fixed(f"{p}_base_to_mount", "base", f"{p}_HAA_mount", _origin(f"{sx * 0.3} {sy * 0.1} 0", f"0 0 {sx * 0.2}"),
               '<axis xyz="0 0 0"/>'),  # a fixed joint's zero axis must be ignored
        _revolute(f"{p}_HAA", f"{p}_HAA_mount", f"{p}_HIP", "1 0 0"),  # no <origin>
        _fixed(f"{p}_hip_fixed_joint", f"{p}_HIP", f"{p}_hip_fixed", _origin(f"0.05 {sy * 0.05} 0", f"0 0 {sy * 0.3}")),
        _revolute(f"{p}_HFE", f"{p}_hip_fixed", f"{p}_THIGH", "0 1 0", _origin(f"0 {sy * 0.04} 0")),
        _fixed(f"{p}_thigh_split", f"{p}_THIGH", f"{p}_thigh_lower", _origin("0 0 -0.15")),
        _revolute(f"{p}_KFE", f"{p}_thigh_lower", f"{p}_SHANK", "0 1 0", _origin("0 0 -0.15")),
        _fixed(f"{p}_shank_split", f"{p}_SHANK", f"{p}_shank_fixed", _origin("0 0 -0.12")),
        _fixed(f"{p}_foot_joint", f"{p}_shank_fixed", f"{p}_FOOT", _origin("0 0 -0.18")),
    ]
    return links, joints


_SHANK_CYLINDER = _cylinder(-0.09, 0.02, 0.14)


def _anybotics_urdf(shank_collision=_SHANK_CYLINDER, base_geometry='<box size="0.6 0.3 0.2"/>'):
    """The robot as URDF text: base without <inertial> (its mass sits on a fixed base_inertia link,
    as in ANYmal), an IMU frame, and four legs of `_anybotics_leg`."""
    links = [_link("base", _collision(base_geometry)),
             _link("base_inertia", _inertial(12.0, 0.2, 0.5, 0.55, ixy=0.01, origin=_origin("0.01 0 0.02", "0 0.1 0"))),
             _link("imu_link")]
    joints = [_fixed("base_to_base_inertia", "base", "base_inertia"),  # no <origin>
              _fixed("base_to_imu", "base", "imu_link", _origin("0.1 0 0.05", "3.14159 0 0"))]
    for p, (sx, sy) in _LEGS.items():
        leg_links, leg_joints = _anybotics_leg(p, sx, sy, shank_collision)
        links, joints = links + leg_links, joints + leg_joints
    return f'<robot name="anybotics_style">{"".join(links)}{"".join(joints)}</robot>'


def _anybotics_names(**fl_overrides) -> NameMap:
    legs = {}
    for leg, p in _CANONICAL.items():
        legs[leg] = {"hip_joint": f"{p}_HAA", "thigh_joint": f"{p}_HFE", "knee_joint": f"{p}_KFE", "hip": f"{p}_HIP",
                     "thigh": f"{p}_THIGH", "shank": f"{p}_SHANK", "foot": f"{p}_FOOT"}
    legs["FL"].update(fl_overrides)
    return NameMap.from_dict({"base": "base", "legs": legs})


@pytest.fixture
def anybotics(tmp_path):
    """(path, robot) of the ANYbotics-style fixture; FL's map names two fused links on purpose."""
    path = tmp_path / "anybotics_style.urdf"
    path.write_text(_anybotics_urdf())
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # a fixed joint's zero axis once divided by zero
        robot = load_urdf(path, _anybotics_names(hip="LF_hip_fixed", thigh="LF_thigh_lower"))
    return path, robot


def _mujoco_fusestatic(urdf_text: str) -> mujoco.MjModel:
    """MuJoCo's own compile of the URDF (fusestatic), the base on a free joint so it is not fused
    into the world. inertiafromgeom="false": a link without <inertial> weighs nothing, as in ours."""
    compiler = '<mujoco><compiler fusestatic="true" discardvisual="true" inertiafromgeom="false"/></mujoco>'
    head = '<robot name="anybotics_style">'
    spec = mujoco.MjSpec.from_string(urdf_text.replace(head, head + compiler))
    spec.body("base").add_freejoint()
    return spec.compile()


def _mat(quat) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, dtype=float))
    return out.reshape(3, 3)


def test_fixed_chains_fuse_as_mujoco_fusestatic(anybotics):
    path, robot = anybotics
    expected = {"base"} | {f"{p}_{part}" for p in _LEGS for part in ("HIP", "THIGH", "SHANK", "FOOT")}
    assert set(robot.links) == expected
    assert robot.names.legs["FL"].hip == "LF_HIP" and robot.names.legs["FL"].thigh == "LF_THIGH"  # resolved
    assert [j.kind for j in robot.joints].count("revolute") == 12
    assert robot.joint("LF_KFE").parent == "LF_THIGH" and robot.joint("LF_foot_joint").parent == "LF_SHANK"
    assert robot.segment_length("FL", "thigh") == pytest.approx(0.3)
    assert robot.segment_length("HR", "shank") == pytest.approx(0.3)
    assert (robot.joint("LF_HAA").effort, robot.joint("LF_HAA").velocity) == (80.0, 7.5)

    model = _mujoco_fusestatic(path.read_text())
    assert robot.total_mass() == pytest.approx(float(model.body_mass.sum()), abs=1e-12)
    assert {model.body(b).name for b in range(1, model.nbody)} == expected - {f"{p}_FOOT" for p in _LEGS}
    for b in range(1, model.nbody):  # the feet weigh nothing, so MuJoCo's shank is our shank
        link = robot.links[model.body(b).name]
        rot = _mat(model.body_iquat[b])
        assert link.mass == pytest.approx(model.body_mass[b], abs=1e-12), link.name
        np.testing.assert_allclose(link.com, model.body_ipos[b], atol=1e-12, err_msg=link.name)
        full = rot @ np.diag(model.body_inertia[b]) @ rot.T
        np.testing.assert_allclose(link.inertia, full, atol=1e-12, err_msg=link.name)
    for j in range(model.njnt):
        if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            continue
        ours = robot.joint(model.joint(j).name)
        child = model.jnt_bodyid[j]
        assert model.body(model.body_parentid[child]).name == ours.parent
        np.testing.assert_allclose(ours.pos, model.body_pos[child], atol=1e-12, err_msg=ours.name)
        np.testing.assert_allclose(ours.rot, _mat(model.body_quat[child]), atol=1e-9, err_msg=ours.name)
        np.testing.assert_allclose(ours.axis, model.jnt_axis[j], atol=1e-12)
        np.testing.assert_allclose([ours.lower, ours.upper], model.jnt_range[j])
    ours, theirs = _sorted_geoms(_our_geoms(robot)), _sorted_geoms(_mujoco_geoms(model))
    assert [body for body, _ in ours] == [body for body, _ in theirs]
    np.testing.assert_allclose([g for _, g in ours], [g for _, g in theirs], atol=1e-9)


def _sorted_geoms(geoms: list[tuple]) -> list[tuple[str, np.ndarray]]:
    """(body, (9,) pos, half sizes, z axis) sorted by body and rounded values."""
    rows = [(g[0], np.asarray(g[1:], dtype=float)) for g in geoms]
    return sorted(rows, key=lambda r: (r[0], tuple(np.round(r[1], 6))))


def _our_geoms(robot) -> list[tuple]:
    """(body, x, y, z, size..., z axis) per shape in its MuJoCo body's frame (feet onto shanks)."""
    out = []
    for name, link in robot.links.items():
        foot = next((j for j in robot.joints if j.child == name and j.kind == "fixed"), None)
        for s in link.shapes:
            pos, rot, body = s.pos, s.rot, name
            if foot is not None:
                pos, rot, body = foot.pos + foot.rot @ s.pos, foot.rot @ s.rot, foot.parent
            out.append((body, *pos, *_half_size(s), *rot[:, 2]))
    return out


def _half_size(shape) -> list[float]:
    """MuJoCo's geom_size (3,) of a shape: half extents, (radius, half length, 0), (radius, 0, 0)."""
    if shape.kind == "box":
        return [0.5 * v for v in shape.size]
    if shape.kind == "capsule":
        return [shape.size[0], 0.5 * shape.size[1], 0.0]
    return [shape.size[0], 0.0, 0.0]


def _mujoco_geoms(model) -> list[tuple]:
    """The same rows from MuJoCo's compile (its cylinders are our capsules: same size fields)."""
    return [(model.body(model.geom_bodyid[g]).name, *model.geom_pos[g], *model.geom_size[g],
             *_mat(model.geom_quat[g])[:, 2]) for g in range(model.ngeom)]


def test_morph_scales_a_multi_link_segment_as_one(anybotics):
    """A thigh of two links and a shank of two: the foot moves by the two stretches along the leg."""
    _, robot = anybotics
    cfg = get("anymal_like")  # gains and camera only; the robot is the fixture's

    def world_points(r):
        model = robot_spec(r, cfg).compile()
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        hfe, kfe = (mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in ("LF_HFE", "LF_KFE"))
        foot = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "LF_FOOT")
        return data.xanchor[hfe].copy(), data.xanchor[kfe].copy(), data.xpos[foot].copy()

    hip, knee, foot = world_points(robot)
    m = morph(robot, [1.4, 1.2, 1.0, 1.0])
    hip2, knee2, foot2 = world_points(m)
    np.testing.assert_allclose(hip2, hip, atol=1e-12)
    np.testing.assert_allclose(knee2 - hip2, 1.4 * (knee - hip), atol=1e-12)
    np.testing.assert_allclose(foot2 - knee2, 1.2 * (foot - knee), atol=1e-12)
    assert np.linalg.norm(foot2 - foot) == pytest.approx(0.4 * 0.3 + 0.2 * 0.3)
    shank, shank2 = robot.links["LF_SHANK"], m.links["LF_SHANK"]
    assert shank.mass == pytest.approx(0.5) and shank2.mass == pytest.approx(1.2 * 0.5)
    lengths = [s.size[1] for s in shank2.shapes if s.kind == "capsule"]  # both links' capsules stretch
    assert lengths == pytest.approx([1.2 * 0.08, 1.2 * 0.14])
    assert m.links["RH_SHANK"].mass == robot.links["RH_SHANK"].mass  # hind xi = 1
    np.testing.assert_allclose(m.links["RH_SHANK"].com, robot.links["RH_SHANK"].com)


def _box_obj(lo, hi) -> str:
    """A Wavefront OBJ of the box lo..hi (8 vertices, 12 triangles)."""
    corners = [(x, y, z) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    faces = [(1, 2, 4), (1, 4, 3), (5, 7, 8), (5, 8, 6), (1, 5, 6), (1, 6, 2),
             (3, 4, 8), (3, 8, 7), (1, 3, 7), (1, 7, 5), (2, 6, 8), (2, 8, 4)]
    return "".join(f"v {x} {y} {z}\n" for x, y, z in corners) + "".join(f"f {a} {b} {c}\n" for a, b, c in faces)


def _mesh_robot(tmp_path, shank_mesh="package://anybotics_style/meshes/shank.obj"):
    """The fixture with meshes: package:// shank (an OBJ, elongated along z), a relative base mesh
    (an STL elongated along x, scaled) -> (urdf path, package folder)."""
    import trimesh

    package = tmp_path / "anybotics_style"
    (package / "meshes").mkdir(parents=True)
    (package / "urdf").mkdir()
    (package / "meshes" / "shank.obj").write_text(_box_obj((-0.02, -0.025, -0.3), (0.02, 0.025, 0.0)))
    box = trimesh.creation.box(extents=(0.6, 0.2, 0.3))  # scaled by (1, 1, 0.5) below: 0.6 x 0.2 x 0.15
    box.apply_translation((0.05, 0.0, 0.1))
    box.export(package / "meshes" / "base.stl")
    shank = _collision(f'<mesh filename="{shank_mesh}"/>', _origin("0 0 0.05"))
    base = '<mesh filename="../meshes/base.stl" scale="1 1 0.5"/>'
    path = package / "urdf" / "robot.urdf"
    path.write_text(_anybotics_urdf(shank_collision=shank, base_geometry=base))
    return path, package


def test_mesh_collisions_become_fitted_primitives(tmp_path):
    path, package = _mesh_robot(tmp_path)
    robot = load_urdf(path, _anybotics_names())
    base = robot.links["base"].shapes[0]  # 0.6 >= 2.5 x 0.2: a capsule along x
    assert base.kind == "capsule" and base.size == pytest.approx((0.1, 0.4))
    np.testing.assert_allclose(base.pos, [0.05, 0.0, 0.05], atol=1e-12)
    np.testing.assert_allclose(np.abs(base.rot[:, 2]), [1, 0, 0], atol=1e-12)
    assert np.linalg.det(base.rot) == pytest.approx(1.0)
    mount = robot.links["base"].shapes[1]  # the LF HAA mount's box, fused into the base
    assert mount.kind == "box" and mount.size == pytest.approx((0.06, 0.05, 0.04))
    shank = robot.links["LF_SHANK"].shapes[1]  # shank_fixed's mesh: origin 0.05 above its 0.3 m box
    assert shank.kind == "capsule" and shank.size == pytest.approx((0.025, 0.25))
    np.testing.assert_allclose(shank.pos, [0, 0, -0.12 + 0.05 - 0.15], atol=1e-12)
    stretched = morph(robot, [1.0, 1.4, 1.0, 1.0]).links["LF_SHANK"].shapes[1]
    assert stretched.size == pytest.approx((0.025, 1.4 * 0.25))
    fitted = _mujoco_fitaabb(package / "meshes" / "shank.obj")  # MuJoCo's own bounding-box capsule
    assert (shank.size[0], 0.5 * shank.size[1]) == pytest.approx(tuple(fitted[:2]), abs=1e-6)


def _mujoco_fitaabb(mesh: Path) -> np.ndarray:
    """(3,) geom_size MuJoCo gives a capsule fitted to the mesh's bounding box (fitaabb)."""
    xml = (f'<mujoco><compiler fitaabb="true"/><asset><mesh name="m" file="{mesh}"/></asset>'
           '<worldbody><body><geom type="capsule" mesh="m"/></body></worldbody></mujoco>')
    return mujoco.MjModel.from_xml_string(xml).geom_size[0]


def test_missing_or_broken_mesh_names_link_and_file(tmp_path):
    path, package = _mesh_robot(tmp_path, shank_mesh="package://anybotics_style/meshes/nope.stl")
    with pytest.raises(RobotDescriptionError, match=r"link 'LF_shank_fixed'.*nope\.stl"):
        load_urdf(path, _anybotics_names())
    (package / "meshes" / "nope.stl").write_text("solid broken\nthis is not an stl\n")
    with pytest.raises(RobotDescriptionError, match=r"link 'LF_shank_fixed'.*cannot read mesh"):
        load_urdf(path, _anybotics_names())


@pytest.mark.parametrize(
    "old, new, fragment",
    [
        ('<mass value="1.0"/>', "", "link 'LF_HIP': <inertial> needs <mass>"),
        ('<child link="LF_HIP"/><axis xyz="1 0 0"/>', '<child link="LF_HIP"/><axis xyz="0 0 0"/>',
         "joint 'LF_HAA' has a zero axis"),
        ('name="LF_HFE" type="revolute"', 'name="LF_HFE" type="fixed"', "FL joint 'LF_HFE' must be revolute"),
        ('<child link="LF_FOOT"/>', '<child link="LF_TOE"/>', "joint 'LF_foot_joint' names child link 'LF_TOE'"),
    ],
)
def test_bad_real_world_urdf_names_the_problem(tmp_path, old, new, fragment):
    text = _anybotics_urdf()
    assert old in text
    path = tmp_path / "bad.urdf"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(RobotDescriptionError, match=fragment):
        load_urdf(path, _anybotics_names())


def test_robot_files_describe_the_built_in_robots_and_name_bad_keys(tmp_path):
    """A robot TOML (physics.robots.robot_file) gives the same RobotConfig as the constants
    module; a user's file with a JSON name map loads and exports; bad files name the key."""
    import shutil

    from physics.robots import anymal_like, get, lite3

    assert get("assets/robots/lite3/robot.toml") == lite3.CONFIG
    assert get("assets/robots/anymal_like/robot.toml") == anymal_like.CONFIG
    shutil.copy(lite3.CONFIG.urdf, tmp_path / "dog.urdf")
    names = {"base": lite3.NAMES.base, "legs": {leg: vars(ln) for leg, ln in lite3.NAMES.legs.items()}}
    (tmp_path / "map.json").write_text(json.dumps(names))
    good = ('name = "dog"\nurdf = "dog.urdf"\nnames = "map.json"\ndefault_pose = [0.0, 0.9, -1.6]\nkp = [20, 20, 20]\n'
            'kd = [0.5, 0.5, 0.5]\neta_coeffs = [0, 0, 0, 1]\naction_scale = 0.3\n[camera]\npos = [0.2, 0, 0.03]\n')
    (tmp_path / "dog.toml").write_text(good)
    dog = get(str(tmp_path / "dog.toml"))
    assert dog.name == "dog" and dog.kp == (20.0, 20.0, 20.0) and dog.armature == 0.01 and dog.camera.hfov_deg == 87.0
    from cli.main import main

    assert main(["export", "--robot", str(tmp_path / "dog.toml"), "--xi", "1,1,1.2,1.2", "--out", str(tmp_path / "d.xml")]) == 0
    assert (tmp_path / "d.xml").is_file()
    cases = {
        good.replace('action_scale = 0.3\n', ''): "missing keys ['action_scale']",
        'kpp = 1\n' + good: "unknown keys ['kpp']",
        good + 'fov = 1\n': "unknown camera keys ['fov']",
        good.replace("kp = [20, 20, 20]", "kp = [20, 20]"): "kp must be a list of 3 numbers",
        good.replace('"dog.urdf"', '"cat.urdf"'): "cat.urdf not found",
        good.replace("pos = [0.2, 0, 0.03]", "pitch_deg = 3"): "[camera] needs pos",
        good.replace("action_scale = 0.3", "action_scale = -1"): "action_scale must be a positive number",
        good.replace('"map.json"', '"none.json"'): "none.json not found",
        good.replace("[camera]", "[camera"): "is not valid TOML",
    }
    for text, message in cases.items():
        (tmp_path / "bad.toml").write_text(text)
        with pytest.raises(RobotDescriptionError, match=re.escape(message)):
            get(str(tmp_path / "bad.toml"))


def test_a_moving_link_without_mass_is_refused(tmp_path):
    """LF_SHANK and the fixed link fused into it both lose their <inertial>: MuJoCo would refuse
    the body (or weigh its collision shapes with inertiafromgeom), so loading names it. One of
    the two alone keeps the fused shank's mass and loads."""
    import re

    text = _anybotics_urdf()
    shank = re.search(r'<link name="LF_SHANK">.*?</link>', text, re.S).group(0)
    fixed = re.search(r'<link name="LF_shank_fixed">.*?</link>', text, re.S).group(0)
    strip = lambda link: re.sub(r"<inertial>.*?</inertial>", "", link, flags=re.S)  # noqa: E731
    path = tmp_path / "one.urdf"
    path.write_text(text.replace(shank, strip(shank)))
    assert load_urdf(path, _anybotics_names()).links["LF_SHANK"].mass == pytest.approx(0.2)
    path.write_text(text.replace(shank, strip(shank)).replace(fixed, strip(fixed)))
    with pytest.raises(RobotDescriptionError, match=r"link 'LF_SHANK' moves but has no mass"):
        load_urdf(path, _anybotics_names())
