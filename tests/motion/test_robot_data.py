"""Robots as data: the e-Series generated from UR's DH table, a factory calibration applied, a URDF
path or package:// URL in a recipe — each checked against an independent DH product."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drapecell.core.errors import RecipeError
from drapecell.core.motion.ur_analytic import ur_geometry, ur_ik
from drapecell.core.recipe import load_recipe
from drapecell.core.robot import RobotModel, calibrated_robot, load_robot
from drapecell.core.ur_description import UR_MODELS

ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)
JOINTS = st.lists(st.floats(-math.pi, math.pi), min_size=6, max_size=6)


def dh_product(model: str, q, dtheta=(0,) * 6, dd=(0,) * 6, da=(0,) * 6, dalpha=(0,) * 6) -> np.ndarray:
    """UR's classic DH chain written out here (not the project's code): Rz·Tz·Tx·Rx per joint."""
    s = UR_MODELS[model]
    d = (s.d1, 0, 0, s.d4, s.d5, s.d6)
    a = (0, s.a2, s.a3, 0, 0, 0)
    T = np.eye(4)
    for i in range(6):
        th, al = q[i] + dtheta[i], ALPHA[i] + dalpha[i]
        ct, st_, ca, sa = math.cos(th), math.sin(th), math.cos(al), math.sin(al)
        A = np.array(
            [
                [ct, -st_ * ca, st_ * sa, (a[i] + da[i]) * ct],
                [st_, ct * ca, -ct * sa, (a[i] + da[i]) * st_],
                [0, sa, ca, d[i] + dd[i]],
                [0, 0, 0, 1.0],
            ]
        )
        T = T @ A
    return T


@pytest.mark.parametrize("model", ["ur3e", "ur5e", "ur10e"])
@settings(max_examples=25, deadline=None)
@given(q=JOINTS)
def test_e_series_forward_kinematics_is_urs_dh_chain(model, q):
    robot = load_robot(model)
    assert np.allclose(robot.fk(np.asarray(q)), dh_product(model, q), atol=1e-9)


def test_ur10e_zero_pose_flange_is_where_the_dh_table_puts_it():
    T = load_robot("ur10e").fk(np.zeros(6))
    assert np.allclose(T[:3, 3], [-0.6127 - 0.57155, -(0.17415 + 0.11655), 0.1807 - 0.11985], atol=1e-9)


@pytest.mark.parametrize("model", ["ur3e", "ur5e", "ur10e"])
def test_analytic_ik_recovers_the_joints_on_the_e_series(model):
    robot = load_robot(model)
    q = np.array([0.4, -1.2, 1.1, -0.9, -1.4, 0.7])
    solutions = ur_ik(ur_geometry(robot), robot.fk(q))
    assert min(np.abs(np.angle(np.exp(1j * (s - q)))).max() for s in solutions) < 1e-8


CALIBRATION_CONF = """[mounting]
delta_theta = [ 1.5e-05, 0.0021, -0.0034, 0.0013, 2.0e-05, -4.0e-05]
delta_a = [ 0.00012, -0.0019, 0.0011, 3.1e-05, 2.2e-05, 0]
delta_d = [ 0.0007, 0.0, 0.0, -0.0005, 0.00011, 0.00023]
delta_alpha = [ -0.0004, 0.00031, 0.0011, -0.0002, 0.00045, 0]
joint_checksum = [ 1, 2, 3, 4, 5, 6]
"""


def test_a_controllers_calibration_conf_is_applied_to_the_kinematics(tmp_path):
    (tmp_path / "calibration.conf").write_text(CALIBRATION_CONF)
    robot = RobotModel("ur10e-cal", calibrated_robot("ur10e", tmp_path / "calibration.conf"))
    deltas = {}
    for line in CALIBRATION_CONF.splitlines()[1:5]:
        key, values = line.split("=")
        deltas[key.strip()] = [float(v) for v in values.strip(" []").split(",")]
    rng = np.random.default_rng(3)
    for q in rng.uniform(-math.pi, math.pi, size=(20, 6)):
        expected = dh_product("ur10e", q, deltas["delta_theta"], deltas["delta_d"], deltas["delta_a"], deltas["delta_alpha"])
        assert np.allclose(robot.fk(q), expected, atol=1e-9)
    # and it is a real correction: millimetres at the flange against the nominal arm
    shift = np.linalg.norm(robot.fk(np.zeros(6))[:3, 3] - load_robot("ur10e").fk(np.zeros(6))[:3, 3])
    assert 1e-4 < shift < 0.02


# UR's default kinematics for a UR10e, in the form UR's ROS calibration tool writes
KINEMATICS_YAML = """kinematics:
  shoulder: {x: 0, y: 0, z: 0.1807, roll: 0, pitch: 0, yaw: 0}
  upper_arm: {x: 0, y: 0, z: 0, roll: 1.570796327, pitch: 0, yaw: 0}
  forearm: {x: -0.6127, y: 0, z: 0, roll: 0, pitch: 0, yaw: 0}
  wrist_1: {x: -0.57155, y: 0, z: 0.17415, roll: 0, pitch: 0, yaw: 0}
  wrist_2: {x: 0, y: -0.11985, z: -2.458164590756244e-11, roll: 1.570796327, pitch: 0, yaw: 0}
  wrist_3: {x: 0, y: 0.11655, z: -2.390480459346185e-11, roll: 1.570796326589793, pitch: 3.141592653589793, yaw: 3.141592653589793}
  hash: calib_0
