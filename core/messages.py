"""The wire contract, version 1: key expressions and messages, in this one module.

``docs/protocol.md`` is generated from this module
(``python -m drapecell.core.messages > docs/protocol.md``) and a test keeps the two in step.
Frames: ``world`` is the cell frame, which drapecell takes to be the ``base`` frame of the cell's
arm (UR convention: at the home pose the arm reaches toward −x). Messages are JSON (UTF-8), except
the binary payloads (``rgbd`` frames, arm and grid trajectory frames): a JSON header line, then raw arrays.
Every message carries ``v`` and ``t`` (sender clock, UNIX seconds); streams carry ``seq``. Decoding checks the version first so an old or new sender gets a clear
reason, then the fields, and reports the first bad field by its path (``q[3][2]``).
"""

from __future__ import annotations

import json
import re
import time
from typing import Any, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .errors import MessageError

PROTOCOL_VERSION = 1
DEFAULT_CELL = "sim"
CLOCK_SKEW_REPORT_S = 0.25  # a driver clock this far from the monitor's (beyond transport delay) is reported [s]


# ---------------------------------------------------------------------------------------------
# key expressions
# ---------------------------------------------------------------------------------------------


def key(cell: str, *parts: str) -> str:
    """``drapecell/<cell>/<parts…>``; cell and names must be single, wildcard-free chunks."""
    for chunk in (cell, *parts):
        if not chunk or any(c in chunk for c in "/*$?#"):
            raise MessageError(f"invalid key chunk {chunk!r}: names may not be empty or contain / * $ ? #")
    return "/".join(("drapecell", cell, *parts))


def alive_key(cell: str, kind: str, name: str) -> str:
    return key(cell, "alive", kind, name)


def viewer_ready_key(cell: str, pid: int) -> str:
    """A live viewer's liveliness token once it is drawing the cell (outside ``alive/``: a viewer
    that closes is no device lost)."""
    return key(cell, "view", str(pid), "ready")


def alive_prefix(cell: str) -> str:
    return f"drapecell/{cell}/alive/**"


def device_key(cell: str, kind: str, name: str, leaf: str) -> str:
    """``drapecell/<cell>/<kind>/<name>/<leaf>`` for kind cobot|grid|camera and leaf state|execute|…"""
    return key(cell, kind, name, leaf)


def safety_state_key(cell: str) -> str:
    return key(cell, "safety", "state")


def humans_key(cell: str) -> str:
    return key(cell, "perception", "humans")


def run_progress_key(cell: str) -> str:
    """``drapecell/<cell>/run/progress``: where a run's ``RunProgress`` reports go."""
    return key(cell, "run", "progress")


# ---------------------------------------------------------------------------------------------
# messages
# ---------------------------------------------------------------------------------------------

Mode = Literal["idle", "running", "paused", "stopping", "protective_stop", "fault"]
ProgressStatus = Literal["running", "paused", "succeeded", "aborted", "failed"]


