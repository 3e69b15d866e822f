"""What every device's cell proxy shares: its keys, the state and progress it follows, the states
it reported per trajectory, and its stop/reset commands.

The arm's proxy (``core.cell.CobotProxy``) and the grid tool's (``core.cell_grid.GridProxy``)
differ only in their state message and in how a trajectory is sent; following one to its end is
``core.device_follow``'s, which reads the attributes kept here.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any, ClassVar

from .device_follow import label, send_command
from .errors import MessageError
from .messages import Progress, alive_key, decode, device_key


class DeviceProxy:
    """One driver seen from the cell: ``kind`` names its key space, ``State`` its state message."""

    kind: ClassVar[str]
    State: ClassVar[type]

    def __init__(self, cell: Any, name: str, changed: threading.Condition | None = None) -> None:
        self.cell, self.name = cell, name
        self.held_reason = ""  # why the last safety stop held a trajectory
        self._changed = changed if changed is not None else threading.Condition()
        self.state: Any = None
        self._state_at = 0.0
        self._progress: dict[str, Progress] = {}
        self._listeners: list[Callable[[Any], None]] = []
        self._by_trajectory: dict[str, list[Any]] = {}  # what the device reported while executing each
        self._handles = [
            cell.bus.subscribe(self._key("state"), self._on_state),
            cell.bus.subscribe(self._key("progress"), self._on_progress),
        ]

    def _key(self, leaf: str) -> str:
        return device_key(self.cell.id, self.kind, self.name, leaf)

    @property
    def alive_key(self) -> str:
        return alive_key(self.cell.id, self.kind, self.name)

    def add_state_listener(self, listener: Callable[[Any], None]) -> None:
        """``listener(state)`` for every state received (the run record's), called on the bus thread."""
        self._listeners.append(listener)

    def _on_state(self, _key: str, payload: bytes) -> None:
        try:
            state = decode(self.State, payload)
        except MessageError:
            return
        for listener in self._listeners:
            listener(state)
        with self._changed:
            if state.trajectory_id:
                self._by_trajectory.setdefault(state.trajectory_id, []).append(state)
            self.state, self._state_at = state, time.monotonic()
            self._changed.notify_all()

    def _on_progress(self, _key: str, payload: bytes) -> None:
        try:
            progress = decode(Progress, payload)
        except MessageError:
            return
        with self._changed:
            self._progress[progress.id] = progress
            self._changed.notify_all()

    def states_of(self, trajectory_id: str) -> list[Any]:
        """The states received while the device executed ``trajectory_id`` (what it really did)."""
        with self._changed:
            return list(self._by_trajectory.get(trajectory_id, []))

    # --- commands --------------------------------------------------------------------------
    def _command(self, leaf: str, reason: str = "") -> None:
        send_command(self.cell, self._key(leaf), label(self), leaf, reason)

    def stop(self, reason: str) -> None:
        self._command("stop", reason)

    def reset(self) -> None:
        self._command("reset")

    def close(self) -> None:
        for handle in self._handles:
            handle.close()
