"""Inverse kinematics with placo (on pinocchio).

Solutions are seeded from the previous joint state and iterated to convergence, so a
sequence of poses stays on one IK branch (no elbow or wrist flips between neighbours).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree

import numpy as np

from ..errors import PlanningError
from ..robot import FLANGE_FRAME, RobotModel


def kinematic_urdf(path: Path) -> str:
    """The URDF's text without its visual and collision geometry (the kinematic tree only)."""
    tree = ElementTree.parse(path)
    for link in tree.getroot().iter("link"):
        for tag in ("visual", "collision"):
            for element in link.findall(tag):
                link.remove(element)
    return ElementTree.tostring(tree.getroot(), encoding="unicode")


@dataclass
class IkSettings:
    position_tolerance: float = 1e-5  # [m]
    orientation_tolerance: float = 1e-4  # [rad]
    max_iterations: int = 200


class IkSolver:
    """A placo kinematics solver bound to one robot model, reused across calls."""

    def __init__(self, robot: RobotModel, settings: IkSettings | None = None) -> None:
        import placo

        self.robot = robot
        self.settings = settings or IkSettings()
        # geometry is not needed for kinematics; loading the meshes would cost ~0.4 s per solver
        self._wrapper = placo.RobotWrapper("", placo.Flags.ignore_collisions, kinematic_urdf(robot.urdf))
        self._solver = placo.KinematicsSolver(self._wrapper)
        self._solver.mask_fbase(True)
        self._solver.enable_joint_limits(True)
        self._task = self._solver.add_frame_task(FLANGE_FRAME, np.eye(4))
        self._task.configure("tcp", "soft", 1.0, 1.0)
        self._T_tcp_flange = np.linalg.inv(robot.T_flange_tcp)

    def _set_q(self, q: np.ndarray) -> None:
        for name, value in zip(self.robot.joint_names, q):
            self._wrapper.set_joint(name, float(value))
        self._wrapper.update_kinematics()

    def _get_q(self) -> np.ndarray:
        return np.array([self._wrapper.get_joint(n) for n in self.robot.joint_names])

    def solve(self, T_base_tcp: np.ndarray, q_seed: np.ndarray) -> np.ndarray:
        """Joint positions that put the TCP at ``T_base_tcp``, starting from ``q_seed``."""
        T_base_tcp = np.asarray(T_base_tcp, dtype=float)
        T_world_flange = self.robot.T_world_base @ T_base_tcp @ self._T_tcp_flange
        self._task.T_world_frame = T_world_flange
        self._set_q(np.asarray(q_seed, dtype=float))
        s = self.settings
        position_error = orientation_error = np.inf
        for _ in range(s.max_iterations):
            self._solver.solve(True)
            self._wrapper.update_kinematics()
            q = self._get_q()
            T = self.robot.fk(q)
            position_error = float(np.linalg.norm(T[:3, 3] - T_base_tcp[:3, 3]))
            R_error = T[:3, :3].T @ T_base_tcp[:3, :3]
            orientation_error = float(np.arccos(np.clip((np.trace(R_error) - 1.0) / 2.0, -1.0, 1.0)))
            if position_error < s.position_tolerance and orientation_error < s.orientation_tolerance:
                return q
        raise PlanningError(
            f"IK did not reach the pose (position error {position_error * 1000:.2f} mm, "
            f"orientation error {np.degrees(orientation_error):.2f} deg): out of reach or against joint limits",
            position=tuple(T_base_tcp[:3, 3]),
        )
