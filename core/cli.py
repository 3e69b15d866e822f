"""The `drapecell` command line.

Every user error is one line on stderr and exit code 2 — never a traceback. Heavy imports
(open3d, torch, placo) happen inside the commands that need them, so `drapecell driver` and
`drapecell validate` start quickly.
"""

from __future__ import annotations

import functools
import signal
import threading
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.table import Table

from .errors import DrapecellError, RecipeError
from .limits import SAFETY_TIMEOUT_S
from .realtime import claim_realtime

REALTIME_KINDS = ("cobot", "grid")
MAX_SAFETY_TIMEOUT_S = 0.5  # a driver that trusts a silent monitor longer than this is not fail-safe

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="drapecell: skills for human-robot collaborative draping of composite plies.",
)
out = Console(highlight=False, soft_wrap=True)
err = Console(stderr=True, highlight=False, soft_wrap=True)

ZenohOption = Annotated[Optional[Path], typer.Option("--zenoh", help="zenoh JSON5 config of a real cell (default: embedded loopback)")]
WorkersOption = Annotated[
    Optional[int], typer.Option("--workers", min=1, help="planning processes on this machine (default: every core; 1: no pool)")
]
ClusterOption = Annotated[
    Optional[str], typer.Option("--cluster", help="plan on the Dask scheduler at tcp://HOST:PORT (its workers see the recipe's files)")
]


def user_errors(func):
    """DrapecellError → its message, one line per problem, exit 2."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except RecipeError as exc:
            for problem in exc.problems:
                err.print(str(problem), markup=False, soft_wrap=True)
            err.print(f"{len(exc.problems)} problem(s)", markup=False)
            raise typer.Exit(2) from None
        except DrapecellError as exc:
            err.print(f"error: {exc}", markup=False, soft_wrap=True)
            raise typer.Exit(2) from None

    return wrapper


@app.command()
@user_errors
def validate(recipes: Annotated[list[Path], typer.Argument(help="recipe files")]) -> None:
    """Check recipes without running anything; every problem is printed as FILE:LINE:COL: message."""
    from .recipe import load_recipe
    from .runtime import plugin_host_for

    problems = []
    for path in recipes:
        try:
            load_recipe(path, host=plugin_host_for(path))
            out.print(f"{path}: ok")
        except RecipeError as exc:
            problems += exc.problems
    if problems:
        raise RecipeError(problems)


@app.command()
@user_errors
def plugins() -> None:
    """List every plugin: what it offers, its distribution and version, and whether it loaded."""
    from .plugins import load_plugins

    host = load_plugins()
    table = Table()
    for column in ("plugin", "kind", "offers", "distribution", "version", "status"):
        table.add_column(column, overflow="fold")
    for r in host.records:
        status = r.status if r.status == "loaded" else f"{r.status}: {r.error}"
        table.add_row(
            r.name, ", ".join(r.kinds) or "-", ", ".join(o.split(":", 1)[1] for o in r.offers) or "-", r.distribution, r.version, status
        )
    out.print(table)


@app.command()
@user_errors
def skills(as_json: Annotated[bool, typer.Option("--json", help="each skill's parameter schema as JSON")] = False) -> None:
    """List the installed skills and their parameters (with --json: the JSON Schema of each)."""
    import json

    from .plugins import load_plugins
    from .schema import skill_schemas

    host = load_plugins()
    found = skill_schemas(host.skills(), {name: host.owner("skill", name) or "?" for name in host.skills()})
    if as_json:
        print(json.dumps(found, indent=2))
        return
    table = Table("skill", "plugin", "parameters", "what it does")
    for name, entry in found.items():
        table.add_row(name, entry["plugin"], ", ".join(entry["params"].get("properties", {})) or "-", entry["doc"])
    out.print(table)


@app.command()
@user_errors
def schema(out_file: Annotated[Optional[Path], typer.Option("--out", help="write it here (default: print it)")] = None) -> None:
    """The JSON Schema of recipe files for editors, each step's params checked against its skill."""
    import json

    from .plugins import load_plugins
    from .schema import recipe_schema

    text = json.dumps(recipe_schema(load_plugins().skills()), indent=2) + "\n"
    if out_file is None:
        print(text, end="")
    else:
        out_file.write_text(text, encoding="utf-8")
        out.print(f"recipe schema written to {out_file}", markup=False)


