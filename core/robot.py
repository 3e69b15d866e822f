"""The robot arm's kinematic model: a URDF, forward kinematics, limits.

A robot is named (``ur3``, ``ur5``, ``ur10`` from example-robot-data; ``ur3e``, ``ur5e``,
``ur10e`` generated from UR's DH parameters, see ``core/ur_description.py``) or given as data: a
URDF path or a ``package://`` URL (resolved through ``ROS_PACKAGE_PATH`` and example-robot-data).
A UR's factory calibration turns a named UR into a calibrated URDF (``calibrated_robot``).

Planning, the sim driver and validation share this one model so that "the TCP pose" means the
same thing everywhere. Poses are 4 × 4 homogeneous matrices; the TCP is reported in the robot's
``base`` frame (UR convention), the frame a real UR controller reports too.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation  # imported here, not on first use: a 0.2 s first import stalls a control loop

from .errors import DrapecellError
from .limits import UR_MAX_ACCELERATION_RAD_S2, UR_MAX_JERK_RAD_S3, UR_VELOCITY_CAP_RAD_S, JointLimits

EXAMPLE_ROBOT_DATA = {"ur3": "ur3_robot.urdf", "ur5": "ur5_robot.urdf", "ur10": "ur10_robot.urdf"}
GENERATED = ("ur3e", "ur5e", "ur10e")  # from UR's published DH parameters (core/ur_description.py)
KNOWN_ROBOTS = {**EXAMPLE_ROBOT_DATA, **{name: "generated from UR's DH parameters" for name in GENERATED}}
HOME_JOINTS_RAD = np.radians([0.0, -90.0, 90.0, -90.0, -90.0, 0.0])  # UR "home": folded up, tool down
BASE_FRAME = "base"
FLANGE_FRAME = "tool0"


def robots_share_dir() -> Path:
    """The cmeel prefix's share folder (example-robot-data installs its robots there)."""
    for root in map(Path, sys.path):
        candidate = root / "cmeel.prefix" / "share"
        if (candidate / "example-robot-data").is_dir():
            return candidate
    raise DrapecellError("example-robot-data is not installed (pip install example-robot-data==6.0.0)")


def is_robot_file(spec: str) -> bool:
    """A robot given as data (a URDF path or package:// URL) rather than by name."""
    return spec.startswith("package://") or spec.lower().endswith(".urdf")


def resolve_package_url(url: str) -> Path:
    """``package://pkg/rest`` → the file, searched in ROS_PACKAGE_PATH and example-robot-data's robots."""
    package, _, rest = url.removeprefix("package://").partition("/")
    roots = [Path(p) for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p]
    try:
        share = robots_share_dir()
        roots += [share, share / "example-robot-data" / "robots"]
    except DrapecellError:
        pass
    for root in roots:
        candidate = root / package / rest
        if candidate.is_file():
            return candidate
    raise DrapecellError(f"robot {url}: no {package}/{rest} under ROS_PACKAGE_PATH or example-robot-data")


def robot_urdf(name: str) -> Path:
    """URDF path of a robot: a known name, a URDF path or a package:// URL; an unknown name lists the known ones."""
    if name in GENERATED:
        from .ur_description import generated_urdf

        return generated_urdf(name)
    if is_robot_file(name):
        path = resolve_package_url(name) if name.startswith("package://") else Path(name).expanduser()
        if not path.is_file():
            raise DrapecellError(f"robot {name}: no such URDF file")
        return path
    if name not in KNOWN_ROBOTS:
        raise DrapecellError(f"unknown robot {name!r}; known robots: {', '.join(sorted(KNOWN_ROBOTS))} (or a URDF path / package:// URL)")
    path = robots_share_dir() / "example-robot-data" / "robots" / "ur_description" / "urdf" / EXAMPLE_ROBOT_DATA[name]
    if not path.is_file():
        raise DrapecellError(f"robot {name!r}: URDF not found at {path}")
    # placo resolves package:// mesh paths through ROS_PACKAGE_PATH.
    share = str(path.parents[4])
    paths = os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep)
    if share not in paths:
        os.environ["ROS_PACKAGE_PATH"] = os.pathsep.join([share, *[p for p in paths if p]])
    return path


