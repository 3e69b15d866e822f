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
# a trajectory id runs once within this of its command time: a replay of the same bytes is then
# stale, and the same id sent later is a new command (a reviewed or cached plan run again)
REPLAY_WINDOW_S = 2.0 * COMMAND_STALE_S
COMMAND_ACK_TIMEOUT_S = 3.0  # how long the runtime waits for an Ack
DRIVER_START_TIMEOUT_S = 30.0  # how long the runtime waits for a driver's liveliness token
ZENOH_LEASE_S = 1.0  # link lease: a hung peer is noticed within about this long

# --- stopping -----------------------------------------------------------------------------
# Every driver stops along its path within this time from full speed (the path clock's
# deceleration is at least 2 / STOP_TIME_S, see core.motion.time_scaling); speed and separation
# monitoring uses it as the robot's stopping time T_s.
STOP_TIME_S = 0.5
VIEWER_READY_TIMEOUT_S = 30.0  # how long a run started with --view waits, before it moves, for its viewer to draw
# After a safety stop the runtime resets and resumes only once the safety state has said "no
# stop" continuously for this long (a person who just stepped back may step in again).
RESUME_AFTER_CLEAR_S = 1.0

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

# --- suction grid (FlexDraper's drape tool; drivers/grid, core/draping) ----------------------
GRID_ROWS = 10  # cups along the tool's y axis
GRID_COLS = 12  # cups along the tool's x axis (12 × 10 cups, the paper's largest tool)
GRID_PITCH_M = 0.110  # centre-to-centre distance of neighbouring cups
GRID_STROKE_M = 0.150  # actuator stroke (FESTO EPCO-16-150)
GRID_ACTUATOR_SPEED_M_S = 0.10  # actuator speed cap (planned)
GRID_ACTUATOR_ACCELERATION_M_S2 = 0.50  # actuator acceleration cap (planned)
GRID_ACTUATOR_JERK_M_S3 = 5.0  # actuator jerk cap (planned)
GRID_PIVOT_LENGTH_M = 0.25  # universal joint to cup face with the actuator retracted
GRID_MAX_TILT_RAD = np.radians(10.0)  # how far the universal joints let an actuator swing
GRID_INTERLINK_LENGTH_M = 0.130  # neighbouring cups may be at most this far apart
GRID_CONTROL_RATE_HZ = 250.0  # the sim grid integrates at this rate
GRID_STATE_RATE_HZ = 62.5  # GridState publications (contract: >= 50 Hz)
GRID_TRAJECTORY_DT_S = 0.01  # planned grid samples (the driver interpolates between them)
GRID_START_TOLERANCE_M = 1e-3  # |stroke[0] - stroke_now| per actuator
GRID_START_VELOCITY_TOLERANCE_M_S = 5e-3  # the first and last samples must be at rest within this
GRID_SIM_TRACKING_FAULT_M = 0.01  # an actuator this far from its reference faults the sim
# once a grid trajectory's last reference and valves are handed over, the device must confirm them
# (applied and read back) within this long, or the trajectory fails and a protective stop latches:
# a controller that stopped answering its status while its socket stays up must not leave a step
# "running" forever (a backend whose confirmation legitimately takes longer says so itself)
GRID_CONFIRM_TIMEOUT_S = 1.0
START_AT_HORIZON_S = 5.0  # a command's start_at further ahead than this is refused (arm and grid)
GRID_CLEARANCE_M = 0.020  # preshape: the ply this far above the mould (FlexDraper: 20 mm)
ROBOT_BODY_RADIUS_M = 0.10  # capsule radius around the arm's skeleton for separation checks (UR10 links ≈ 0.075 m)
PERSON_SOURCE_TIMEOUT_S = 0.3  # a configured person detector silent for this long makes the monitor stop the cell

# --- contact: pressing force of draping tools (core/contact.py) ---------------------------
# A tool presses the ply through springs in series per unit contact area (a Winkler layer):
# its silicone (E / thickness) and the ply stack (compaction modulus / thickness).
SILICONE_MODULUS_PA = 1.0e6  # Shore 30A silicone, low strain (about 1 MPa)
SILICONE_LAYER_M = 0.005  # silicone over the roller's core and under the stamp's block
SQUEEGEE_MODULUS_PA = 2.0e7  # a polyurethane squeegee blade, about 20 MPa (far stiffer than the ply)
PLY_STACK_COMPACTION_MODULUS_PA = 0.5e6  # transverse compaction of a few dry/prepreg plies at low pressure
PLY_STACK_THICKNESS_M = 0.001  # the stack being draped
PRESSING_TOLERANCE_M = 5e-4  # a mould point counts as pressed when the working face came this close
MAX_PRESSING_DEPTH_M = 0.004  # no skill presses a tool further into the mould than this