@app.command()
@user_errors
def run(
    recipe: Annotated[Path, typer.Argument(help="recipe file")],
    zenoh: ZenohOption = None,
    runs_dir: Annotated[Path, typer.Option(help="where run records go")] = Path("runs"),
    connect_timeout: Annotated[float, typer.Option(help="how long to wait for the cell's devices [s]")] = 30.0,
    monitor_zenoh: Annotated[
        Optional[Path], typer.Option(help="the safety monitor's own zenoh config (its identity in a cell with access control)")
    ] = None,
    view: Annotated[bool, typer.Option("--view", help="start `drapecell view` beside the run")] = False,
    view_to: Annotated[str, typer.Option(help="with --view: viewer (native), web, or FILE.rrd")] = "viewer",
    record_camera_hz: Annotated[
        float, typer.Option(min=0.0, max=30.0, help=("camera frames kept in the run record per second (0: none)"))
    ] = 1.0,
    plan_dir: Annotated[
        Optional[Path], typer.Option("--plan", help="execute this plan (a `drapecell plan --out` folder) instead of planning")
    ] = None,
    plan_cache: Annotated[bool, typer.Option(help="reuse the cached plan of an unchanged recipe")] = True,
    workers: WorkersOption = None,
    cluster: ClusterOption = None,
) -> None:
    """Run a recipe. Ctrl-C stops the arm and ends the run; SIGUSR1 pauses, SIGUSR2 resumes."""
    from .plan_parallel import Fanout, cluster_address, default_workers, export
    from .progress_view import ConsoleProgress

    export(Fanout(workers or default_workers(), cluster_address(cluster) if cluster else None))  # the planning child's
    from .runtime import Runtime
    from .skill import Control

    view_args = None
    if view:
        from .view.sink import Target

        Target.parse(view_to)  # a bad target is the user's error before anything starts
        view_args = ["--to", str(Path(view_to).resolve()) if view_to.endswith(".rrd") else view_to]
    control = Control()
    interrupts = {"count": 0}

    def on_interrupt(signum, _frame):
        interrupts["count"] += 1
        if interrupts["count"] > 1:
            raise KeyboardInterrupt
        control.abort("interrupted (Ctrl-C)" if signum == signal.SIGINT else "terminated (SIGTERM)")
        if control.planning:  # minutes of planning with the arm standing still: end it now
            from .errors import Interrupted

            control.planning = False  # once
            raise Interrupted(f"planning {control.abort_reason}")

    signal.signal(signal.SIGINT, on_interrupt)
    signal.signal(signal.SIGTERM, on_interrupt)
    signal.signal(signal.SIGUSR1, lambda *_: control.pause())
    signal.signal(signal.SIGUSR2, lambda *_: control.resume())
    runtime = Runtime(
        recipe,
        zenoh_config=zenoh,
        runs_dir=runs_dir,
        control=control,
        say=lambda m: out.print(m, markup=False, soft_wrap=True),
        connect_timeout_s=connect_timeout,
        monitor_zenoh=monitor_zenoh,
        view=view_args,
        camera_record_hz=record_camera_hz,
        plan_dir=plan_dir,
        use_plan_cache=plan_cache,
    )
    with ConsoleProgress() as bars:
        runtime.on_progress = bars
        outcome = runtime.run()
    table = Table("step", "skill", "status", "planned [s]", "executed [s]", "notes")
    for s in outcome.steps:
        table.add_row(str(s.index), s.skill, s.status.value, f"{s.planned_s:.2f}", f"{s.executed_s:.2f}", s.reason or s.summary)
    out.print(table)
    out.print(f"run {outcome.status}{': ' + outcome.reason if outcome.reason else ''}", markup=False, soft_wrap=True)
    out.print(f"run record: {outcome.run_dir}", markup=False, soft_wrap=True)
    if outcome.status != "succeeded":
        raise typer.Exit(130 if control.abort_reason and "interrupted" in control.abort_reason else 1)


