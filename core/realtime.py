"""Real-time scheduling for the processes whose timing is a safety matter (drivers, heartbeat).

A 100 ms heartbeat timeout means a driver or the heartbeat must never be off the CPU that long,
which an ordinary process on a loaded two-core machine can be. Claiming SCHED_RR before the zenoh
session is opened makes every thread created later (zenoh's and the control loop) inherit it.
The loops sleep between cycles, so they cannot starve the machine. Without the permission
(CAP_SYS_NICE) it falls back to a lower nice value, and says what it got.
"""

from __future__ import annotations

import os

from .limits import REALTIME_PRIORITY

OPT_OUT_ENV = "DRAPECELL_NO_REALTIME"


def claim_realtime(priority: int = REALTIME_PRIORITY) -> str:
    """Raise this process's scheduling class; returns what it got, for the log."""
    if os.environ.get(OPT_OUT_ENV, "").strip() in {"1", "true", "yes"}:
        return f"normal priority ({OPT_OUT_ENV} is set)"
    try:
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(priority))
        return f"real-time scheduling (SCHED_RR, priority {priority})"
    except (OSError, AttributeError):
        pass
    try:
        os.nice(-10)
        return "nice -10 (no permission for real-time scheduling)"
    except OSError:
        return "normal priority (no permission for real-time scheduling or nice): expect heartbeat gaps under load"


PLANNING_NICE = 10  # how much the planning thread defers to the rest of the process
VIEWER_NICE = 10  # how much a live viewer defers to the cell's processes on the same machine


def defer_this_thread(increment: int = PLANNING_NICE, what: str = "planning thread") -> str:
    """Lower the calling thread's priority (Linux nice is per thread), for long computation beside
    time-critical threads of the same process.

    Planning on the main thread fills both cores for minutes. The runtime's zenoh session (its
    threads started with the session) carries the cell's state and the commands; the monitor and
    drivers dial it, and zenoh's peer gossip connects them to each other as well, so heartbeats
    go monitor → driver directly (a probe beside them counted both as peers), not through this
    process. Threads the planner starts from here on (open3d's, torch's) inherit the lower
    priority; the session's keep theirs. A thread cannot raise its priority back without
    permission, so it stays lowered for the rest of the run (the runtime's own loops are not the
    ones whose timing matters).
    """
    import threading

    try:
        tid = threading.get_native_id()
        now = os.getpriority(os.PRIO_PROCESS, tid)
        os.setpriority(os.PRIO_PROCESS, tid, min(now + increment, 19))
        return f"{what} at nice {os.getpriority(os.PRIO_PROCESS, tid)}"
    except (OSError, AttributeError) as exc:
        return f"{what} priority unchanged ({exc})"
