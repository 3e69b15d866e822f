"""Closed-form inverse kinematics of the UR arms: all (up to eight) joint solutions of one flange pose.

The local solvers (placo, Newton) converge to the solution nearest their seed; a pose whose
wanted solution is far from every seed (the wrist turned half round, the elbow on the other side)
comes back as "out of reach" although the arm reaches it easily. The UR's geometry (three parallel
axes, a wrist offset by d4, d5, d6) has a closed-form solution (Hawkins 2013,
"Analytic inverse kinematics for the Universal Robots UR-5/UR-10 arms"): two shoulder, two wrist
and two elbow cases. The solutions here are seeds; the callers refine on the URDF model, so any
small difference between the URDF and the textbook parameters costs nothing.

The DH chain is taken from the URDF's own joint offsets (so the example-robot-data UR3, UR5 and
UR10 all work), or, for the URDFs generated from UR's DH table (the e-Series, and any calibrated
UR), from that table; the fixed frames between the URDF's ``base``/``tool0`` and the DH chain's
ends are measured once per robot from the URDF's forward kinematics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..robot import RobotModel
from ..ur_description import UR_MODELS

CALIBRATED_SEED_TOLERANCE = 0.02  # [m or rad] a calibrated chain's largest difference from the nominal one
# how far past ±1 a cosine at the stretched-elbow or wrist singularity may come out and still be taken as
# ±1 (the solutions are seeds, refined on the URDF; a nominal DH table and a URDF differ by ~1e-6 there)
REACH_ROUND_OFF = 1e-6
# |sin q5| below which the wrist is taken as singular: acos of a cosine 1e-15 short of 1 is already 4e-8
WRIST_SINGULAR = 1e-6

ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)


@dataclass(frozen=True)
class UrGeometry:
    d1: float
    a2: float
    a3: float
    d4: float
    d5: float
    d6: float
    T_base_dh0: np.ndarray  # the DH base frame in the URDF's base
    T_dh6_flange: np.ndarray  # the URDF's flange (tool0) in the DH end frame


def _dh(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]])


def dh_fk(g: UrGeometry, q: np.ndarray) -> np.ndarray:
    """T_dh0_dh6 of the textbook chain."""
    d = (g.d1, 0.0, 0.0, g.d4, g.d5, g.d6)
    a = (0.0, g.a2, g.a3, 0.0, 0.0, 0.0)
    T = np.eye(4)
    for i in range(6):
        T = T @ _dh(q[i], d[i], a[i], ALPHA[i])
    return T


def _joint_offsets(robot: RobotModel) -> list[np.ndarray]:
    """Each joint's placement in its parent (pinocchio's jointPlacements), translations only."""
    return [np.asarray(robot.model.jointPlacements[i].translation, dtype=float) for i in range(1, 7)]


@lru_cache(maxsize=8)
def _geometry_for(urdf: str, name: str) -> UrGeometry:
    robot = RobotModel(name, Path(urdf))
    if robot.dof != 6:
        raise ValueError(f"{name}: not a six-joint UR arm")
    tolerance = 1e-6
    spec = UR_MODELS.get(robot.model.name)
    if spec is not None:
        # a URDF generated from UR's DH table (core/ur_description.py), maybe calibrated: the
        # nominal chain; a calibrated arm differs from it by millimetres, fine for seeds
        d1, a2, a3, d4, d5, d6 = spec.d1, spec.a2, spec.a3, spec.d4, spec.d5, spec.d6
        tolerance = CALIBRATED_SEED_TOLERANCE
    else:
        t = _joint_offsets(robot)
        # base→shoulder height; upper arm and forearm lengths; the shoulder/elbow/wrist y offsets sum to d4
        d1 = float(t[0][2])
        a2 = -float(np.linalg.norm(t[2][[0, 2]]))
        a3 = -float(np.linalg.norm(t[3][[0, 2]]))
        d4 = float(t[1][1] + t[2][1] + t[4][1])
        d5 = float(t[5][2])
        # d6, the flange's distance from the wrist-2 axis (tool0 is a frame, not a joint): turning wrist 2
        # by 0.5 rad moves the flange along a chord of 2·d6·sin(0.25)
        tool = robot.fk(np.zeros(6))
        turn = robot.fk(np.array([0.0, 0.0, 0.0, 0.0, 0.5, 0.0]))
        chord = float(np.linalg.norm(tool[:3, 3] - turn[:3, 3]))
        d6 = chord / (2.0 * math.sin(0.25)) if chord > 1e-9 else 0.0
    g0 = UrGeometry(d1, a2, a3, d4, d5, d6, np.eye(4), np.eye(4))
    # the fixed frames: T_base_flange(q) = A · dh_fk(q) · B for every q (A a turn about the base's z);
    # B measured at one pose, the match checked at two others
    q_a = np.array([0.3, -1.1, 1.2, -0.7, 0.9, 0.4])
    best = None
    for A in _base_turns():
        B = np.linalg.inv(dh_fk(g0, q_a)) @ np.linalg.inv(A) @ robot.fk(q_a)
        error = max(
            float(np.abs(A @ dh_fk(g0, q) @ B - robot.fk(q)).max())
            for q in (np.array([-0.8, -2.0, 0.7, 1.3, -0.6, 2.0]), np.array([1.9, -0.4, -1.5, 0.2, 2.2, -1.0]))
        )
        if best is None or error < best[0]:
            best = (error, A, B)
    error, A, B = best
    if error > tolerance:
        raise ValueError(f"{name}: the URDF does not match the UR DH chain (error {error:.2e})")
    return UrGeometry(d1, a2, a3, d4, d5, d6, A, B)


def _base_turns():
    for angle in (0.0, math.pi, math.pi / 2, -math.pi / 2):
        c, s = math.cos(angle), math.sin(angle)
        yield np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def ur_geometry(robot: RobotModel) -> UrGeometry:
    return _geometry_for(str(robot.urdf), robot.name)


def ur_ik(g: UrGeometry, T_base_flange: np.ndarray) -> list[np.ndarray]:
    """Every joint solution (each joint in (-π, π]) of a flange pose in the URDF's base frame."""
    T = np.linalg.inv(g.T_base_dh0) @ T_base_flange @ np.linalg.inv(g.T_dh6_flange)
    d1, a2, a3, d4, d6 = g.d1, g.a2, g.a3, g.d4, g.d6
    p05 = T @ np.array([0.0, 0.0, -d6, 1.0])
    r = math.hypot(p05[0], p05[1])
    if r < abs(d4) - 1e-12:
        return []
    psi = math.atan2(p05[1], p05[0])
    phi = math.acos(max(-1.0, min(1.0, d4 / r)))
    out = []
    for q1 in (psi + phi + math.pi / 2, psi - phi + math.pi / 2):
        s1, c1 = math.sin(q1), math.cos(q1)
        c5 = (T[0, 3] * s1 - T[1, 3] * c1 - d4) / d6
        if abs(c5) > 1.0 + REACH_ROUND_OFF:
            continue
        T01 = _dh(q1, d1, 0.0, ALPHA[0])
        for q5 in (math.acos(max(-1.0, min(1.0, c5))), -math.acos(max(-1.0, min(1.0, c5)))):
            s5 = math.sin(q5)
            T60 = np.linalg.inv(T)

            if abs(s5) < WRIST_SINGULAR:
                q6 = _singular_wrist_q6(lambda q6, q5=q5: _reach_squared(g, T01, T, q5, q6), a2, a3)
            else:
                q6 = math.atan2((-T60[1, 0] * s1 + T60[1, 1] * c1) / s5, (T60[0, 0] * s1 - T60[0, 1] * c1) / s5)
            T14, p13 = _wrist_point(g, T01, T, q5, q6)
            n13 = float(np.linalg.norm(p13[:3]))
            c3 = (n13**2 - a2**2 - a3**2) / (2.0 * a2 * a3)
            if abs(c3) > 1.0 + REACH_ROUND_OFF:
                continue
            for q3 in (math.acos(max(-1.0, min(1.0, c3))), -math.acos(max(-1.0, min(1.0, c3)))):
                q2 = -math.atan2(p13[1], -p13[0]) + math.asin(max(-1.0, min(1.0, a3 * math.sin(q3) / n13)))
                T12 = _dh(q2, 0.0, a2, ALPHA[1])
                T23 = _dh(q3, 0.0, a3, ALPHA[2])
                T34 = np.linalg.inv(T12 @ T23) @ T14
                q4 = math.atan2(T34[1, 0], T34[0, 0])
                q = np.array([q1, q2, q3, q4, q5, q6])
                out.append(np.arctan2(np.sin(q), np.cos(q)))
    return out