@app.command()
@user_errors
def plan(
    recipe: Annotated[Path, typer.Argument(help="recipe file")],
    out_dir: Annotated[Path, typer.Option("--out", help="where the plan file, reports and pictures go")] = Path("plan"),
    plan_cache: Annotated[bool, typer.Option(help="reuse the cached plan of an unchanged recipe")] = True,
    workers: WorkersOption = None,
    cluster: ClusterOption = None,
) -> None:
    """Plan every step without a cell: the plan file `run --plan` executes, a validation report and a picture per step."""
    from .dry_run import dry_run
    from .plan_parallel import cluster_address, fanning_out
    from .progress_view import ConsoleProgress

    try:
        with fanning_out(workers, cluster_address(cluster) if cluster else None), ConsoleProgress() as view:
            previews = dry_run(recipe, out_dir, use_cache=plan_cache, on_progress=view)
    except KeyboardInterrupt:  # the folder is renamed into place only when complete: nothing was written
        err.print(f"plan interrupted (Ctrl-C): {out_dir} left as it was", markup=False)
        raise typer.Exit(130) from None
    table = Table("step", "skill", "trajectories", "duration [s]", "valid", "notes")
    for p in previews:
        count = str(p.trajectories) + (f" + {p.device_motions}" if p.device_motions else "")
        table.add_row(str(p.index), p.skill, count, f"{p.duration_s:.2f}", "yes" if p.ok else "NO", p.worst or p.summary)
    out.print(table)
    out.print(f"plan written to {out_dir}", markup=False)
    if not all(p.ok for p in previews):
        raise typer.Exit(1)


def _bus_settings(zenoh: Optional[Path], connect: Optional[str]):
    from .bus import BusSettings

    if zenoh is not None:  # with --connect too: a helper beside the session that owns the config
        return BusSettings(config_file=zenoh, connect=[connect] if connect else [], listen=[])
    return BusSettings.loopback(connect=[connect] if connect else [])


def _serve_until_signalled(serve, bus=None, what: str = "") -> None:
    """``serve(stop)`` until SIGINT or SIGTERM — or, in a process a runtime started on ``bus``,
    until that runtime vanishes (``processes.end_with_runtime``; then the process leaves at once
    once ``serve`` is done: its session's hub is gone)."""
    from .processes import end_with_runtime, leave_at_once

    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    watch = end_with_runtime(bus, stop, what) if bus is not None else None
    try:
        serve(stop)
    finally:
        if watch is not None:
            watch.close()
    if watch is not None and watch.gone:
        leave_at_once(0)


@app.command()
@user_errors
def driver(
    kind: Annotated[Optional[str], typer.Argument(help="cobot | grid | camera")] = None,
    backend: Annotated[str, typer.Option(help="backend plugin, e.g. sim")] = "sim",
    option: Annotated[Optional[list[str]], typer.Option("--option", help="backend option key=value (repeatable; see --list)")] = None,
    list_backends: Annotated[bool, typer.Option("--list", help="list the installed backends and their options, then exit")] = False,
    name: Annotated[str, typer.Option(help="device name in key expressions")] = "arm",
    cell: Annotated[str, typer.Option(help="cell id")] = "sim",
    zenoh: ZenohOption = None,
    connect: Annotated[Optional[str], typer.Option(help="loopback endpoint to dial (the sim cell uses this)")] = None,
    robot: Annotated[str, typer.Option(help="robot model for a cobot")] = "ur10",
    initial_joints_deg: Annotated[Optional[str], typer.Option(help="sim start pose, comma-separated degrees")] = None,
    safety_timeout: Annotated[Optional[float], typer.Option(help="stop when no heartbeat for this long [s]")] = None,
    rows: Annotated[Optional[int], typer.Option(help="grid tool: rows of cups (default 10)")] = None,
    cols: Annotated[Optional[int], typer.Option(help="grid tool: columns of cups (default 12)")] = None,
    sim_speed: Annotated[int, typer.Option(min=1, max=20, help="sim backends: run this many times faster than real time")] = 1,
) -> None:
    """Run one driver process until SIGINT or SIGTERM (it stops its device first)."""
    from pydantic import ValidationError

    from .bus import Bus
    from .driver_api import DriverOptions, option_error_lines, parse_option_pairs
    from .plugins import load_plugins
    from .units import deg_to_rad

    host = load_plugins()
    backends = host.driver_backends()
    if list_backends:
        _print_backends(backends, kind)
        return
    if kind is None:
        raise DrapecellError("driver: give a KIND (cobot, grid or camera), or --list")
    entry = backends.get(f"{kind}/{backend}")
    if entry is None:
        known = ", ".join(backends) or "none"
        raise DrapecellError(f"no driver backend {kind}/{backend}; installed: {known}")
    try:
        backend_options = entry.validate_options(parse_option_pairs(option or []))
    except ValidationError as exc:
        raise DrapecellError("; ".join(option_error_lines(exc, entry.options, f"{entry.name} --option"))) from None
    joints = None
    if initial_joints_deg:
        try:
            joints = [float(v) for v in deg_to_rad([float(x) for x in initial_joints_deg.split(",")])]
        except ValueError as exc:
            raise DrapecellError(f"--initial-joints-deg: expected comma-separated numbers, got {initial_joints_deg!r}") from exc
    if safety_timeout is not None and not 0.0 < safety_timeout <= MAX_SAFETY_TIMEOUT_S:
        raise DrapecellError(
            f"--safety-timeout {safety_timeout}: must be in (0, {MAX_SAFETY_TIMEOUT_S}] s (PROTOCOL default {SAFETY_TIMEOUT_S} s)"
        )
    options = DriverOptions(
        cell=cell,
        name=name,
        robot=robot,
        initial_joints=joints,
        safety_timeout_s=safety_timeout,
        rows=rows,
        cols=cols,
        sim_speed=sim_speed,
        backend_options=backend_options,
    )
    # motion drivers sleep between short cycles and must never miss the heartbeat: real-time; a
    # camera renders or encodes for tens of ms a frame and would starve the others at that class
    scheduling = claim_realtime() if kind in REALTIME_KINDS else "normal priority (compute-heavy device)"
    with Bus.open(_bus_settings(zenoh, connect)) as bus:
        err.print(f"driver {kind}/{backend} {name!r} on cell {cell!r} (zenoh id {bus.id}), {scheduling}", markup=False)
        _serve_until_signalled(lambda stop: entry.serve(bus, options, stop), bus, f"driver {kind} {name!r}")