class Message(BaseModel):
    """Common header. Unknown fields are rejected: a typo must not pass as an ignored field."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=True)

    v: int = PROTOCOL_VERSION
    t: float = Field(default_factory=time.time, description="sender clock, seconds since the UNIX epoch")


class ToolAction(BaseModel):
    model_config = ConfigDict(extra="forbid")

    at: int = Field(ge=0, description="sample index at which the action happens")
    tool: str
    command: str
    value: Any = None


class JointTrajectory(Message):
    """runtime → cobot driver on ``…/cobot/<name>/execute``; answered by an ``Ack``."""

    id: str = Field(min_length=1)
    joint_names: list[str]
    dt: float = Field(description="sample period [s]")
    q: list[list[float]] = Field(description="[rad], K × dof")
    dq: list[list[float]] = Field(description="[rad/s], K × dof")
    ddq: list[list[float]] = Field(description="[rad/s²], K × dof")
    max_dq: list[float] = Field(description="velocity limits it was planned for [rad/s]")
    max_ddq: list[float] = Field(description="acceleration limits it was planned for [rad/s²]")
    max_dddq: list[float] = Field(description="jerk limits it was planned for [rad/s³]")
    actions: list[ToolAction] = Field(default_factory=list)
    start_at: float | None = Field(
        default=None, description="UNIX time [s] to start at (null: at once), so several devices can start together"
    )


class JointTrajectoryFrame(Message):
    """The JSON header line of a binary ``…/cobot/<name>/execute`` payload (``encode_trajectory_frame``),
    sent only to a driver whose state lists ``f64le`` in ``encodings``: after it and a newline come
    ``q``, ``dq`` and ``ddq``, each ``samples`` × len(``joint_names``) little-endian float64,
    row-major, nothing else. The same trajectory as a ``JointTrajectory``, read without parsing
    numbers (a 100,000-sample trajectory is 14 MB here and 30 MB of JSON)."""

    id: str = Field(min_length=1)
    joint_names: list[str]
    dt: float = Field(description="sample period [s]")
    samples: int = Field(ge=1, description="K, samples per array")
    arrays: Literal["q,dq,ddq"] = Field(default="q,dq,ddq", description="the arrays after the header, in order ([rad], [rad/s], [rad/s²])")
    dtype: Literal["<f8"] = Field(default="<f8", description="little-endian IEEE 754 float64")
    max_dq: list[float] = Field(description="velocity limits it was planned for [rad/s]")
    max_ddq: list[float] = Field(description="acceleration limits it was planned for [rad/s²]")
    max_dddq: list[float] = Field(description="jerk limits it was planned for [rad/s³]")
    actions: list[ToolAction] = Field(default_factory=list)
    start_at: float | None = Field(default=None, description="as in JointTrajectory")


class CobotState(Message):
    """cobot driver → all on ``…/cobot/<name>/state`` at ≥ 100 Hz."""

    seq: int
    joint_names: list[str]
    q: list[float] = Field(description="[rad]")
    dq: list[float] = Field(description="[rad/s]")
    tcp: list[float] = Field(description="[x, y, z, qx, qy, qz, qw] in base [m]")
    mode: Mode
    speed_scale: float = Field(description="as applied, 0..1")
    trajectory_id: str | None = None
    reason: str = ""
    heartbeat_gap_s: float | None = Field(
        default=None,
        description="the largest interval between safety heartbeats as this driver received them, since its previous state message [s]",
    )
    clock_offset_s: float | None = Field(
        default=None,
        description="this driver's clock minus the safety monitor's, from the heartbeats' stamps (upper bound: transport delay adds) [s]",
    )
    encodings: list[str] = Field(
        default_factory=lambda: ["json"],
        description="the `execute` payload encodings this driver decodes: `json`, and `f64le` (a `JointTrajectoryFrame`)",
    )


class GridState(Message):
    """grid-tool driver → all on ``…/grid/<name>/state`` at ≥ 50 Hz."""

    seq: int
    rows: int
    cols: int
    stroke: list[float] = Field(description="[m], row-major rows × cols")
    velocity: list[float] = Field(description="[m/s]")
    suction: list[bool]
    mode: Mode
    speed_scale: float
    trajectory_id: str | None = None
    reason: str = ""
    heartbeat_gap_s: float | None = Field(
        default=None,
        description="the largest interval between safety heartbeats as this driver received them, since its previous state message [s]",
    )
    clock_offset_s: float | None = Field(
        default=None,
        description="this driver's clock minus the safety monitor's, from the heartbeats' stamps (upper bound: transport delay adds) [s]",
    )
    encodings: list[str] = Field(
        default_factory=lambda: ["json"],
        description="the `execute` payload encodings this driver decodes: `json`, and `f64le` (a `GridTrajectoryFrame`)",
    )


class SuctionEvent(BaseModel):
    model_config = ConfigDict(extra="forbid")

    at: int = Field(ge=0)
    cups: list[int]
    on: bool


class GridTrajectory(Message):
    """runtime → grid driver on ``…/grid/<name>/execute``; answered by an ``Ack``."""

    id: str = Field(min_length=1)
    rows: int
    cols: int
    dt: float
    stroke: list[list[float]] = Field(description="[m] per sample, row-major")
    suction: list[SuctionEvent] = Field(default_factory=list)
    max_dq: list[float]
    max_ddq: list[float]
    max_dddq: list[float]
    start_at: float | None = Field(
        default=None, description="UNIX time [s] to start at (null: at once), so the grid and the arm can start together"
    )


class GridTrajectoryFrame(Message):
    """The JSON header line of a binary ``…/grid/<name>/execute`` payload
    (``encode_grid_trajectory_frame``), sent only to a grid driver whose state lists ``f64le`` in
    ``encodings``: after it and a newline comes ``stroke``, ``samples`` × (``rows`` · ``cols``)
    little-endian float64, row-major, nothing else. The same trajectory as a ``GridTrajectory``,
    read without parsing numbers (a 200 s pass of a 12 × 10 grid at 250 Hz, 50,000 samples, is
    48 MB here and over 100 MB of JSON)."""

    id: str = Field(min_length=1)
    rows: int
    cols: int
    dt: float = Field(description="sample period [s]")
    samples: int = Field(ge=1, description="K, samples in the array")
    arrays: Literal["stroke"] = Field(default="stroke", description="the array after the header ([m] per sample, row-major)")
    dtype: Literal["<f8"] = Field(default="<f8", description="little-endian IEEE 754 float64")
    suction: list[SuctionEvent] = Field(default_factory=list)
    max_dq: list[float]
    max_ddq: list[float]
    max_dddq: list[float]
    start_at: float | None = Field(default=None, description="as in GridTrajectory")


class Command(Message):
    """The payload of ``stop``, ``reset``, ``pause`` and ``resume`` queries (the header only)."""

    reason: str = ""


class Ack(Message):
    accepted: bool
    id: str = ""
    reason: str = ""


class Progress(Message):
    seq: int = 0
    id: str
    index: int
    total: int
    status: ProgressStatus
    reason: str = ""


RunPhase = Literal["planning", "executing", "judging"]


class RunProgress(Message):
    """runtime → anyone (a dashboard) on ``…/run/progress``: how far a run is, the same reports the
    run record's ``events.jsonl`` holds as ``planning_progress``, ``executing_progress`` and
    ``judging_progress`` (at every feature planned and at least every 2 s while planning; at every
    trajectory begun; at least every second while judging). Nobody needs to listen."""

    seq: int = 0
    run_id: str = Field(min_length=1)
    phase: RunPhase
    step: int = Field(ge=0, description="the step it is at (0-based)")
    done: int = Field(ge=0, description="planning: features planned; executing: trajectories begun; judging: strokes judged")
    total: int = Field(ge=0, description="of how many (planning: the step's features, 0 until its planner says)")
    steps: int | None = Field(default=None, description="planning: the recipe's steps")
    skill: str = Field(default="", description="planning: the step's skill")
    feature: str = Field(default="", description="planning: the feature being planned")
    strokes: int | None = Field(default=None, description="planning: strokes planned so far in this step")
    strokes_total: int | None = Field(default=None, description="planning: strokes planned so far in every step")
    elapsed_s: float | None = Field(default=None, description="planning: since planning began [s]")
    eta_s: float | None = Field(default=None, description="planning: estimated time left in this step [s] (null: not yet known)")
    detail: str = ""


class Person(BaseModel):
    model_config = ConfigDict(extra="forbid")

    id: str
    points: list[list[float]] = Field(description="[[x, y, z]…] in world [m], the points nearest the robot")


class Humans(Message):
    seq: int = 0
    frame: Literal["world"] = "world"
    people: list[Person]
    sensor: str


class SafetyState(Message):
    """safety monitor → drivers and runtime on ``…/safety/state`` at ≥ 100 Hz: the heartbeat."""

    seq: int
    speed_scale: float = Field(ge=0.0, le=1.0)
    stop: bool
    zone: Literal["clear", "reduced", "protective"]
    min_distance: float | None = Field(default=None, description="[m], null when nobody is seen")
    separation_required: float = Field(description="[m]")
    reason: str = ""


class Intrinsics(BaseModel):
    """Pinhole intrinsics [px] of an image (no distortion: the sim and RealSense's rectified streams)."""

    model_config = ConfigDict(extra="forbid")

    fx: float = Field(gt=0)
    fy: float = Field(gt=0)
    cx: float
    cy: float


class CameraInfo(Message):
    """camera driver's reply on ``…/camera/<name>/info``: what its ``rgbd`` frames will carry."""

    name: str
    model: str = Field(description="e.g. 'sim D455'")
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    fps: float = Field(gt=0, description="nominal frame rate [1/s]")
    depth_scale: float = Field(gt=0, description="[m] per depth unit")
    intrinsics: Intrinsics
    T_world_camera: list[list[float]] = Field(description="4 × 4, row-major; camera frame x right, y down, z forward")
    depth_noise: str = Field(default="", description="the depth noise model, in words")
    serial: str = Field(default="", description="the device's serial number ('' for a simulated camera)")


class RgbdFrame(Message):
    """The JSON header line of a binary ``…/camera/<name>/rgbd`` payload (``encode_rgbd``): after it
    and a newline come the colour bytes (H × W × 3, rgb8) and the depth bytes (H × W, uint16 LE).
    Colour is aligned to depth: pixel (u, v) of both images is the same ray."""

    seq: int
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    depth_scale: float = Field(gt=0, description="[m] per depth unit; 0 means no depth")
    intrinsics: Intrinsics
    T_world_camera: list[list[float]] = Field(description="4 × 4, row-major")
    color: Literal["rgb8"] = "rgb8"
    depth: Literal["u16"] = "u16"
    frame_number: int | None = Field(default=None, description="the device's own frame counter (null: none)")
    dropped: int = Field(default=0, ge=0, description="frames the device counted that never reached the bus, since the first that did")
    t_capture: float | None = Field(
        default=None,
        description="when the device took the frame, UNIX s on the sender's clock (null: the device has no clock in common with it)",
    )


M = TypeVar("M", bound=Message)

MESSAGE_TYPES: tuple[type[Message], ...] = (
    JointTrajectory,
    JointTrajectoryFrame,
    CobotState,
    GridTrajectory,
    GridTrajectoryFrame,
    GridState,
    Command,
    Ack,
    Progress,
    RunProgress,
    Humans,
    SafetyState,
    CameraInfo,
    RgbdFrame,
)


# ---------------------------------------------------------------------------------------------
# codec
# ---------------------------------------------------------------------------------------------


def encode(message: Message) -> bytes:
    """JSON bytes; NaN and infinities are written as JSON5-style tokens so a receiver can reject them."""
    return json.dumps(message.model_dump(mode="python"), allow_nan=True, separators=(",", ":")).encode()


def _path(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(message)"


def decode(kind: type[M], payload: bytes | str | None) -> M:
    """Parse ``payload`` as ``kind``; raises MessageError naming the type and the first bad field."""
    name = kind.__name__
    if payload is None or len(payload) == 0:
        raise MessageError(f"{name}: empty payload")
    # pydantic's own JSON parser first: it holds the GIL about half as long as json.loads and a
    # validation (28 vs 60-75 ms for a 3 MB trajectory), and a driver's heartbeat callback waits
    # for the GIL. Whatever it refuses goes the slow way below, which names the problem.
    try:
        message = kind.model_validate_json(payload)
        if getattr(message, "v", None) == PROTOCOL_VERSION:
            return message
    except ValidationError:
        pass
    try:
        raw = json.loads(payload)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MessageError(f"{name}: not JSON ({exc})") from exc
    except RecursionError as exc:  # no message of the protocol nests more than a few levels
        raise MessageError(f"{name}: JSON nested too deeply to parse (a protocol message nests at most 4 levels)") from exc
    if not isinstance(raw, dict):
        raise MessageError(f"{name}: expected a JSON object, got {type(raw).__name__}")
    version = raw.get("v")
    if version != PROTOCOL_VERSION:
        raise MessageError(f"{name}: unsupported message version {version!r} (this side speaks v{PROTOCOL_VERSION})")
    try:
        return kind.model_validate(raw)
    except ValidationError as exc:
        first = exc.errors()[0]
        more = f" (and {exc.error_count() - 1} more)" if exc.error_count() > 1 else ""
        raise MessageError(f"{name}.{_path(first['loc'])}: {first['msg']}{more}") from exc


def encode_rgbd(header: RgbdFrame, color, depth) -> bytes:
    """One binary ``rgbd`` payload: the header as a JSON line, then colour (H × W × 3 uint8) and
    depth (H × W little-endian uint16) bytes. Arrays are numpy (imported here only)."""
    import numpy as np

    h, w = header.height, header.width
    color = np.ascontiguousarray(color, dtype=np.uint8)
    depth = np.ascontiguousarray(depth, dtype="<u2")
    if color.shape != (h, w, 3) or depth.shape != (h, w):
        raise MessageError(f"RgbdFrame: colour {color.shape} / depth {depth.shape} do not match {h} × {w}")
    return encode(header) + b"\n" + color.tobytes() + depth.tobytes()


def decode_rgbd(payload: bytes):
    """(header, colour H × W × 3 uint8, depth H × W uint16) from one ``rgbd`` payload; MessageError
    when the header is bad or the byte count does not match it."""
    import numpy as np

    cut = payload.find(b"\n") if payload else -1
    if cut < 0:
        raise MessageError("RgbdFrame: no header line")
    header = decode(RgbdFrame, payload[:cut])
    h, w = header.height, header.width
    body = memoryview(payload)[cut + 1 :]
    if len(body) != h * w * 5:
        raise MessageError(f"RgbdFrame: {len(body)} bytes after the header, expected {h * w * 5} for {w} × {h}")
    color = np.frombuffer(body[: h * w * 3], dtype=np.uint8).reshape(h, w, 3)
    depth = np.frombuffer(body[h * w * 3 :], dtype="<u2").reshape(h, w)
    return header, color, depth


FRAME_ENCODING = "f64le"  # the name a driver lists in its state's ``encodings`` when it reads frames


def encode_trajectory_frame(header: JointTrajectoryFrame, q, dq, ddq) -> bytes:
    """One binary ``execute`` payload: the header as a JSON line, then q, dq, ddq as little-endian
    float64 (K × dof each). Arrays are numpy (imported here only)."""
    import numpy as np

    shape = (header.samples, len(header.joint_names))
    arrays = [np.ascontiguousarray(a, dtype="<f8") for a in (q, dq, ddq)]
    if any(a.shape != shape for a in arrays):
        raise MessageError(f"JointTrajectoryFrame: arrays {[list(a.shape) for a in arrays]} do not match {list(shape)}")
    return encode(header) + b"\n" + b"".join(a.tobytes() for a in arrays)


def decode_joint_trajectory(payload: bytes) -> JointTrajectory:
    """A ``JointTrajectory`` from an ``execute`` payload in either encoding: JSON, or a frame (a
    ``JointTrajectoryFrame`` line and raw arrays). From a frame, ``q``, ``dq`` and ``ddq`` are
    read-only numpy views of the payload, K × dof (no copy, no number parsing: decoding a
    100,000-sample trajectory takes microseconds and never holds the interpreter for long);
    MessageError when the header is bad or the byte count does not match it."""
    parts = _frame_parts(payload)
    if parts is None:
        return decode(JointTrajectory, payload)
    cut, body = parts
    header = decode(JointTrajectoryFrame, payload[:cut])
    k, dof = header.samples, len(header.joint_names)
    q, dq, ddq = _frame_arrays("JointTrajectoryFrame", body, 3, k, dof, f"3 arrays of {k} × {dof} float64")
    fields = header.model_dump(exclude={"samples", "arrays", "dtype"})
    fields["actions"] = header.actions
    return JointTrajectory.model_construct(**fields, q=q, dq=dq, ddq=ddq)


def _frame_parts(payload: bytes) -> tuple[int, memoryview] | None:
    """(header length, body) of a trajectory frame; None when ``payload`` is not one (then it is
    JSON). A frame's header line names its ``arrays``; a JSON trajectory is one line without."""
    cut = payload.find(b"\n") if payload else -1
    if cut < 0 or b'"arrays"' not in payload[:cut]:
        return None
    return cut, memoryview(payload)[cut + 1 :]


def _frame_arrays(name: str, body: memoryview, count: int, samples: int, width: int, what: str) -> list:
    """``count`` read-only K × width float64 views of ``body``; MessageError when the byte count
    does not match (no copy, no number parsing)."""
    import numpy as np

    expected = count * samples * width * 8
    if width <= 0 or len(body) != expected:
        raise MessageError(f"{name}: {len(body)} bytes after the header, expected {expected} for {what}")
    n = samples * width
    return [np.frombuffer(body, dtype="<f8", count=n, offset=i * n * 8).reshape(samples, width) for i in range(count)]


def encode_grid_trajectory_frame(header: GridTrajectoryFrame, stroke) -> bytes:
    """One binary grid ``execute`` payload: the header as a JSON line, then the strokes
    (K × rows·cols, [m]) as little-endian float64. Arrays are numpy (imported here only)."""
    import numpy as np

    shape = (header.samples, header.rows * header.cols)
    stroke = np.ascontiguousarray(stroke, dtype="<f8")
    if stroke.shape != shape:
        raise MessageError(f"GridTrajectoryFrame: stroke {list(stroke.shape)} does not match {list(shape)}")
    return encode(header) + b"\n" + stroke.tobytes()


def decode_grid_trajectory(payload: bytes) -> GridTrajectory:
    """A ``GridTrajectory`` from a grid ``execute`` payload in either encoding: JSON, or a frame
    (a ``GridTrajectoryFrame`` line and the raw strokes). From a frame, ``stroke`` is a read-only
    numpy view of the payload, K × rows·cols, so decoding never holds the interpreter for long;
    MessageError when the header is bad or the byte count does not match it."""
    parts = _frame_parts(payload)
    if parts is None:
        return decode(GridTrajectory, payload)
    cut, body = parts
    header = decode(GridTrajectoryFrame, payload[:cut])
    width = header.rows * header.cols if header.rows > 0 and header.cols > 0 else 0
    what = f"{header.samples} × {header.rows} · {header.cols} float64"
    (stroke,) = _frame_arrays("GridTrajectoryFrame", body, 1, header.samples, width, what)
    fields = header.model_dump(exclude={"samples", "arrays", "dtype", "suction"})
    return GridTrajectory.model_construct(**fields, suction=header.suction, stroke=stroke)


def describe() -> str:
    """The protocol's messages as markdown, generated from the models above (docs/protocol.md)."""
    lines = [
        "# drapecell wire protocol, version 1 — messages",
        "",
        "Generated from `drapecell.core.messages` (`python -m drapecell.core.messages > docs/protocol.md`);",
        "key expressions are in the module's docstring and functions; the rules below and in README.md.",
        "",
        "Rules:",
        "",
        "- `…/<kind>/<name>/pause` and `…/resume` queryables (payload `Command`, reply `Ack`) carry the skill",
        "  contract's physical pause: a jerk-limited stop along the path, then hold; `resume` continues from the",
        "  stop point. `stop`, `reset`, `pause` and `resume` all take a `Command` payload.",
        "- A *safety* stop (heartbeat missing, or `SafetyState.stop`) holds the interrupted trajectory at its stop",
        "  point (`Progress.status` `paused`, mode `protective_stop`); once `reset` is accepted (only when the",
        "  cause is gone) the trajectory waits, `paused`, for `resume`. A `stop` command ends it (`aborted`).",
        "- `JointTrajectory.start_at` and `GridTrajectory.start_at` (UNIX s, optional): accepted at once, started",
        "  at that time, so an arm and a grid tool start a synchronized motion together.",
        "- `world` is the cell frame, taken to be the `base` frame of the cell's arm.",
        "- Trajectory encodings, negotiated: a cobot or grid driver lists in every state's `encodings` the",
        "  `execute` payloads it reads. `json` is a `JointTrajectory` (`GridTrajectory`); `f64le` is a",
        "  `JointTrajectoryFrame` (`GridTrajectoryFrame`) header line, a newline and the raw arrays (as the `rgbd`",
        "  frames are sent). A sender uses `f64le` only with a driver that lists it, and JSON otherwise; a driver",
        "  tells the two apart by the header line (`arrays` in it).",
        "  Decoding and checking a trajectory, and writing its id for the replay rule (below), never hold up the",
        "  driver's heartbeat handling.",
        "- Time and replay rules: a command's `t` must lie within `COMMAND_STALE_S` (2 s) of the driver's",
        "  clock either way (too old or too far in the future: `stale`); a trajectory `id` runs once within",
        "  `REPLAY_WINDOW_S` (4 s) of its command's `t`: sent again in that time it is refused (`replay`) — later",
        "  the same bytes are stale, and the same id stamped anew is a new command (a cached plan run again) —,",
        "  by the same driver after a restart too: it",
        "  writes the newest 1,000 ids it executed, with their `t`, before it runs them, to",
        "  `<state dir>/<cell>/<kind>-<name>.executed.json` (`$DRAPECELL_STATE_DIR`, else",
        "  `$XDG_STATE_HOME/drapecell`, else `~/.local/state/drapecell`; a command may be stamped up to 2 s ahead,",
        '  so "refuse what predates the start" would not do). A file it cannot read makes it refuse every command',
        "  stamped before 2 s after its start. Drivers report `clock_offset_s` (their clock",
        "  minus the monitor's, from heartbeat stamps) and `heartbeat_gap_s` in every state, and log a skew",
        "  beyond `CLOCK_SKEW_REPORT_S` (0.25 s); a run records it in its `events.jsonl` (`clock_skew`, and",
        "  `clock_skew_gone` once the clocks agree again).",
        "- A live viewer declares `drapecell/<cell>/view/<pid>/ready` once it is drawing the cell (outside",
        "  `alive/`: a viewer that goes is no device lost); a run that started it waits for that token, at",
        "  most `VIEWER_READY_TIMEOUT_S` (30 s), before the first motion.",
        "- The runtime holds a liveliness token `drapecell/<cell>/alive/runtime/<run id>` for the run; the safety",
        "  monitor it started says `stop` for good once that token vanishes (the runtime died or hangs), for",
        "  0.5 s, then exits; every other process the runtime started (told the key in `DRAPECELL_RUNTIME_ALIVE`)",
        "  ends then too, a driver stopping its device first (as on SIGTERM).",
        "- A grid trajectory ends once the device confirms its last frame and valves; one it has not confirmed",
        "  1 s after the end (a Modbus link: two rounds of its requests at their timeout, if longer) fails with",
        "  the reason and latches a protective stop, which a reset clears only once the device confirms.",
        "",
    ]
    for kind in MESSAGE_TYPES:
        lines += [f"## {kind.__name__}", "", (kind.__doc__ or "").strip(), "", "| field | type | description |", "| --- | --- | --- |"]
        for field_name, info in kind.model_fields.items():
            annotation = info.annotation.__name__ if isinstance(info.annotation, type) else str(info.annotation)
            annotation = re.sub(r"\b[\w.]+\.(\w+)", r"\1", annotation)  # typing.X, module.Class → X, Class
            lines.append(f"| `{field_name}` | `{annotation}` | {info.description or ''} |")
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    print(describe())
