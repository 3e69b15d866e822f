"""The simulated arm: integrates the commanded motion at the control rate and enforces limits.

Each cycle the node sends a joint reference (q, dq, ddq); the sim's servo turns it into an
acceleration (feed-forward plus a critically damped PD on the tracking error), clips it to the
actuators' limits, integrates, and faults on a joint limit or a following error — what a real
arm's controller would do with a bad setpoint, instead of pretending to be exactly where told.
"""

from __future__ import annotations

import math
import threading

import numpy as np

from drapecell.core.driver_api import DriverBackend, DriverOptions
from drapecell.core.errors import DrapecellError
from drapecell.core.hookspecs import hookimpl
from drapecell.core.limits import (
    COBOT_CONTROL_RATE_HZ,
    SAFETY_TIMEOUT_S,
    SIM_ACTUATOR_MARGIN,
    SIM_SERVO_BANDWIDTH_HZ,
    SIM_TRACKING_FAULT_RAD,
)
from drapecell.core.robot import HOME_JOINTS_RAD as HOME
from drapecell.core.robot import RobotModel, load_robot


class SimArm:
    """State and physics of one simulated arm (no I/O)."""

    def __init__(self, robot: RobotModel, q0: np.ndarray, cycle_s: float) -> None:
        self.robot = robot
        self.cycle_s = cycle_s
        self.q = np.array(q0, dtype=float)
        self.dq = np.zeros_like(self.q)
        self.ddq = np.zeros_like(self.q)
        limits = robot.limits
        self._max_velocity = limits.max_velocity * SIM_ACTUATOR_MARGIN
        self._max_acceleration = limits.max_acceleration * SIM_ACTUATOR_MARGIN
        omega = 2.0 * math.pi * SIM_SERVO_BANDWIDTH_HZ
        self._kp, self._kd = omega * omega, 2.0 * omega
        self.fault: str = ""
        outside = np.flatnonzero((self.q < limits.lower) | (self.q > limits.upper))
        if outside.size:
            j = outside[0]
            raise ValueError(f"initial {robot.joint_names[j]} = {self.q[j]:.4f} rad is outside its limits")

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.robot.joint_names

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        return self.q.copy(), self.dq.copy()

    def servo(self, q_ref: np.ndarray, dq_ref: np.ndarray, ddq_ref: np.ndarray) -> None:
        """One control cycle: the reference is where the arm should be at the cycle's end (as
        with a UR's servoj). A fault freezes the arm (brakes on)."""
        if self.fault:
            self.dq[:] = 0.0
            self.ddq[:] = 0.0
            return
        error = q_ref - self.q
        worst = int(np.argmax(np.abs(error)))
        if abs(error[worst]) > SIM_TRACKING_FAULT_RAD:
            self._brake(f"following error {abs(error[worst]):.3f} rad on {self.joint_names[worst]}")
            return
        dt = self.cycle_s
        # feed-forward, then PD on what the feed-forward alone would leave at the cycle's end
        q_pred = self.q + self.dq * dt + 0.5 * ddq_ref * dt * dt
        dq_pred = self.dq + ddq_ref * dt
        acceleration = ddq_ref + self._kp * (q_ref - q_pred) + self._kd * (dq_ref - dq_pred)
        acceleration = np.clip(acceleration, -self._max_acceleration, self._max_acceleration)
        dq_next = np.clip(self.dq + acceleration * dt, -self._max_velocity, self._max_velocity)
        q_next = self.q + 0.5 * (self.dq + dq_next) * dt
        limits = self.robot.limits
        outside = np.flatnonzero((q_next < limits.lower) | (q_next > limits.upper))
        if outside.size:
            self._brake(f"{self.joint_names[outside[0]]} reached its position limit")
            return
        self.ddq = (dq_next - self.dq) / dt
        self.q, self.dq = q_next, dq_next

    def _brake(self, reason: str) -> None:
        self.fault = reason
        self.dq[:] = 0.0
        self.ddq[:] = 0.0

    def clear_fault(self) -> bool:
        self.fault = ""
        return True


def serve(bus, options: DriverOptions, stop: threading.Event) -> None:
    """Run a simulated arm as a cobot driver until ``stop`` is set."""
    from .node import CobotNode

    model = load_robot(options.robot)
    start = np.asarray(options.initial_joints, dtype=float) if options.initial_joints is not None else HOME
    if start.shape != (model.dof,):
        raise DrapecellError(f"--initial-joints-deg needs {model.dof} values for {options.robot}, got {start.size}")
    try:
        arm = SimArm(model, start, 1.0 / COBOT_CONTROL_RATE_HZ)
    except ValueError as exc:
        raise DrapecellError(f"--initial-joints-deg: {exc}") from exc
    timeout = options.safety_timeout_s if options.safety_timeout_s is not None else SAFETY_TIMEOUT_S
    node = CobotNode(bus, options.cell, options.name, arm, model, safety_timeout_s=timeout, sim_speed=options.sim_speed)
    node.start()
    try:
        stop.wait()
    finally:
        node.shutdown()


@hookimpl
def drapecell_register_driver_backends() -> list[DriverBackend]:
    return [DriverBackend("cobot", "sim", serve, "simulated arm (example-robot-data URDF) integrated at 500 Hz")]