def _print_backends(backends: dict, kind: Optional[str]) -> None:
    """`drapecell driver --list`: each backend, then one row per option (name, type, default, doc)."""
    from .driver_api import describe_options

    for name, entry in sorted(backends.items()):
        if kind is not None and entry.kind != kind:
            continue
        out.print(f"{name}: {entry.description}", markup=False)
        rows = describe_options(entry.options)
        if not rows:
            out.print("    (no options)", markup=False)
        for row in rows:
            out.print(f"    --option {row.name}=…  {row.type}, default {row.default}: {row.doc}", markup=False)


@app.command()
@user_errors
def analyze(
    mesh: Annotated[Path, typer.Argument(help="mould: STEP or IGES (units from the file), or a STL, OBJ or PLY mesh")],
    json_out: Annotated[bool, typer.Option("--json", help="print the full analysis as JSON")] = False,
    out_dir: Annotated[Optional[Path], typer.Option("--out", help="write <mesh>.analysis.json and .png here")] = None,
    units: Annotated[str, typer.Option(help="units of the mesh file: m, cm, mm, in")] = "m",
    selector: Annotated[str, typer.Option(help="tool selector: rules, or rules+predictor (learned scores)")] = "rules",
    flip: Annotated[bool, typer.Option("--flip", help="drape the side opposite the file's normals")] = False,
    drape_side: Annotated[
        Optional[str], typer.Option(help="a solid STEP/IGES: drape the skin facing +x, -x, +y, -y, +z or -z, or 'x,y,z'")
    ] = None,
    drape_within_deg: Annotated[
        float, typer.Option(help="with --drape-side: faces whose normals point within this angle of it (and those joined smoothly)")
    ] = 60.0,
) -> None:
    """Find the mould's edges and areas and the tool for each (or the human), with reasons."""
    from .geometry.analyze import analyze as run_analysis, summary_lines, to_json

    side: str | list[str] | None = drape_side
    if drape_side is not None and "," in drape_side:
        side = drape_side.split(",")
    doc = run_analysis(mesh, units=units, out_dir=out_dir, selector=selector, flip=flip, drape_side=side, drape_within_deg=drape_within_deg)
    out.print(to_json(doc) if json_out else "\n".join(summary_lines(doc)), markup=False, soft_wrap=True)