@dataclass
class RobotModel:
    """A fixed-base serial arm: joint names, limits and forward kinematics of the TCP.

    ``T_flange_tcp`` is the tool's TCP relative to the flange (identity: the bare flange).
    """

    name: str
    urdf: Path
    T_flange_tcp: np.ndarray = field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        import pinocchio as pin

        self._pin = pin
        try:
            self.model = pin.buildModelFromUrdf(str(self.urdf))
        except (RuntimeError, ValueError) as exc:
            raise DrapecellError(f"robot {self.name}: {self.urdf} is not a usable URDF ({exc})") from exc
        self.data = self.model.createData()
        self.joint_names: tuple[str, ...] = tuple(self.model.names[1:])
        for frame in (FLANGE_FRAME, BASE_FRAME):
            if not self.model.existFrame(frame):
                raise DrapecellError(
                    f"robot {self.name}: {self.urdf} has no frame {frame!r} (drapecell needs "
                    f"{BASE_FRAME!r}, the controller's base, and {FLANGE_FRAME!r}, the flange)"
                )
        self._flange_id = self.model.getFrameId(FLANGE_FRAME)
        self._base_id = self.model.getFrameId(BASE_FRAME)
        pin.framesForwardKinematics(self.model, self.data, np.zeros(self.model.nq))
        self.T_world_base = self.data.oMf[self._base_id].homogeneous.copy()
        self._T_base_world = np.linalg.inv(self.T_world_base)
        n = len(self.joint_names)
        velocity = np.minimum(self.model.velocityLimit, UR_VELOCITY_CAP_RAD_S[:n])
        self.limits = JointLimits(
            self.joint_names,
            self.model.lowerPositionLimit.copy(),
            self.model.upperPositionLimit.copy(),
            velocity,
            UR_MAX_ACCELERATION_RAD_S2[:n].copy(),
            UR_MAX_JERK_RAD_S3[:n].copy(),
        )

    @property
    def dof(self) -> int:
        return len(self.joint_names)

    def fk(self, q: np.ndarray) -> np.ndarray:
        """T_base_tcp for joint positions ``q`` [rad]."""
        pin = self._pin
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return self._T_base_world @ self.data.oMf[self._flange_id].homogeneous @ self.T_flange_tcp

    def fk_many(self, q: np.ndarray) -> np.ndarray:
        """T_base_tcp for each row of ``q`` (K × dof) → K × 4 × 4."""
        q = np.atleast_2d(q)
        return np.stack([self.fk(row) for row in q])

    def body_points(self, q: np.ndarray) -> np.ndarray:
        """The arm's skeleton in its ``base`` frame — the cell's world frame (PROTOCOL ``world``):
        the base, each joint's origin, the flange and the TCP (J + 3 × 3). Consecutive points bound
        the links, for distance checks to people."""
        pin = self._pin
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        joints = [self.data.oMi[i].translation.copy() for i in range(1, self.model.njoints)]
        flange = self.data.oMf[self._flange_id].homogeneous
        tcp = (flange @ self.T_flange_tcp)[:3, 3]
        points = np.vstack([self.T_world_base[:3, 3], *joints, flange[:3, 3], tcp])
        return points @ self._T_base_world[:3, :3].T + self._T_base_world[:3, 3]

    def tcp_jacobian(self, q: np.ndarray) -> np.ndarray:
        """6 × dof Jacobian of the TCP (linear then angular) expressed in ``base``, for speed checks
        and the singularity margin."""
        pin = self._pin
        q = np.asarray(q, dtype=float)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.framesForwardKinematics(self.model, self.data, q)
        placement = self.data.oMf[self._flange_id]
        offset = placement.rotation @ self.T_flange_tcp[:3, 3]
        J = pin.getFrameJacobian(self.model, self.data, self._flange_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        J = J.copy()
        J[:3] += np.cross(J[3:].T, offset).T  # v_tcp = v_flange + ω × r
        R_base_world = self._T_base_world[:3, :3]
        J[:3] = R_base_world @ J[:3]
        J[3:] = R_base_world @ J[3:]
        return J


@lru_cache(maxsize=8)
def load_robot(name: str) -> RobotModel:
    """The bare-flange model of a robot: a name, a URDF path or a package:// URL (cached: the URDF
    parse costs ~20 ms)."""
    return RobotModel(name, robot_urdf(name))


def calibrated_robot(name: str, calibration: Path) -> Path:
    """The URDF of UR model ``name`` with its factory calibration applied (a calibration.conf from
    the controller, or the kinematics YAML of UR's ROS calibration tool); the path is what
    ``load_robot`` and every ``--robot`` then take."""
    from .ur_description import calibrated_urdf

    return calibrated_urdf(name, calibration)


def pose_to_wire(T: np.ndarray) -> list[float]:
    """4 × 4 pose → [x, y, z, qx, qy, qz, qw] as the wire protocol carries it."""
    q = Rotation.from_matrix(np.asarray(T)[:3, :3]).as_quat()  # x, y, z, w
    return [float(v) for v in (*np.asarray(T)[:3, 3], *q)]


def pose_from_wire(values: list[float]) -> np.ndarray:
    """[x, y, z, qx, qy, qz, qw] → 4 × 4 pose."""
    T = np.eye(4)
    T[:3, 3] = values[:3]
    T[:3, :3] = Rotation.from_quat(values[3:7]).as_matrix()
    return T


def pose_from_xyz_rpy(position: list[float], rpy_rad: list[float]) -> np.ndarray:
    """Position [m] and roll-pitch-yaw [rad] (fixed axes x, y, z) → 4 × 4 pose."""
    T = np.eye(4)
    T[:3, 3] = position
    T[:3, :3] = Rotation.from_euler("xyz", rpy_rad).as_matrix()
    return T