def _wrist_point(g: UrGeometry, T01: np.ndarray, T: np.ndarray, q5: float, q6: float) -> tuple[np.ndarray, np.ndarray]:
    """The frame-1-to-4 transform and the shoulder-to-wrist vector [m] of one (q1, q5, q6)."""
    T14 = np.linalg.inv(T01) @ T @ np.linalg.inv(_dh(q5, g.d5, 0.0, ALPHA[4]) @ _dh(q6, g.d6, 0.0, ALPHA[5]))
    return T14, T14 @ np.array([0.0, -g.d4, 0.0, 1.0]) - np.array([0.0, 0.0, 0.0, 1.0])


def _reach_squared(g: UrGeometry, T01: np.ndarray, T: np.ndarray, q5: float, q6: float) -> float:
    p13 = _wrist_point(g, T01, T, q5, q6)[1][:3]
    return float(np.dot(p13, p13))


def _singular_wrist_q6(reach_squared, a2: float, a3: float) -> float:
    """q6 for a wrist at its singularity (q5 = 0 or π: joints 4 and 6 in line, any q6 gives the
    orientation, q4 takes up the rest). q6 still turns the wrist point round a circle of radius d5,
    and near the stretched (or folded) elbow only part of that circle is within the arm's reach,
    so q6 = 0 keeps the pose only where the wrist point it gives is reachable; otherwise the q6
    nearest 0 that puts it on the edge of the reach. ``reach_squared(q6)`` is the squared shoulder-to-
    wrist distance [m²], a sinusoid in q6: C + A cos q6 + B sin q6."""
    f0, f90, f180 = reach_squared(0.0), reach_squared(math.pi / 2), reach_squared(math.pi)
    C, A = (f0 + f180) / 2.0, (f0 - f180) / 2.0
    B = f90 - C
    near, far = (abs(a2) - abs(a3)) ** 2, (abs(a2) + abs(a3)) ** 2
    if near <= f0 <= far:
        return 0.0
    target = far if f0 > far else near
    R = math.hypot(A, B)
    if R < 1e-15:
        return 0.0
    base = math.atan2(B, A)
    spread = math.acos(max(-1.0, min(1.0, (target - C) / R)))
    candidates = [base + spread, base - spread]
    return min((math.atan2(math.sin(q), math.cos(q)) for q in candidates), key=abs)


def nearest_first(solutions: list[np.ndarray], q_ref: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> list[np.ndarray]:
    """Solutions shifted by whole turns to lie nearest ``q_ref`` within the limits, nearest first."""
    shifted = []
    for q in solutions:
        q = q + 2 * math.pi * np.round((q_ref - q) / (2 * math.pi))
        q = np.where(q < lower, q + 2 * math.pi, q)
        q = np.where(q > upper, q - 2 * math.pi, q)
        if np.all(q >= lower) and np.all(q <= upper):
            shifted.append(q)
    return sorted(shifted, key=lambda q: float(np.abs(q - q_ref).sum()))
