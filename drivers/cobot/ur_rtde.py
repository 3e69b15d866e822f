"""A Universal Robots arm over RTDE, through the ur-rtde library (``cobot/ur_rtde``).

The protocol half (commands, acceptance, heartbeat, jerk-limited stops) is ``CobotNode``'s, as
for the sim arm; this is the device half:

* **Streaming**: each control cycle the node's reference goes to the controller with ``servoJ``
  (``t`` = one period, the lookahead and gain from the options), the loop paced by ur-rtde's own
  period timer (``initPeriod``/``waitPeriod``) at the controller's rate: 500 Hz on an e-Series
  (PolyScope 5), 125 Hz on a CB3 (PolyScope 3), read from the dashboard server at start.
* **State**: the actual joint positions and velocities come from RTDE receive, never from the
  reference.
* **Safety**: the controller's own stops are the driver's faults, latched until the runtime's
  reset: a protective stop (safety mode 3 / its status bit), an emergency stop, a safeguard
  stop, a safety fault or violation, the arm not running (powered off, brakes on), and the control
  program no longer playing. The fault is seen in the cycle after the controller reports it.
* **servoStop** ends every stretch of streaming, once the reference has come to rest and the
  arm has settled on it (after a finished trajectory, and after the node's stop ramp on a
  missing heartbeat or a stop command), before anything else is commanded, and on exit.
* **Unlocking** a protective stop happens only in ``clear_fault``, which the node calls only on
  the runtime's ``reset`` once the cause on the bus is gone: through the dashboard server
  (``unlock protective stop``, which the controller itself refuses in the first seconds), then
  the control program is uploaded again. Emergency stops, safeguard stops and a powered-off arm
  are never cleared from here: they need a person at the cell.
* **Tracking**: servoJ's lookahead makes the arm trail its reference by about the lookahead
  time, so each joint is checked against the span its reference covered over the last two
  lookahead times (plus periods), and the driver faults beyond ``tracking_tolerance_rad`` outside it.

Tests run it against a stand-in controller that speaks the RTDE, script and dashboard
protocols (``tests/hardware/ur_controller.py``); the README says how to try URSim and a real arm.
"""

from __future__ import annotations

import re
import threading
import time
from collections import deque

import numpy as np
from pydantic import Field

from drapecell.core.driver_api import BackendOptions, DriverBackend, DriverOptions
from drapecell.core.errors import DrapecellError
from drapecell.core.hookspecs import hookimpl
from drapecell.core.limits import SAFETY_TIMEOUT_S
from drapecell.core.robot import RobotModel, load_robot

E_SERIES_RATE_HZ, CB3_RATE_HZ = 500.0, 125.0
# RTDE's safety_status_bits and modes (UR's RTDE guide)
BIT_PROTECTIVE_STOPPED, BIT_SAFEGUARD_STOPPED, BIT_EMERGENCY_STOPPED = 2, 4, 7
SAFETY_MODES = {
    1: "normal",
    2: "reduced",
    3: "protective stop",
    4: "recovery",
    5: "safeguard stop",
    6: "system emergency stop",
    7: "robot emergency stop",
    8: "violation",
    9: "fault",
    10: "validate joint id",
    11: "undefined safety mode",
    12: "automatic mode safeguard stop",
    13: "three-position enabling stop",
}
SAFETY_OK = {1, 2}  # normal and reduced mode move
ROBOT_MODES = {
    -1: "no controller",
    0: "disconnected",
    1: "confirm safety",
    2: "booting",
    3: "power off",
    4: "power on",
    5: "idle (brakes on)",
    6: "backdrive",
    7: "running",
    8: "updating firmware",
}
ROBOT_RUNNING = 7
RUNTIME_PLAYING = 2
SETTLED_RAD, SETTLED_RAD_S = 2e-3, 1e-2  # the arm is on its resting reference: servoStop may end the servo
RESTING_RAD = 1e-9  # a reference that moves less than this per cycle (and its rates) is at rest
# how long a reset waits for the RTDE state to show a stop a person cleared at the pendant [s]
# (the state packages trail the dashboard by a few cycles; well inside the runtime's ack timeout)
PENDANT_STATE_LAG_S = 0.5
RECEIVE_VARIABLES = ["timestamp", "actual_q", "actual_qd", "robot_mode", "safety_mode", "safety_status_bits", "runtime_state"]


