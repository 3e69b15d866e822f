"""Forward kinematics of many joint samples at once, from the same pinocchio model as RobotModel.

Validation and timing need the TCP of every sample of a trajectory (thousands at 500 Hz); one
pinocchio call per sample costs more than the whole rest of the check. A serial arm of revolute
joints is a product of fixed placements and axis rotations, which numpy evaluates for all samples
together. The placements are read from the robot's pinocchio model, so the two cannot disagree
(tests compare them with :meth:`RobotModel.fk`).
"""

from __future__ import annotations

import numpy as np

from ..robot import FLANGE_FRAME, RobotModel

_AXES = {"RX": (1.0, 0.0, 0.0), "RY": (0.0, 1.0, 0.0), "RZ": (0.0, 0.0, 1.0)}


class BatchKinematics:
    """TCP poses in ``base`` for K × dof joint samples; only for serial chains of revolute joints."""

    def __init__(self, robot: RobotModel) -> None:
        model = robot.model
        self.placements: list[np.ndarray] = []
        self.axes: list[np.ndarray] = []
        for i in range(1, model.njoints):
            if model.parents[i] != i - 1:
                raise ValueError(f"{robot.name}: joint {model.names[i]} is not in a serial chain")
            kind = model.joints[i].shortname().removeprefix("JointModel")
            if kind in _AXES:
                axis = np.array(_AXES[kind])
            elif kind == "RevoluteUnaligned":
                axis = np.asarray(model.joints[i].extract().axis, dtype=float)
            else:
                raise ValueError(f"{robot.name}: joint {model.names[i]} is {kind}, not revolute")
            self.placements.append(model.jointPlacements[i].homogeneous.copy())
            self.axes.append(axis / np.linalg.norm(axis))
        frame = model.frames[model.getFrameId(FLANGE_FRAME)]
        if frame.parentJoint != model.njoints - 1:
            raise ValueError(f"{robot.name}: {FLANGE_FRAME} is not on the last joint")
        self.T_last_flange = frame.placement.homogeneous.copy()
        self.T_base_world = np.linalg.inv(robot.T_world_base)
        self.T_flange_tcp = np.asarray(robot.T_flange_tcp, dtype=float).copy()

    def tcp_poses(self, q: np.ndarray) -> np.ndarray:
        """K × 4 × 4 TCP poses in ``base`` for K × dof joint positions [rad]."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        K = q.shape[0]
        R = np.broadcast_to(self.T_base_world[:3, :3], (K, 3, 3))
        p = np.broadcast_to(self.T_base_world[:3, 3], (K, 3))
        for j, (placement, axis) in enumerate(zip(self.placements, self.axes)):
            p = p + R @ placement[:3, 3]
            R = _rotate(R @ placement[:3, :3], axis, q[:, j])
        T_last_tcp = self.T_last_flange @ self.T_flange_tcp
        T = np.empty((K, 4, 4))
        T[:, :3, :3] = R @ T_last_tcp[:3, :3]
        T[:, :3, 3] = p + R @ T_last_tcp[:3, 3]
        T[:, 3] = (0.0, 0.0, 0.0, 1.0)
        return T

    def tcp_positions(self, q: np.ndarray) -> np.ndarray:
        """K × 3 TCP positions in ``base`` [m]."""
        return self.tcp_poses(q)[:, :3, 3]


def _rotations(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """K × 3 × 3 rotations by ``angles`` about one unit ``axis`` (Rodrigues)."""
    c, s = np.cos(angles), np.sin(angles)
    x, y, z = axis
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    outer = np.outer(axis, axis)
    return c[:, None, None] * np.eye(3) + s[:, None, None] * K + (1.0 - c)[:, None, None] * outer


def _rotate(R: np.ndarray, axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """R @ Rot(axis, angle) for each sample; about a coordinate axis only two columns mix."""
    principal = np.flatnonzero(np.abs(axis) > 1.0 - 1e-12)
    if principal.size != 1:
        return R @ _rotations(axis, angles)
    k = int(principal[0])
    a, b = (k + 1) % 3, (k + 2) % 3
    c, s = np.cos(angles)[:, None], np.sign(axis[k]) * np.sin(angles)[:, None]
    out = R.copy()
    out[:, :, a] = c * R[:, :, a] + s * R[:, :, b]
    out[:, :, b] = c * R[:, :, b] - s * R[:, :, a]
    return out
