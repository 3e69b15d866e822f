"""A run record's arm states for the view tests: the base joint sweeping at the 125 Hz state rate."""

from __future__ import annotations

import numpy as np

from drapecell.core.messages import CobotState
from drapecell.core.robot import load_robot, pose_to_wire

STATE_RATE_HZ = 125.0


def record_arm_sweep(record, samples: int, step_deg: float, t0: float, robot: str = "ur10") -> None:
    """``samples`` running states of arm 'arm' into ``record``, the base joint turning ``step_deg``
    a state from the UR's upright pose, stamped from ``t0`` [s] at ``STATE_RATE_HZ``."""
    model = load_robot(robot)
    listen = record.state_listener("arm")
    for k in range(samples):
        q = np.radians([k * step_deg, -90, 90, -90, -90, 0])
        listen(
            CobotState(
                t=t0 + k / STATE_RATE_HZ,
                seq=k,
                joint_names=list(model.joint_names),
                q=q.tolist(),
                dq=[0.0] * 6,
                tcp=pose_to_wire(model.fk(q)),
                mode="running",
                speed_scale=1.0,
            )
        )