@app.command("synthesise-recording")
@user_errors
def synthesise_recording(
    scene: Annotated[Path, typer.Argument(help="camera scene, JSON: mould, camera_eye/target, resolution_scale, fps, robot, person")],
    out_file: Annotated[Path, typer.Argument(help="the RealSense recording to write (.db3)")],
    seconds: Annotated[float, typer.Option(min=0.1, help="its length [s]; it is written in real time")] = 12.0,
    arm_joints_deg: Annotated[
        Optional[str], typer.Option(help="the arm stands at these joints, comma-separated degrees (default: home)")
    ] = None,
) -> None:
    """Render a cell scene (the arm at rest, a scripted person) as a RealSense recording, to
    rehearse a cell's camera chain with `drapecell driver camera --backend realsense --option playback=…`."""
    from .perception.cell_scene import CellScene
    from .perception.rs_synth import synthesise_recording as synthesise
    from .units import deg_to_rad

    joints = None
    if arm_joints_deg:
        try:
            joints = deg_to_rad([float(x) for x in arm_joints_deg.split(",")])
        except ValueError as exc:
            raise DrapecellError(f"--arm-joints-deg: expected comma-separated numbers, got {arm_joints_deg!r}") from exc
    err.print(f"rendering {seconds:g} s of {scene}, then writing it in real time …", markup=False)
    rec = synthesise(CellScene.load(scene), out_file, seconds, joints)
    out.print(
        f"wrote {rec.path}: {rec.frames} frames, {rec.width}x{rec.height} @ {rec.fps} fps, {rec.duration_s:g} s "
        f"(the latest frame {rec.late_s_max * 1000:.0f} ms behind its slot)\n"
        f"play it: drapecell driver camera --backend realsense --name top --option playback={rec.path} "
        f"--option pose={rec.pose} --option width={rec.width} --option height={rec.height} --option fps={rec.fps}",
        markup=False,
    )


@app.command()
@user_errors
def router(zenoh: Annotated[Path, typer.Option("--zenoh", help="the router's zenoh config (mode: router)")]) -> None:
    """Run a zenoh router for a cell (authentication and access control come from its config)."""
    from .bus import Bus, BusSettings

    # every heartbeat between the monitor and the drivers passes through the router: it is scheduled
    # as they are (a router at normal priority on a loaded machine forwarded one late and the arm stopped)
    scheduling = claim_realtime()
    with Bus.open(BusSettings(config_file=zenoh)) as bus:
        err.print(
            f"zenoh router {bus.id} from {zenoh}, listening on {', '.join(bus.listen_endpoints()) or 'nothing'}, {scheduling}", markup=False
        )
        _serve_until_signalled(lambda stop: stop.wait())


@app.command("person-detector", hidden=True)
@user_errors
def person_detector(
    camera: Annotated[str, typer.Option(help="camera driver name")] = "top",
    cell: Annotated[str, typer.Option()] = "sim",
    robot: Annotated[str, typer.Option()] = "ur10",
    zenoh: ZenohOption = None,
    connect: Annotated[Optional[str], typer.Option()] = None,
) -> None:
    """People from a depth camera, published on perception/humans (the runtime starts it)."""
    from .bus import Bus
    from .safety.camera_detector import serve_camera_detector

    with Bus.open(_bus_settings(zenoh, connect)) as bus:
        _serve_until_signalled(lambda stop: serve_camera_detector(bus, cell, camera, robot, stop), bus, f"person detector {camera!r}")


@app.command("scripted-person", hidden=True)
@user_errors
def scripted_person(
    cell: Annotated[str, typer.Option()] = "sim",
    path_json: Annotated[str, typer.Option()] = "[]",
    speed: Annotated[float, typer.Option()] = 1.0,
    start_after: Annotated[float, typer.Option()] = 1.0,
    dwell: Annotated[float, typer.Option()] = 2.0,
    leave: Annotated[bool, typer.Option()] = True,
    zenoh: ZenohOption = None,
    connect: Annotated[Optional[str], typer.Option()] = None,
) -> None:
    """Simulated person + perfect detector publishing Humans (the runtime starts it for sim recipes)."""
    import json

    from .bus import Bus
    from .safety.scripted_person import serve_scripted_person

    with Bus.open(_bus_settings(zenoh, connect)) as bus:
        _serve_until_signalled(
            lambda stop: serve_scripted_person(bus, cell, json.loads(path_json), speed, start_after, dwell, leave, stop),
            bus,
            "scripted person",
        )