class URRtdeOptions(BackendOptions):
    host: str = Field(description="the controller's address (robot or URSim)")
    lookahead_time_s: float = Field(
        default=0.1, ge=0.03, le=0.2, description="servoJ lookahead: smooths the stream; the arm trails the reference by about this long"
    )
    servo_gain: float = Field(default=300.0, ge=100.0, le=2000.0, description="servoJ proportional gain")
    tracking_tolerance_rad: float = Field(
        default=0.05,
        gt=0.0,
        le=0.5,
        description="largest joint error outside where the reference was over the last two lookahead times before the driver faults",
    )
    stop_deceleration_rad_s2: float = Field(default=10.0, gt=0.0, le=40.0, description="servoStop's joint deceleration")
    settle_timeout_s: float = Field(
        default=1.0, gt=0.0, le=5.0, description="how long a resting reference is streamed for the arm to settle before servoStop"
    )


def control_rate_hz(polyscope_version: str) -> float:
    """The controller's servo rate from its PolyScope version: 5.x (e-Series) 500 Hz, 3.x (CB3) 125 Hz."""
    match = re.search(r"(\d+)\.(\d+)", polyscope_version)
    if match is None:
        raise DrapecellError(f"cobot/ur_rtde: cannot read the controller's PolyScope version from {polyscope_version!r}")
    return E_SERIES_RATE_HZ if int(match.group(1)) >= 5 else CB3_RATE_HZ


