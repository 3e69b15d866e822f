"""Fixtures for motion tests: a UR10 (and UR5) carrying a tool, and a seed facing a table point."""

from __future__ import annotations

import numpy as np
import pytest

from drapecell.core.motion.ik import IkSolver
from drapecell.core.robot import RobotModel, robot_urdf

# a tool whose TCP is 0.15 m out from the flange and 1 cm off its axis (a squeegee-like holder)
T_FLANGE_TCP = np.array([[1.0, 0.0, 0.0, 0.01], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.15], [0.0, 0.0, 0.0, 1.0]])


def make_robot(name: str) -> RobotModel:
    return RobotModel(name, robot_urdf(name), T_flange_tcp=T_FLANGE_TCP.copy())


@pytest.fixture(scope="session")
def ur10() -> RobotModel:
    return make_robot("ur10")


@pytest.fixture(scope="session")
def ur5() -> RobotModel:
    return make_robot("ur5")


@pytest.fixture(scope="session")
def ur10_ik(ur10) -> IkSolver:
    return IkSolver(ur10)


def seed_facing(point: np.ndarray) -> np.ndarray:
    """An elbow-up, tool-down joint state with the arm turned towards ``point`` (base frame).

    With the pan joint at 0 this UR10 pose reaches along -x of ``base``, hence the π offset.
    """
    pan = np.arctan2(point[1], point[0]) - np.pi
    pan = (pan + np.pi) % (2.0 * np.pi) - np.pi
    return np.array([pan, -1.2, 1.8, -2.2, -1.57, 0.0])
