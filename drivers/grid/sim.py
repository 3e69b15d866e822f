"""The simulated grid tool: rows × cols actuators integrated at the control rate, per-cup valves.

Each cycle the node sends a stroke reference (s, ṡ, s̈) for every actuator; the sim turns it
into an acceleration (feed-forward plus a critically damped PD, as the sim arm does), clips it
to the actuators' hard limits, integrates, and faults — brakes every actuator — on a stroke
end, a following error or an interlink that would stretch, as a real tool's controller would.
"""

from __future__ import annotations

import math
import threading

import numpy as np

from drapecell.core.driver_api import DriverBackend, DriverOptions
from drapecell.core.errors import DrapecellError
from drapecell.core.hookspecs import hookimpl
from drapecell.core.limits import (
    GRID_CONTROL_RATE_HZ,
    GRID_SIM_TRACKING_FAULT_M,
    SAFETY_TIMEOUT_S,
    SIM_ACTUATOR_MARGIN,
    SIM_SERVO_BANDWIDTH_HZ,
)

from drapecell.core.draping.grid_model import GridModel


class SimGrid:
    """State and physics of one simulated grid tool (no I/O). Strokes start retracted (0)."""

    def __init__(self, model: GridModel, cycle_s: float, initial_stroke_m: float = 0.0) -> None:
        self.model = model
        self.cycle_s = cycle_s
        n = model.size
        self.s = np.full(n, float(initial_stroke_m))
        self.ds = np.zeros(n)
        self.suction = np.zeros(n, dtype=bool)
        self._max_velocity = model.max_speed_m_s * SIM_ACTUATOR_MARGIN
        self._max_acceleration = model.max_acceleration_m_s2 * SIM_ACTUATOR_MARGIN
        omega = 2.0 * math.pi * SIM_SERVO_BANDWIDTH_HZ
        self._kp, self._kd = omega * omega, 2.0 * omega
        self.fault = ""

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        return self.s.copy(), self.ds.copy()

    def set_suction(self, cups: list[int], on: bool) -> None:
        self.suction[np.asarray(cups, dtype=int)] = on

    def servo(self, s_ref: np.ndarray, ds_ref: np.ndarray, dds_ref: np.ndarray) -> None:
        """One control cycle toward the reference for the cycle's end; a fault brakes (freezes)."""
        if self.fault:
            self.ds[:] = 0.0
            return
        error = s_ref - self.s
        worst = int(np.argmax(np.abs(error)))
        if abs(error[worst]) > GRID_SIM_TRACKING_FAULT_M:
            self._brake(f"following error {abs(error[worst]) * 1000:.1f} mm on {self.model.label(worst)}")
            return
        dt = self.cycle_s
        s_pred = self.s + self.ds * dt + 0.5 * dds_ref * dt * dt
        ds_pred = self.ds + dds_ref * dt
        acceleration = np.clip(
            dds_ref + self._kp * (s_ref - s_pred) + self._kd * (ds_ref - ds_pred), -self._max_acceleration, self._max_acceleration
        )
        ds_next = np.clip(self.ds + acceleration * dt, -self._max_velocity, self._max_velocity)
        s_next = self.s + 0.5 * (self.ds + ds_next) * dt
        outside = np.flatnonzero((s_next < -1e-4) | (s_next > self.model.stroke_m + 1e-4))
        if outside.size:
            self._brake(f"{self.model.label(int(outside[0]))} reached its stroke end")
            return
        problem = self.model.interlink_problem(s_next, slack_m=5e-4)
        if problem:
            self._brake(problem.replace(" would stretch at sample 0", " stretched"))
            return
        self.s, self.ds = s_next, ds_next

    def _brake(self, reason: str) -> None:
        self.fault = reason
        self.ds[:] = 0.0

    def clear_fault(self) -> bool:
        self.fault = ""
        return True

    def mark(self) -> int:
        """Everything handed over is applied at once (``servo`` integrates in the call)."""
        return 0

    def reached(self, mark: int) -> bool:
        return True


def serve(bus, options: DriverOptions, stop: threading.Event) -> None:
    """Run a simulated grid tool as a grid driver until ``stop`` is set."""
    from .node import GridNode

    kwargs = {k: v for k, v in (("rows", options.rows), ("cols", options.cols)) if v is not None}
    try:
        model = GridModel(**kwargs)
    except ValueError as exc:
        raise DrapecellError(f"grid driver {options.name!r}: {exc}") from exc
    grid = SimGrid(model, 1.0 / GRID_CONTROL_RATE_HZ)
    timeout = options.safety_timeout_s if options.safety_timeout_s is not None else SAFETY_TIMEOUT_S
    node = GridNode(bus, options.cell, options.name, grid, model, safety_timeout_s=timeout)
    node.start()
    try:
        stop.wait()
    finally:
        node.shutdown()


@hookimpl
def drapecell_register_driver_backends() -> list[DriverBackend]:
    return [DriverBackend("grid", "sim", serve, "simulated suction-cup grid (rows × cols actuators, valves, interlinks)")]