class URArm:
    """The device side of the driver for ``CobotNode``: ``read``, ``servo``, ``fault``,
    ``clear_fault``, ``run_paced``; ``rate_hz`` is the controller's."""

    def __init__(self, robot: RobotModel, options: URRtdeOptions) -> None:
        import dashboard_client
        import rtde_control
        import rtde_receive

        self.robot, self.options = robot, options
        host = options.host
        self.fault = ""
        self.servo_stops = 0  # how many stretches of streaming servoStop ended (for tests and logs)
        try:
            self.dashboard = dashboard_client.DashboardClient(host)
            self.dashboard.connect()
            self.polyscope = self.dashboard.polyscopeVersion()
            self.rate_hz = control_rate_hz(self.polyscope)
            self.receive = rtde_receive.RTDEReceiveInterface(host, self.rate_hz, RECEIVE_VARIABLES)
            refusal = self._controller_fault()
            if refusal:
                raise DrapecellError(
                    f"cobot/ur_rtde: the arm at {host} is not ready ({refusal}); clear it at the teach pendant, then start the driver again"
                )
            self.control = rtde_control.RTDEControlInterface(host, self.rate_hz)
        except (RuntimeError, ValueError) as exc:  # ur-rtde's connection and protocol errors
            raise DrapecellError(f"cobot/ur_rtde: cannot take control of the arm at {host}: {exc}") from exc
        self.cycle_s = 1.0 / self.rate_hz
        self._lag_s = options.lookahead_time_s + self.cycle_s
        self._history: deque[tuple[float, np.ndarray]] = deque(maxlen=int(self.rate_hz * 2))
        self._last_ref: np.ndarray | None = None
        self._servoing = False
        self._resting_since: float | None = None
        self._lock = threading.Lock()
        self._end_servo()  # no servo of an earlier session may still be running

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.robot.joint_names

    # --- state -----------------------------------------------------------------------------
    def read(self) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self.receive.getActualQ(), dtype=float), np.asarray(self.receive.getActualQd(), dtype=float)

    def _controller_fault(self) -> str:
        """Why the controller will not move the arm now ("" when it will)."""
        if not self.receive.isConnected():
            return "the RTDE connection to the controller is lost"
        bits = int(self.receive.getSafetyStatusBits())
        mode = int(self.receive.getSafetyMode())
        if bits & (1 << BIT_EMERGENCY_STOPPED):
            return f"emergency stop on the controller (safety mode {SAFETY_MODES.get(mode, mode)})"
        if bits & (1 << BIT_PROTECTIVE_STOPPED) or mode == 3:
            return "protective stop on the controller"
        if bits & (1 << BIT_SAFEGUARD_STOPPED):
            return "safeguard stop on the controller"
        if mode not in SAFETY_OK:
            return f"controller safety mode: {SAFETY_MODES.get(mode, mode)}"
        robot_mode = int(self.receive.getRobotMode())
        if robot_mode != ROBOT_RUNNING:
            return f"arm not running (robot mode: {ROBOT_MODES.get(robot_mode, robot_mode)})"
        return ""

    # --- the node's per-cycle call ---------------------------------------------------------
    def servo(self, q_ref: np.ndarray, dq_ref: np.ndarray, ddq_ref: np.ndarray) -> None:
        if self.fault:
            return
        now = time.monotonic()
        reason = self._controller_fault()
        if not reason and self._servoing and int(self.receive.getRuntimeState()) != RUNTIME_PLAYING:
            reason = "the control program stopped on the controller"
        if reason:
            self._latch(reason)  # the controller has already stopped the arm; nothing is sent
            return
        q_ref = np.asarray(q_ref, dtype=float)
        q, dq = self.read()
        resting = (
            (self._last_ref is None or np.max(np.abs(q_ref - self._last_ref)) < RESTING_RAD)
            and np.max(np.abs(dq_ref)) < RESTING_RAD
            and np.max(np.abs(ddq_ref)) < RESTING_RAD
        )
        self._last_ref = q_ref.copy()
        self._history.append((now, q_ref.copy()))
        error = self._tracking_error(now, q)
        if error is not None and np.max(np.abs(error)) > self.options.tracking_tolerance_rad:
            j = int(np.argmax(np.abs(error)))
            self._end_servo()
            self._latch(
                f"following error {abs(error[j]):.3f} rad on {self.joint_names[j]} "
                f"(beyond servoJ's {self.options.lookahead_time_s:g} s lookahead lag)"
            )
            return
        if not resting:
            self._resting_since = None
        elif self._resting_since is None:
            self._resting_since = now
        if resting and not self._servoing:
            return  # at rest and not streaming: the controller holds the arm
        if resting and self._servoing:
            settled = np.max(np.abs(q - q_ref)) < SETTLED_RAD and np.max(np.abs(dq)) < SETTLED_RAD_S
            if settled or now - self._resting_since > self.options.settle_timeout_s:
                self._end_servo()
                return
        o = self.options
        if not self.control.servoJ(q_ref.tolist(), 0.5, 0.5, self.cycle_s, o.lookahead_time_s, o.servo_gain):
            self._latch(self._why_refused())
            return
        self._servoing = True

    def _why_refused(self) -> str:
        """servoJ refused: the control connection saw the program stop; the receive connection
        gets the same state package a moment later and says why (a stop, usually)."""
        for _ in range(3):
            reason = self._controller_fault()
            if reason:
                return reason
            time.sleep(self.cycle_s)
        return "the controller refused servoJ (control program not running)"

    def _tracking_error(self, now: float, q: np.ndarray) -> np.ndarray | None:
        """How far each joint is outside where its reference was over the last two lag times
        (the lookahead plus one period): servoJ's smoothing makes the arm trail, and on
        accelerating stretches trail by more than a pure delay, so the arm may be anywhere the
        reference passed through in that window, and is faulted only beyond it."""
        since = now - 2.0 * self._lag_s
        window = [ref for t, ref in self._history if t >= since]
        if not window:
            return None
        refs = np.asarray(window)
        return np.maximum(np.maximum(refs.min(axis=0) - q, q - refs.max(axis=0)), 0.0)

    def _end_servo(self) -> None:
        """servoStop: the controller ends servo mode and decelerates whatever motion is left."""
        try:
            stopped = self.control.servoStop(self.options.stop_deceleration_rad_s2)
        except (RuntimeError, ValueError):
            stopped = False
        if self._servoing and stopped:
            self.servo_stops += 1
        self._servoing = False
        self._history.clear()

    def _latch(self, reason: str) -> None:
        self.fault = reason
        self._servoing = False
        self._history.clear()
        self._last_ref = None

    def clear_fault(self) -> bool:
        """The runtime's reset (the cause on the bus is gone): unlock a protective stop through the
        dashboard server and start the control program again. False, with ``fault`` saying why,
        when the controller refuses or the stop needs a person at the cell."""
        if not self.fault:
            return True
        reason = self._controller_fault()
        if reason == "protective stop on the controller":
            try:
                self.dashboard.closeSafetyPopup()
                self.dashboard.unlockProtectiveStop()
            except (RuntimeError, ValueError) as exc:
                self.fault = f"protective stop: the controller refused to unlock it ({exc})"
                return False
            reason = self._wait_controller_ok()
        elif reason:
            # the person may have just cleared it at the pendant: the RTDE state package that says
            # so can be a few cycles behind the dashboard's answer
            reason = self._wait_controller_ok(PENDANT_STATE_LAG_S)
        if reason:
            self.fault = f"{reason}: needs a person at the cell (the driver only unlocks protective stops)"
            return False
        try:
            # servoStop first: with the program stopped, ur-rtde answers it by clearing the command
            # register, so the new program does not pick up the servoJ that was running at the stop
            self.control.servoStop(self.options.stop_deceleration_rad_s2)
            if not self.control.isProgramRunning() and not self.control.reuploadScript():
                self.fault = "the control program did not start again on the controller"
                return False
        except (RuntimeError, ValueError) as exc:
            self.fault = f"the control program did not start again: {exc}"
            return False
        self.fault = ""
        self._servoing = False
        self._history.clear()
        self._last_ref = None
        return True

    def _wait_controller_ok(self, timeout_s: float = 1.0) -> str:
        deadline = time.monotonic() + timeout_s
        while True:
            reason = self._controller_fault()
            if not reason or time.monotonic() > deadline:
                return reason
            time.sleep(self.cycle_s)  # polling the controller's next state packages

    # --- pacing and shutdown ------------------------------------------------------------------
    def run_paced(self, period_s: float, cycle, running, lateness=lambda s: None) -> None:
        """The node's loop on ur-rtde's period timer (``initPeriod``/``waitPeriod`` sleep to the
        controller's period); ``lateness`` gets how much longer than a period each cycle took."""
        tick = 0
        last = time.perf_counter()
        while running():
            started = time.perf_counter()
            lateness(max(0.0, started - last - period_s) if tick else 0.0)
            last = started
            t_cycle = self.control.initPeriod()
            cycle(tick)
            tick += 1
            self.control.waitPeriod(t_cycle)

    def close(self) -> None:
        """servoStop, stop the control program, disconnect: the arm is left at rest, held by its controller."""
        try:
            if not self.fault:
                self._end_servo()
            self.control.stopScript()
        except (RuntimeError, ValueError):
            pass
        for interface in (self.control, self.receive):
            try:
                interface.disconnect()
            except (RuntimeError, ValueError):
                pass
        try:
            self.dashboard.disconnect()
        except (RuntimeError, ValueError):
            pass


