"""The sim grid driver as a real process on real zenoh sessions: it executes what is valid
(strokes and valves), rejects what is not with a reason (and does not move), and stops along
its profiles and latches when the heartbeat goes or a stop comes."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from drapecell.core.cell_grid import grid_message, grid_payload
from drapecell.core.errors import DriverError
from drapecell.core.messages import FRAME_ENCODING, Ack, GridTrajectoryFrame, decode, device_key, encode, encode_grid_trajectory_frame
from drapecell.core.skill import Control, Status

from .conftest import strokes_between

pytestmark = pytest.mark.integration


def message_for(model, stroke, suction=(), start_at=None, dt=0.01):
    limits = model.limits()
    return grid_message(
        f"g{time.monotonic_ns()}",
        model.rows,
        model.cols,
        dt,
        stroke,
        list(suction),
        limits.max_velocity,
        limits.max_acceleration,
        limits.max_jerk,
        start_at=start_at,
    )


def send(cell, payload: bytes) -> Ack:
    return decode(Ack, cell.bus.request(device_key("sim", "grid", "grid", "execute"), payload, timeout_s=10.0))


def test_a_wave_executes_with_its_suction_events_and_streams_state(sim_grid, grid_model):
    cell, watch, _, _ = sim_grid
    start = np.asarray(watch.latest().stroke)
    goal = np.linspace(0.02, 0.05, grid_model.size)
    stroke = strokes_between(grid_model, start, goal)
    message = message_for(grid_model, stroke, [(0, list(range(grid_model.size)), True), (len(stroke) - 1, [0, 5], False)])
    outcome = cell.grid("grid").execute(message, Control())
    assert outcome.status is Status.SUCCEEDED, outcome.reason
    final = watch.wait(lambda s: s.mode == "idle" and s.seq > 0, what="idle after the move")
    assert np.allclose(final.stroke, goal, atol=2e-4)
    suction = np.array(final.suction)
    assert not suction[[0, 5]].any() and suction[[1, 2, 3, 4, 6]].all()
    moving = [s for s in watch.states if s.trajectory_id == message.id]
    assert max(np.max(np.abs(s.velocity)) for s in moving) > 0.02
    span = watch.states[-1].t - watch.states[0].t
    assert (len(watch.states) - 1) / span >= 50.0  # the contract: >= 50 Hz


def _bad(model, start):
    good = message_for(model, strokes_between(model, start, start + 0.03))
    raw = json.loads(encode(good))

    def variant(**changes) -> bytes:
        return json.dumps({**raw, **changes}).encode()

    nan = [row[:] for row in raw["stroke"]]
    nan[3][2] = float("nan")
    jump = [row[:] for row in raw["stroke"]]
    for row in jump[10:]:
        row[1] += 0.02
    stretched = strokes_between(model, start, start + np.where(np.arange(model.size) == 5, 0.14, 0.0))
    return {
        "not json": (b"{nope", "not JSON"),
        "version": (variant(v=2), "unsupported message version"),
        "shape": (variant(rows=model.rows + 1), "do not match this grid"),
        "ragged": (variant(stroke=[raw["stroke"][0], raw["stroke"][1][:-1]]), "rectangular"),
        "nan": (variant(stroke=nan), "not finite"),
        "stale": (variant(t=time.time() - 10.0), "stale"),
        "outside stroke": (variant(stroke=[[0.2] * model.size] * 3), "outside the stroke"),
        "limits above the grid's": (variant(max_dq=[1.0] * model.size), "exceeds this grid's actuator limit"),
        "too fast for its limits": (variant(stroke=jump), "exceeds the stated limit"),
        "interlink": (encode(message_for(model, stretched)), "and cup 5 (row 1, col 1) would stretch"),
        "discontinuous": (encode(message_for(model, strokes_between(model, start + 0.01, start + 0.03))), "discontinuous"),
        "suction cup index": (variant(suction=[{"at": 0, "cups": [99], "on": True}]), "cup indices"),
        "start_at far ahead": (variant(start_at=time.time() + 60.0), "start_at"),
    }


def test_every_bad_command_is_refused_with_its_reason_and_nothing_moves(sim_grid, grid_model):
    cell, watch, _, process = sim_grid
    before = watch.latest()
    for label, (payload, expected) in _bad(grid_model, np.asarray(before.stroke)).items():
        ack = send(cell, payload)
        assert not ack.accepted, label
        assert expected in ack.reason, f"{label}: {ack.reason}"
    after = watch.wait(lambda s: s.seq > before.seq + 2, what="more states")
    assert after.mode == "idle" and np.allclose(after.stroke, before.stroke) and process.poll() is None


def test_heartbeat_loss_stops_along_the_profiles_holds_and_resumes_only_once_it_is_back(sim_grid, grid_model):
    cell, watch, heartbeat, _ = sim_grid
    grid = cell.grid("grid")
    start = np.asarray(watch.latest().stroke)
    goal = start + 0.1
    message = message_for(grid_model, strokes_between(grid_model, start, goal))
    grid.send(message)
    watch.wait(lambda s: s.trajectory_id == message.id and max(s.velocity) > 0.05, what="moving fast")
    heartbeat.go_silent()
    stopped = watch.wait(lambda s: s.mode == "protective_stop", what="latched stop")
    assert "heartbeat missing" in stopped.reason
    assert stopped.trajectory_id == message.id, "a safety stop holds the trajectory (a held ply is not dropped)"
    assert np.all(np.asarray(stopped.stroke) < goal - 1e-3)  # it did not finish
    assert np.allclose(stopped.velocity, 0.0, atol=1e-3)
    # the stop is jerk-limited along the profiles: velocities change smoothly, all actuators together
    run = [s for s in watch.states if s.trajectory_id == message.id]
    v = np.array([s.velocity for s in run])
    t = np.array([s.t for s in run])
    accel = np.abs(np.diff(v, axis=0)) / np.diff(t)[:, None]
    assert accel.max() < 2 * 2 * grid_model.max_acceleration_m_s2  # within the sim's hard actuator limits
    with pytest.raises(DriverError, match="cause persists"):
        grid.reset()
    with pytest.raises(DriverError, match="latched"):
        grid.send(message_for(grid_model, strokes_between(grid_model, np.asarray(stopped.stroke), start)))
    heartbeat.resume()
    watch.wait(lambda s: s.seq > stopped.seq + 5, what="states after the heartbeat is back")
    assert watch.latest().mode == "protective_stop", "the latch does not clear by itself"
    # the proxy resets and resumes the held trajectory once the monitor has said go for a while
    said = []
    outcome = grid.follow(message.id, Control(), lambda status, reason="": said.append((status, reason)))
    assert outcome.status is Status.SUCCEEDED, outcome.reason
    assert said[0][0] is Status.PAUSED and "heartbeat missing" in said[0][1] and said[-1][0] is Status.RUNNING
    done = watch.wait(lambda s: s.mode == "idle", what="idle at the goal")
    assert np.allclose(done.stroke, goal, atol=2e-4), "resumed from the stop point to the goal"


def test_an_idle_grid_latched_by_a_heartbeat_gap_takes_the_next_trajectory_once_it_is_back(sim_grid, grid_model):
    cell, watch, heartbeat, _ = sim_grid
    grid = cell.grid("grid")
    heartbeat.go_silent()
    latched = watch.wait(lambda s: s.mode == "protective_stop", what="idle latch")
    assert "heartbeat missing" in latched.reason and latched.trajectory_id is None
    start = np.asarray(latched.stroke)
    with pytest.raises(DriverError, match="latched"):  # refused while the gap lasts: no reset while the cause persists
        grid.send(message_for(grid_model, strokes_between(grid_model, start, start + 0.03)))
    heartbeat.resume()
    cell.wait_safety(timeout_s=2.0)
    outcome = grid.execute(message_for(grid_model, strokes_between(grid_model, start, start + 0.03)), Control())
    assert outcome.status is Status.SUCCEEDED, outcome.reason


def test_stop_command_aborts_and_start_at_delays_the_start(sim_grid, grid_model):
    cell, watch, _, _ = sim_grid
    grid = cell.grid("grid")
    start = np.asarray(watch.latest().stroke)
    start_at = time.time() + 0.3
    message = message_for(grid_model, strokes_between(grid_model, start, start + 0.08), start_at=start_at)
    grid.send(message)
    first = watch.wait(lambda s: s.trajectory_id == message.id and max(s.velocity) > 1e-4, what="moving")
    assert first.t >= start_at - 0.01
    waiting = [s for s in watch.states if s.trajectory_id == message.id and s.t < start_at - 0.02]
    assert waiting and all("waiting to start" in s.reason for s in waiting)
    control = Control()
    control.abort("operator stop")
    outcome = grid.follow(message.id, control)
    assert outcome.status is Status.ABORTED and "operator stop" in outcome.reason
    assert watch.wait(lambda s: s.mode == "protective_stop", what="latched").reason.startswith("stop requested")


def test_a_long_pass_goes_as_a_binary_frame_and_runs_without_a_latch(sim_grid, grid_model):
    """A 140 s pass at 4 ms (a move, then 35,000 samples of holding the ply) is sent as a frame,
    as the driver offers, is accepted, and moves the grid with no stop on the way (decoding it held
    nothing up)."""
    cell, watch, _, _ = sim_grid
    state = watch.latest()
    assert FRAME_ENCODING in state.encodings
    start = np.asarray(state.stroke)
    move = strokes_between(grid_model, start, start + 0.04, dt=0.004)
    stroke = np.vstack([move, np.repeat(move[-1:], 35_000, axis=0)])
    # the strokes go in as an array, unvalidated: pydantic over 420,000 floats is one long call that
    # holds this process's GIL and with it the test heartbeat (the cell's monitor is its own process)
    message = message_for(grid_model, stroke[:3], [(0, [0, 1], True)], dt=0.004).model_copy(update={"stroke": stroke})
    payload = grid_payload(message, state.encodings)
    cut = payload.index(b"\n")  # a header line, then K × N float64 (no JSON of the strokes: it would hold
    assert len(payload) - cut - 1 == stroke.size * 8  # this process's GIL, and the test heartbeat, for a while)
    grid = cell.grid("grid")
    assert FRAME_ENCODING in grid.wait_state().encodings  # the proxy has heard the driver's offer
    sent_at = time.time()
    grid.send(message)  # and picks the frame itself
    moving = watch.wait(lambda s: s.trajectory_id == message.id and np.min(np.asarray(s.stroke) - start) > 1e-3, what="the pass under way")
    assert moving.mode == "running" and moving.suction[0] and moving.suction[1], moving
    stops = [f"{s.mode}: {s.reason}" for s in watch.states if s.t > sent_at and s.mode in ("stopping", "protective_stop", "fault")]
    assert not stops, stops[0]
    grid.stop("test over")
    watch.wait(lambda s: s.mode == "protective_stop" and s.trajectory_id is None, what="stopped, latched")


def _frame(model, stroke, **changes) -> bytes:
    limits = model.limits()
    header = GridTrajectoryFrame(
        id=f"f{time.monotonic_ns()}",
        rows=model.rows,
        cols=model.cols,
        dt=0.01,
        samples=stroke.shape[0],
        max_dq=limits.max_velocity.tolist(),
        max_ddq=limits.max_acceleration.tolist(),
        max_dddq=limits.max_jerk.tolist(),
    )
    if not changes:
        return encode_grid_trajectory_frame(header, stroke)
    # a frame the encoder would refuse to write: the header as told, the bytes as given
    return encode(header.model_copy(update=changes)) + b"\n" + np.ascontiguousarray(stroke, dtype="<f8").tobytes()


def test_a_malformed_frame_is_refused_with_its_reason_and_nothing_moves(sim_grid, grid_model):
    cell, watch, _, process = sim_grid
    before = watch.latest()
    start = np.asarray(before.stroke)
    stroke = strokes_between(grid_model, start, start + 0.03)
    good = _frame(grid_model, stroke)
    cut = good.index(b"\n")
    nan = stroke.copy()
    nan[4, 2] = float("nan")
    cases = {
        "truncated": (good[:-8], "bytes after the header, expected"),
        "extra bytes": (good + b"\0" * 8, "bytes after the header, expected"),
        "samples lie": (_frame(grid_model, stroke, samples=stroke.shape[0] + 1), "bytes after the header, expected"),
        "no cups": (_frame(grid_model, stroke, rows=0), "bytes after the header, expected"),
        "header not JSON": (b'{"arrays":nope\n' + good[cut + 1 :], "not JSON"),
        "big-endian": (good[:cut].replace(b'"<f8"', b'">f8"') + good[cut:], "GridTrajectoryFrame.dtype"),
        "version": (good[:cut].replace(b'"v":1', b'"v":2') + good[cut:], "unsupported message version"),
        "shape": (_frame(grid_model, stroke.reshape(-1, 6), rows=2, cols=3, samples=2 * stroke.shape[0]), "do not match this grid"),
        "nan": (_frame(grid_model, nan), "not finite"),
        "stale": (_frame(grid_model, stroke, t=time.time() - 10.0), "stale"),
    }
    for label, (payload, expected) in cases.items():
        ack = send(cell, payload)
        assert not ack.accepted, label
        assert expected in ack.reason, f"{label}: {ack.reason}"
    after = watch.wait(lambda s: s.seq > before.seq + 2, what="more states")
    assert after.mode == "idle" and np.allclose(after.stroke, before.stroke) and process.poll() is None
    ack = send(cell, _frame(grid_model, stroke))
    assert ack.accepted, f"the well-formed frame is accepted: {ack.reason}"
