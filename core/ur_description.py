"""UR arms as URDF from Universal Robots' published DH parameters, and a robot's factory calibration.

example-robot-data ships only the CB3 UR3/UR5/UR10, so the e-Series (UR3e, UR5e, UR10e) are
generated here from the DH table UR publishes for each model ("DH parameters for calculations of
kinematics and dynamics"), with its joint limits (±360°, the datasheet's joint speeds) and link
masses. Inertias are not UR's: each link is a point mass with a small isotropic inertia (no part of
drapecell uses the arm's dynamics; the kinematics are exact).

A UR's factory calibration corrects that nominal chain per robot. Two forms are read:

* the controller's own ``calibration.conf`` (``[mounting]`` ``delta_theta``, ``delta_a``,
  ``delta_d``, ``delta_alpha``: corrections added to the nominal DH row of each joint);
* the YAML that UR's ROS calibration tool writes (``kinematics:`` with ``shoulder``, ``upper_arm``,
  ``forearm``, ``wrist_1``, ``wrist_2``, ``wrist_3``, each ``x y z roll pitch yaw``: the joint's
  origin in its parent, UR base frame first).

Either way the result is a URDF whose six joint origins are the calibrated ones; ``tool0`` is
the DH end frame (UR's flange), ``base`` UR's base frame, ``base_link`` the ROS convention (base
turned half round about z), as in the example-robot-data models.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import DrapecellError

JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")
LINKS = ("shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link")
YAML_KEYS = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")
ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)


@dataclass(frozen=True)
class URSpec:
    """One UR model's nominal DH chain [m] and datasheet limits."""

    d1: float
    a2: float
    a3: float
    d4: float
    d5: float
    d6: float
    speed_deg_s: tuple[float, ...]
    effort_nm: tuple[float, ...]
    mass_kg: tuple[float, ...]


UR_MODELS: dict[str, URSpec] = {
    "ur3e": URSpec(
        0.15185,
        -0.24355,
        -0.2132,
        0.13105,
        0.08535,
        0.0921,
        (180, 180, 180, 360, 360, 360),
        (56, 56, 28, 12, 12, 12),
        (1.98, 3.4445, 1.437, 0.871, 0.805, 0.261),
    ),
    "ur5e": URSpec(
        0.1625,
        -0.425,
        -0.3922,
        0.1333,
        0.0997,
        0.0996,
        (180, 180, 180, 180, 180, 180),
        (150, 150, 150, 28, 28, 28),
        (3.761, 8.058, 2.846, 1.37, 1.3, 0.365),
    ),
    "ur10e": URSpec(
        0.1807,
        -0.6127,
        -0.57155,
        0.17415,
        0.11985,
        0.11655,
        (120, 120, 180, 180, 180, 180),
        (330, 330, 150, 56, 56, 56),
        (7.369, 13.051, 3.989, 2.1, 1.98, 0.615),
    ),
    # the CB3 chains, for calibrating a CB3 (its uncalibrated models come from example-robot-data)
    "ur3": URSpec(
        0.1519,
        -0.24365,
        -0.21325,
        0.11235,
        0.08535,
        0.0819,
        (180, 180, 180, 360, 360, 360),
        (56, 56, 28, 12, 12, 12),
        (2.0, 3.42, 1.26, 0.8, 0.8, 0.35),
    ),
    "ur5": URSpec(
        0.089159,
        -0.425,
        -0.39225,
        0.10915,
        0.09465,
        0.0823,
        (180, 180, 180, 180, 180, 180),
        (150, 150, 150, 28, 28, 28),
        (3.7, 8.393, 2.275, 1.219, 1.219, 0.1879),
    ),
    "ur10": URSpec(
        0.1273,
        -0.612,
        -0.5723,
        0.163941,
        0.1157,
        0.0922,
        (120, 120, 180, 180, 180, 180),
        (330, 330, 150, 56, 56, 56),
        (7.1, 12.7, 4.27, 2.0, 2.0, 0.365),
    ),
}


@dataclass(frozen=True)
class DHRow:
    theta: float  # joint zero offset [rad]
    d: float
    a: float
    alpha: float


def nominal_dh(model: str) -> list[DHRow]:
    s = UR_MODELS[model]
    d = (s.d1, 0.0, 0.0, s.d4, s.d5, s.d6)
    a = (0.0, s.a2, s.a3, 0.0, 0.0, 0.0)
    return [DHRow(0.0, d[i], a[i], ALPHA[i]) for i in range(6)]