def serve(bus, options: DriverOptions, stop: threading.Event) -> None:
    """Run a UR arm as a cobot driver until ``stop`` is set."""
    from .node import CobotNode

    ur_options: URRtdeOptions = options.backend_options
    model = load_robot(options.robot)
    if model.dof != 6:
        raise DrapecellError(f"cobot/ur_rtde: robot {options.robot!r} has {model.dof} joints; a UR arm has 6")
    if options.initial_joints is not None:
        raise DrapecellError("--initial-joints-deg: only a sim arm can be put somewhere; a UR arm starts where it is")
    arm = URArm(model, ur_options)
    try:
        timeout = options.safety_timeout_s if options.safety_timeout_s is not None else SAFETY_TIMEOUT_S
        node = CobotNode(bus, options.cell, options.name, arm, model, safety_timeout_s=timeout, rate_hz=arm.rate_hz)
        node.start()
        try:
            stop.wait()
        finally:
            node.shutdown()
    finally:
        arm.close()


@hookimpl
def drapecell_register_driver_backends() -> list[DriverBackend]:
    return [
        DriverBackend(
            "cobot", "ur_rtde", serve, "Universal Robots arm over RTDE (ur-rtde): servoJ at 500 Hz e-Series / 125 Hz CB3", URRtdeOptions
        )
    ]
