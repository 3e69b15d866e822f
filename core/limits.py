"""Every limit and timing constant the cell relies on, in one place.

Joint position limits come from the robot's URDF; velocity caps are the lower of the URDF's and
the collaborative ones below; acceleration and jerk are not in a URDF, so they are set here.
Drivers, planners and validation all read from this module, so a planned trajectory and the
driver that checks it agree on what "within limits" means.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# --- control and communication rates -------------------------------------------------------
COBOT_CONTROL_RATE_HZ = 500.0  # the sim cobot integrates at this rate (UR servo rate)
COBOT_STATE_RATE_HZ = 125.0  # CobotState publications (contract: >= 100 Hz)
PROGRESS_RATE_HZ = 25.0  # Progress publications while running (plus one per status change)
HEARTBEAT_RATE_HZ = 100.0  # SafetyState publications (contract: >= 100 Hz)
SAFETY_TIMEOUT_S = 0.1  # a driver stops when no SafetyState arrived for this long (PROTOCOL default)
COMMAND_STALE_S = 2.0  # a command whose sender time is older than this is refused as stale
COMMAND_ACK_TIMEOUT_S = 3.0  # how long the runtime waits for an Ack
DRIVER_START_TIMEOUT_S = 30.0  # how long the runtime waits for a driver's liveliness token
ZENOH_LEASE_S = 1.0  # link lease: a hung peer is noticed within about this long

# --- continuity a command must have with the robot's present state ----------------------
START_POSITION_TOLERANCE_RAD = 2e-3  # |q[0] - q_now| per joint
START_VELOCITY_TOLERANCE_RAD_S = 1e-2  # |dq[0] - dq_now| per joint
SAMPLE_CONSISTENCY_TOLERANCE = 0.05  # relative slack when checking q steps against dq·dt

# --- collaborative caps (ISO/TS 15066 power and force limiting, ISO 10218 reduced speed) --
COLLABORATIVE_TCP_SPEED_M_S = 0.25  # TCP speed cap while a contact tool touches the part
COLLABORATIVE_MAX_FORCE_N = 140.0  # hands and fingers, quasi-static contact
HUMAN_SPEED_M_S = 1.6  # ISO 13855 walking speed used by speed and separation monitoring
FREE_MOVE_TCP_SPEED_M_S = 1.0  # TCP speed cap for free-space moves in a shared cell


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits [rad, rad/s, rad/s², rad/s³], in the order of ``names``."""

    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    max_velocity: np.ndarray
    max_acceleration: np.ndarray
    max_jerk: np.ndarray = field(repr=False)

    def __post_init__(self) -> None:
        n = len(self.names)
        for attr in ("lower", "upper", "max_velocity", "max_acceleration", "max_jerk"):
            value = np.asarray(getattr(self, attr), dtype=float)
            if value.shape != (n,):
                raise ValueError(f"JointLimits.{attr} has shape {value.shape}, expected ({n},)")
            object.__setattr__(self, attr, value)

    def scaled(self, fraction: float) -> "JointLimits":
        """Limits for a slower move: velocity × f, acceleration × f², jerk × f³ (same path shape)."""
        if not 0.0 < fraction <= 1.0:
            raise ValueError(f"speed fraction must be in (0, 1], got {fraction}")
        return JointLimits(
            self.names,
            self.lower,
            self.upper,
            self.max_velocity * fraction,
            self.max_acceleration * fraction**2,
            self.max_jerk * fraction**3,
        )


# Collaborative dynamic limits for UR-series arms [rad/s², rad/s³]; velocities come from the
# URDF but are capped here (UR's own collaborative defaults: 120 °/s base and shoulder,
# 180 °/s elsewhere).
UR_VELOCITY_CAP_RAD_S = np.radians([120.0, 120.0, 180.0, 180.0, 180.0, 180.0])
UR_MAX_ACCELERATION_RAD_S2 = np.array([4.0, 4.0, 6.0, 8.0, 8.0, 8.0])
UR_MAX_JERK_RAD_S3 = np.array([40.0, 40.0, 60.0, 80.0, 80.0, 80.0])

# --- the simulated arm's actuators --------------------------------------------------------
SIM_ACTUATOR_MARGIN = 2.0  # the sim's hard actuator limits are this multiple of the collaborative ones
SIM_SERVO_BANDWIDTH_HZ = 20.0  # the sim's joint servo (critically damped PD plus feed-forward)
SIM_TRACKING_FAULT_RAD = 0.05  # a joint this far from its reference faults the sim (a real arm's following error)

# --- motion planning (core/motion) --------------------------------------------------------
PATH_SPACING_M = 0.002  # default distance between neighbouring TCP path points
APPROACH_CLEARANCE_M = 0.05  # approach and retract distance along the surface normal
APPROACH_TCP_SPEED_M_S = 0.1  # TCP speed cap while landing on or leaving the surface
PATH_DEVIATION_TOLERANCE_M = 5e-4  # planned TCP position off the geometric path (a fraction of ±2 mm contour)
PATH_ORIENTATION_TOLERANCE_RAD = np.radians(0.5)  # planned tool orientation off the geometric path
SINGULARITY_MARGIN = 0.05  # smallest singular value of the flange Jacobian (UR10: wrist 2 about 7°, elbow about 12° from singular)
IK_MAX_JOINT_STEP_RAD = 0.2  # a larger joint step between neighbouring path points is a branch flip

# --- scheduling of the cell's time-critical processes ----------------------------------------
REALTIME_PRIORITY = 20  # SCHED_RR priority for drivers and the safety heartbeat (1..99)