"""


def test_a_kinematics_yaml_gives_the_same_arm_as_the_dh_table(tmp_path):
    (tmp_path / "ur10e_calibration.yaml").write_text(KINEMATICS_YAML)
    robot = RobotModel("ur10e-yaml", calibrated_robot("ur10e", tmp_path / "ur10e_calibration.yaml"))
    for q in np.random.default_rng(5).uniform(-math.pi, math.pi, size=(20, 6)):
        assert np.allclose(robot.fk(q), dh_product("ur10e", q), atol=1e-8)


def _recipe(tmp_path: Path, cell_lines: str) -> Path:
    path = tmp_path / "r.yaml"
    path.write_text(f"version: 1\nname: t\ncell:\n{cell_lines}  drivers:\n    - {{kind: cobot, name: arm}}\nsteps:\n  - skill: move\n")
    return path


def test_a_recipe_takes_a_urdf_path_a_package_url_and_a_calibration(tmp_path):
    urdf = load_robot("ur5e").urdf
    (tmp_path / "arm.urdf").write_text(urdf.read_text())
    recipe = load_recipe(_recipe(tmp_path, "  robot: arm.urdf\n"))
    assert recipe.model.cell.robot == str((tmp_path / "arm.urdf").resolve())
    recipe = load_recipe(_recipe(tmp_path, "  robot: package://ur_description/urdf/ur5_robot.urdf\n"))
    assert load_robot(recipe.model.cell.robot).dof == 6
    (tmp_path / "calibration.conf").write_text(CALIBRATION_CONF)
    recipe = load_recipe(_recipe(tmp_path, "  robot: ur10e\n  robot_calibration: calibration.conf\n"))
    assert "ur10e-calibrated" in recipe.model.cell.robot and Path(recipe.model.cell.robot).is_file()


@pytest.mark.parametrize(
    "cell, expected",
    [
        ("  robot: missing.urdf\n", "4:10: cell.robot: robot "),
        ("  robot: ur10e\n  robot_calibration: nope.conf\n", "5:22: cell.robot_calibration: no file"),
        ("  robot: arm.urdf\n  robot_calibration: calibration.conf\n", "5:22: cell.robot_calibration: applies to a UR model"),
        ("  robot: ur10e\n  robot_calibration: bad.conf\n", "5:22: cell.robot_calibration: calibration.conf: delta_a has 5 values"),
    ],
)
def test_bad_robot_data_is_located(tmp_path, cell, expected):
    (tmp_path / "arm.urdf").write_text(load_robot("ur5e").urdf.read_text())
    (tmp_path / "calibration.conf").write_text(CALIBRATION_CONF)
    (tmp_path / "bad.conf").write_text(CALIBRATION_CONF.replace("delta_a = [ 0.00012,", "delta_a = ["))
    with pytest.raises(RecipeError) as info:
        load_recipe(_recipe(tmp_path, cell))
    found = [f"{p.line}:{p.col}: {p.message}" for p in info.value.problems]
    assert len(found) == 1 and found[0].startswith(expected), found