@app.command()
@user_errors
def view(
    run_dir: Annotated[Optional[Path], typer.Argument(help="a run record to replay (runs/<id>); without it, join a running cell")] = None,
    zenoh: ZenohOption = None,
    connect: Annotated[Optional[str], typer.Option(help="the sim cell's endpoint (drapecell run prints it)")] = None,
    cell: Annotated[str, typer.Option(help="cell id")] = "sim",
    robot: Annotated[str, typer.Option(help="the cell's arm: ur3 | ur5 | ur10")] = "ur10",
    to: Annotated[str, typer.Option(help="viewer (native, here), web (served for another machine), or FILE.rrd")] = "viewer",
    web_port: Annotated[int, typer.Option(help="the web viewer's HTTP port")] = 9090,
    grpc_port: Annotated[int, typer.Option(help="the port the web viewer reads the stream from")] = 9876,
    follow_record: Annotated[
        Optional[Path], typer.Option(help="live: draw this run record's plans, coverage and grid tool as they are written")
    ] = None,
) -> None:
    """See the cell in rerun: live from a running cell, or a run record replayed (seekable)."""
    from .view.sink import Target, close_recording, open_recording

    target = Target.parse(to)
    say = lambda m: err.print(m, markup=False, soft_wrap=True)  # noqa: E731
    if run_dir is not None:
        from .view.replay import check_run_dir, replay

        check_run_dir(run_dir)
        rec = open_recording(target, run_dir.name, web_port=web_port, grpc_port=grpc_port, say=say)
        replay(run_dir, rec)
        close_recording(rec) if target.kind != "web" else rec.flush()
        if target.kind == "web":
            say("view: serving until Ctrl-C")
            _serve_until_signalled(lambda stop: stop.wait())
        return
    if zenoh is None and connect is None:
        raise DrapecellError(
            "view: give a RUN_DIR to replay, or --zenoh CONFIG / --connect ENDPOINT to join a cell "
            "(drapecell run prints its sim cell's endpoint)"
        )
    from .bus import Bus
    from .realtime import VIEWER_NICE, defer_this_thread
    import os

    from .messages import viewer_ready_key
    from .view.live import LiveView

    # before the session and the recording start their threads (they inherit it): a viewer on the
    # cell's machine must never take the CPU from the runtime, the monitor or a driver
    say("view: " + defer_this_thread(VIEWER_NICE, "viewer"))
    with Bus.open(_bus_settings(zenoh, connect)) as bus:
        rec = open_recording(target, f"{cell}-live", web_port=web_port, grpc_port=grpc_port, say=say)
        live = LiveView(bus, cell, rec, robot=robot, follow_record=follow_record)
        # drawing now: a run that started this viewer waits for it before it moves
        ready = bus.token(viewer_ready_key(cell, os.getpid()))  # noqa: F841 - held while the view runs
        say(f"view: following cell {cell!r} (Ctrl-C ends)")

        def serve(stop) -> None:  # closed here: a viewer whose runtime vanished leaves without closing its session
            stop.wait()
            live.close()
            close_recording(rec)
            say("view: " + ", ".join(f"{n} {kind}" for kind, n in live.counts.items()) + "; " + live.lag_summary())

        _serve_until_signalled(serve, bus, "viewer")


record_app = typer.Typer(no_args_is_help=True, help="Run records in standard formats.")
app.add_typer(record_app, name="record")


@record_app.command("export")
@user_errors
def record_export(
    run_dir: Annotated[Path, typer.Argument(help="a run record (runs/<id>)")],
    to: Annotated[str, typer.Option("--to", help="rrd (rerun) or mcap (Foxglove, ROS 2 tools)")],
    out_file: Annotated[Optional[Path], typer.Option("--out", help="output file (default: RUN_DIR/run.<fmt>)")] = None,
) -> None:
    """Export a run record as rerun's .rrd or as MCAP with ROS 2 message schemas."""
    from .record_export import export_mcap, export_rrd
    from .view.replay import check_run_dir

    if to not in ("rrd", "mcap"):
        raise DrapecellError(f"--to {to!r}: expected rrd or mcap")
    check_run_dir(run_dir)
    target = out_file or run_dir / f"run.{to}"
    if not target.parent.is_dir():
        raise DrapecellError(f"--out {target}: directory {target.parent} does not exist")
    if to == "rrd":
        export_rrd(run_dir, target)
    else:
        counts = export_mcap(run_dir, target)
        for topic, n in counts.items():
            out.print(f"{topic}: {n} messages", markup=False)
    out.print(f"exported {target}", markup=False)


# learning (dataset build / train / evaluate) lives in core/learning/cli.py; its heavy imports are
# inside the commands, so registering them here costs nothing at start-up
from .learning.cli import dataset_app, evaluate_command, train_command  # noqa: E402

app.add_typer(dataset_app, name="dataset")
app.command("train")(user_errors(train_command))
app.command("evaluate")(user_errors(evaluate_command))
from .learning.tool_cli import tools_app  # noqa: E402  (tool choice from the learned predictor)

app.add_typer(tools_app, name="tools")


def main() -> None:
    from .processes import die_with_parent

    die_with_parent()  # a process the runtime started ends with it, however it ends
    app()


if __name__ == "__main__":
    main()
