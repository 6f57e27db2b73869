"""URDF loading, name maps, morph(xi) scaling law, eta(xi), export and bad input."""

import dataclasses
import json
import subprocess
import sys

import mujoco
import numpy as np
import pytest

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
