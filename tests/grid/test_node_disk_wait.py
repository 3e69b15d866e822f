"""A driver whose disk is slow keeps taking heartbeats: the trajectory id the replay rule must
write before a trajectory counts is written outside the node's lock, which every heartbeat takes.
(Under a multi-GB copy beside the cell one small write and rename waited 1.3 s; under the lock
that was a latched arm.)"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from drapecell.core.cell_grid import grid_message
from drapecell.core.limits import GRID_CONTROL_RATE_HZ
from drapecell.core.messages import Ack, encode
from drapecell.drivers.grid.node import GridNode
from drapecell.drivers.grid.sim import SimGrid

from conftest import TEST_SAFETY_TIMEOUT_S, Heartbeat

from .conftest import GridWatch, strokes_between

pytestmark = pytest.mark.integration


def test_a_slow_replay_record_write_does_not_hold_the_lock_heartbeats_take(bus, grid_model, tmp_path, monkeypatch):
    monkeypatch.setenv("DRAPECELL_STATE_DIR", str(tmp_path))
    node = GridNode(bus, "sim", "grid", SimGrid(grid_model, 1.0 / GRID_CONTROL_RATE_HZ), grid_model, safety_timeout_s=TEST_SAFETY_TIMEOUT_S)
    heartbeat = Heartbeat(bus)
    watch = GridWatch(bus, "sim", "grid")
    node.start()
    try:
        watch.wait(lambda s: s.mode == "idle" and s.reason == "", what="idle with a heartbeat")
        start = np.asarray(watch.latest().stroke)
        limits = grid_model.limits()
        message = grid_message(
            "slow-disk-1",
            grid_model.rows,
            grid_model.cols,
            0.01,
            strokes_between(grid_model, start, start + 0.01, 0.01),
            [],
            limits.max_velocity,
            limits.max_acceleration,
            limits.max_jerk,
        )
        writing, release = threading.Event(), threading.Event()
        persist = node.executed.persist

        def slow_persist(trajectory_id, sent=0.0):
            writing.set()
            assert release.wait(timeout=30)
            persist(trajectory_id, sent)

        node.executed.persist = slow_persist
        acks: list[Ack] = []
        sender = threading.Thread(target=lambda: acks.append(node._on_execute(encode(message))))
        sender.start()
        assert writing.wait(timeout=30)
        got = node._lock.acquire(timeout=5.0)  # what a heartbeat arriving now does first
        assert got, "the node's lock is held while the replay record is written"
        node._lock.release()
        assert "slow-disk-1" not in node.executed  # not counted before it is written
        release.set()
        sender.join(timeout=30)
        assert acks and acks[0].accepted, acks
        assert "slow-disk-1" in node.executed
        assert '"slow-disk-1"' in next(tmp_path.rglob("grid-grid.executed.json")).read_text()
        again = node._on_execute(encode(message))
        assert not again.accepted and again.reason.startswith("replay:"), again
    finally:
        node.shutdown()
        watch.close()
        heartbeat.close()