def _rx(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _rz(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _t(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def joint_origins(rows: list[DHRow]) -> tuple[list[np.ndarray], np.ndarray]:
    """The six joint origins (each in its parent link) and tool0 in the last link, for the DH chain
    ∏ Rz(q_i + θ_i)·Tz(d_i)·Tx(a_i)·Rx(α_i): joint i's origin is Tx(a_{i-1})·Rx(α_{i-1})·Tz(d_i)·Rz(θ_i)."""
    origins = []
    for i, row in enumerate(rows):
        prev = rows[i - 1] if i else DHRow(0.0, 0.0, 0.0, 0.0)
        origins.append(_t(x=prev.a) @ _rx(prev.alpha) @ _t(z=row.d) @ _rz(row.theta))
    last = rows[-1]
    return origins, _t(x=last.a) @ _rx(last.alpha)


def calibrated_dh(model: str, calibration_conf: str) -> list[DHRow]:
    """The nominal chain of ``model`` plus a controller ``calibration.conf``'s deltas."""
    deltas = {}
    for key in ("delta_theta", "delta_a", "delta_d", "delta_alpha"):
        match = re.search(rf"^\s*{key}\s*=\s*\[([^\]]*)\]", calibration_conf, re.MULTILINE)
        if match is None:
            raise DrapecellError(f"calibration.conf: no {key} = [...] line (is this a UR calibration file?)")
        try:
            values = [float(v) for v in match.group(1).replace(",", " ").split()]
        except ValueError as exc:
            raise DrapecellError(f"calibration.conf: {key} is not a list of numbers") from exc
        if len(values) != 6:
            raise DrapecellError(f"calibration.conf: {key} has {len(values)} values, a UR arm has 6 joints")
        deltas[key] = values
    return [
        DHRow(
            r.theta + deltas["delta_theta"][i], r.d + deltas["delta_d"][i], r.a + deltas["delta_a"][i], r.alpha + deltas["delta_alpha"][i]
        )
        for i, r in enumerate(nominal_dh(model))
    ]


def origins_from_kinematics_yaml(data: object) -> list[np.ndarray]:
    """The joint origins of a ``kinematics:`` calibration YAML (already parsed)."""
    kin = data.get("kinematics") if isinstance(data, dict) else None
    if not isinstance(kin, dict):
        raise DrapecellError("calibration YAML: no 'kinematics:' mapping (is this a UR calibration file?)")
    origins = []
    for key in YAML_KEYS:
        entry = kin.get(key)
        try:
            x, y, z, roll, pitch, yaw = (float(entry[k]) for k in ("x", "y", "z", "roll", "pitch", "yaw"))
        except (TypeError, KeyError, ValueError) as exc:
            raise DrapecellError(f"calibration YAML: kinematics.{key} needs numbers x, y, z, roll, pitch, yaw") from exc
        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler("xyz", [roll, pitch, yaw]).as_matrix()
        T[:3, 3] = (x, y, z)
        origins.append(T)
    return origins


def _origin_xml(T: np.ndarray) -> str:
    rpy = Rotation.from_matrix(T[:3, :3]).as_euler("xyz")
    return f'<origin xyz="{T[0, 3]:.9g} {T[1, 3]:.9g} {T[2, 3]:.9g}" rpy="{rpy[0]:.12g} {rpy[1]:.12g} {rpy[2]:.12g}"/>'


def urdf_text(model: str, origins: list[np.ndarray], tool0: np.ndarray, note: str) -> str:
    """A kinematic URDF of ``model`` with the given joint origins (ROS names, as example-robot-data)."""
    spec = UR_MODELS[model]
    parts = [
        f'<?xml version="1.0"?>\n<!-- drapecell: {model} generated from UR\'s DH parameters; {note} -->',
        f'<robot name="{model}">',
        '  <link name="base_link"/>',
        '  <link name="base"/>',
        '  <joint name="base_link-base_fixed_joint" type="fixed"><parent link="base_link"/><child link="base"/>'
        '<origin xyz="0 0 0" rpy="0 0 3.14159265358979"/></joint>',
    ]
    parent = "base"
    for i, (joint, link) in enumerate(zip(JOINTS, LINKS)):
        speed = math.radians(spec.speed_deg_s[i])
        parts.append(
            f'  <link name="{link}"><inertial><mass value="{spec.mass_kg[i]}"/><origin xyz="0 0 0" rpy="0 0 0"/>'
            '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>'
        )
        parts.append(
            f'  <joint name="{joint}" type="revolute"><parent link="{parent}"/><child link="{link}"/>'
            f'{_origin_xml(origins[i])}<axis xyz="0 0 1"/>'
            f'<limit lower="{-2 * math.pi:.9f}" upper="{2 * math.pi:.9f}" effort="{spec.effort_nm[i]}" '
            f'velocity="{speed:.6f}"/></joint>'
        )
        parent = link
    parts.append('  <link name="tool0"/>')
    parts.append(
        f'  <joint name="wrist_3-tool0_fixed_joint" type="fixed"><parent link="wrist_3_link"/><child link="tool0"/>'
        f"{_origin_xml(tool0)}</joint>"
    )
    parts.append("</robot>\n")
    return "\n".join(parts)


def cache_dir() -> Path:
    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return root / "drapecell" / "robots"


def write_urdf(text: str, stem: str) -> Path:
    """Write a generated URDF once, named by its content (processes started later find the same file)."""
    digest = hashlib.sha256(text.encode()).hexdigest()[:12]
    path = cache_dir() / f"{stem}-{digest}.urdf"
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        tmp.replace(path)  # atomic: a process reading it never sees half a file
    return path


def generated_urdf(model: str) -> Path:
    origins, tool0 = joint_origins(nominal_dh(model))
    return write_urdf(urdf_text(model, origins, tool0, "nominal (uncalibrated)"), model)


def calibrated_urdf(model: str, calibration: Path) -> Path:
    """``model``'s URDF with the factory calibration in ``calibration`` (calibration.conf or YAML)."""
    from ruamel.yaml import YAML
    from ruamel.yaml.error import YAMLError

    if model not in UR_MODELS:
        raise DrapecellError(f"a calibration applies to a UR model ({', '.join(sorted(UR_MODELS))}), not {model!r}")
    try:
        text = Path(calibration).read_text()
    except OSError as exc:
        raise DrapecellError(f"calibration {calibration}: {exc.strerror}") from exc
    if "[mounting]" in text or "delta_theta" in text:
        origins, tool0 = joint_origins(calibrated_dh(model, text))
        note = "calibrated from calibration.conf"
    else:
        try:
            data = YAML(typ="safe").load(text)
        except YAMLError as exc:
            raise DrapecellError(f"calibration {calibration}: not YAML ({exc})") from exc
        origins, tool0 = origins_from_kinematics_yaml(data), np.eye(4)
        note = "calibrated from a kinematics YAML"
    digest = hashlib.sha256(text.encode()).hexdigest()[:8]
    return write_urdf(urdf_text(model, origins, tool0, f"{note} {digest}"), f"{model}-calibrated")
