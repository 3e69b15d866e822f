"""The runtime: connect the cell, plan every step, execute them, and leave a run record.

With no zenoh config it starts the simulated cell itself (driver processes and the safety
heartbeat on an embedded loopback session) and shuts it down afterwards. Planning is complete
before anything moves. Motion starts only with the safety monitor alive and its heartbeat
fresh. On Ctrl-C, a dead driver or any error the arm is stopped and the record closed.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .bus import Bus, BusSettings
from .cell import Cell
from .driver_api import option_pairs
from .errors import DrapecellError, DriverError, Interrupted, PlanningError
from .limits import COBOT_STATE_RATE_HZ, DRIVER_START_TIMEOUT_S
from .messages import CLOCK_SKEW_REPORT_S, alive_key, run_progress_key
from . import progress
from .plugins import PluginHost, load_plugins
from .processes import Processes
from .recipe import Recipe, load_recipe
from .record import RunRecord
from .robot import load_robot
from .tools import tool_record
from .skill import TERMINAL, Control, Plan, Status, StepResult, StepStatus


def clock_skew_listener(record: RunRecord, kind: str, name: str):
    """A state listener that writes ``clock_skew`` to the run record when a driver's clock is found
    more than ``CLOCK_SKEW_REPORT_S`` from the safety monitor's (its states' ``clock_offset_s``),
    and ``clock_skew_gone`` once it is back within: command times mean little across such hosts."""
    skewed = [False]

    def listen(state) -> None:
        offset = state.clock_offset_s
        if offset is None:
            return
        now_skewed = abs(offset) > CLOCK_SKEW_REPORT_S
        if now_skewed != skewed[0]:
            skewed[0] = now_skewed
            event = "clock_skew" if now_skewed else "clock_skew_gone"
            record.event(event, kind=kind, device=name, offset_s=round(offset, 4), limit_s=CLOCK_SKEW_REPORT_S)

    return listen


@dataclass
class StepReport:
    index: int
    skill: str
    status: Status
    reason: str = ""
    planned_s: float = 0.0
    executed_s: float = 0.0
    summary: str = ""


@dataclass
class RunOutcome:
    run_id: str
    run_dir: Path
    status: str  # succeeded | failed | aborted
    reason: str
    steps: list[StepReport] = field(default_factory=list)


def plugin_host_for(path: Path) -> PluginHost:
    """Plugins as the recipe's ``plugins`` section asks (read leniently: the full validation needs
    the skills these plugins offer, so it comes after)."""
    from ruamel.yaml import YAML

    try:
        raw = YAML(typ="safe").load(Path(path).read_text(encoding="utf-8"))
    except Exception:  # the full load reports syntax errors with their place
        raw = None
    section = raw.get("plugins") if isinstance(raw, dict) else None
    if isinstance(section, dict) and isinstance(section.get("autoload", True), bool):
        allow = section.get("allow") if isinstance(section.get("allow"), list) else None
        if section.get("autoload", True) is False:
            return load_plugins(autoload=False, allow=[str(a) for a in allow or []])
    return load_plugins()


class Runtime:
    """One run of one recipe. ``control`` lets another thread (a signal handler) pause or abort."""

    def __init__(
        self,
        recipe_path: Path,
        *,
        zenoh_config: Path | None = None,
        runs_dir: Path = Path("runs"),
        control: Control | None = None,
        say=print,
        connect_timeout_s: float = DRIVER_START_TIMEOUT_S,
        monitor_zenoh: Path | None = None,
        view: list[str] | None = None,
        camera_record_hz: float = 1.0,
        plan_dir: Path | None = None,
        use_plan_cache: bool = True,
    ) -> None:
        self.view = view  # `drapecell view` options (where the picture goes) to start a viewer beside the run; None: none
        self.camera_record_hz = camera_record_hz  # camera frames kept in the record per second (0: none)
        self.plan_dir = None if plan_dir is None else Path(plan_dir)  # execute this plan file instead of planning
        self.use_plan_cache = use_plan_cache
        self.on_progress = lambda phase, data: None  # (phase, data): planning / executing / judging, for progress bars
        self.connect_timeout_s = connect_timeout_s
        self.monitor_zenoh = monitor_zenoh
        self.recipe_path = Path(recipe_path)
        self.zenoh_config = zenoh_config
        self.runs_dir = Path(runs_dir)
        self.control = control or Control()
        self.say = say

    def run(self) -> RunOutcome:
        host = plugin_host_for(self.recipe_path)
        recipe = load_recipe(self.recipe_path, host=host)
        self._plan_inputs = self._check_plan_file(recipe, host)  # a --plan made from other inputs: exit 2, nothing started
        self._stored: _Background | None = None  # the scene and a stored plan, loading while devices start
        self._viewer: Any = None  # the live viewer's child process, with --view
        self._saving: _Background | None = None  # the planned arrays, written while the arm moves
        cell_id = recipe.model.cell.id
        remote_bus, remote_link = self._open_remote() if self.zenoh_config is not None else (None, [])
        record = RunRecord(self.runs_dir, recipe.model.name)
        self.say(f"run {record.id}: recording to {record.dir}")
        record.write_text("recipe.yaml", recipe.text)
        record.write_text("recipe.sha256", f"{recipe.sha256}  {recipe.path.name}\n")
        record.write_json("plugins.json", [r.as_dict() for r in host.records])
        record.event(
            "run_created",
            run_id=record.id,
            recipe=str(recipe.path),
            sha256=recipe.sha256,
            cell=cell_id,
            zenoh=str(self.zenoh_config) if self.zenoh_config else "embedded loopback",
        )
        for failure in host.failures():
            record.event("plugin_failed", plugin=failure.name, error=failure.error)
        outcome = RunOutcome(record.id, record.dir, "failed", "")
        processes = Processes(record.dir / "processes", self._alive_key(cell_id, record))
        # a viewer that fails does not fail the run; like every child, it ends with the runtime
        viewers = Processes(record.dir / "processes", self._alive_key(cell_id, record))
        bus = cell = None
        try:
            if self.zenoh_config is None:
                bus = Bus.open(BusSettings.loopback())
                endpoint = bus.listen_endpoints()[0]
                self.say(f"sim cell {cell_id!r} on zenoh {endpoint} (watch it: drapecell view --connect {endpoint} --cell {cell_id})")
                record.event("sim_cell_endpoint", endpoint=endpoint)
                view_link = ["--connect", endpoint]
            else:
                bus = remote_bus
            # declared before the monitor starts, withdrawn last (with the session): while it
            # lives the monitor knows the run is supervised
            runtime_token = bus.token(self._alive_key(cell_id, record))  # noqa: F841 - held for the run
            if self.zenoh_config is None:
                self._start_sim_cell(recipe, host, bus, processes, record)
            else:
                self._start_safety(recipe, host, processes, remote_link, record)
                view_link = remote_link
            if self.view is not None:
                child = viewers.start(
                    "viewer",
                    [
                        "view",
                        "--cell",
                        cell_id,
                        "--robot",
                        recipe.model.cell.robot,
                        "--follow-record",
                        str(record.dir),
                        *view_link,
                        *self.view,
                    ],
                )
                record.event("viewer_started", pid=child.process.pid, options=self.view)
                self._viewer = child
            cell = Cell(bus, cell_id)
            # the plan's scene and a stored plan load while the devices start (seconds of a
            # whole mould's start); which plan runs is still decided once the arms are known
            self._stored = _Background(lambda: self._load_stored_plan(recipe, host))
            self._connect(recipe, cell, processes, record)
            self._wait_for_viewer(bus, cell_id, record)
            for message in host.notify("drapecell_run_started", run_id=record.id, recipe=recipe, run_dir=str(record.dir)):
                record.event("plugin_error", message=message)
            outcome.steps, outcome.status, outcome.reason = self._plan_and_execute(recipe, host, cell, processes, record)
        except DrapecellError as exc:
            outcome.steps = getattr(self, "_reports", [])
            outcome.status = "aborted" if self.control.abort_reason else "failed"
            outcome.reason = str(exc)
            record.event("run_error", error=str(exc), error_type=type(exc).__name__)
        finally:
            if cell is not None:
                unacknowledged = cell.stop_all(outcome.reason or "run finished") if outcome.status != "succeeded" else []
                for line in unacknowledged:
                    record.event("stop_not_acknowledged", detail=line)
            processes.stop_all()
            viewers.stop_all()
            for pending in (self._stored, self._saving):
                if pending is not None:
                    pending.wait()
            if cell is not None:
                cell.close()
            if bus is not None:
                bus.close()
            self._write_results(recipe, record, outcome)
            for message in host.notify("drapecell_run_finished", run_id=record.id, status=outcome.status, run_dir=str(record.dir)):
                record.event("plugin_error", message=message)
            record.event("run_finished", status=outcome.status, reason=outcome.reason)
            record.close()
        return outcome

    # --- cell ------------------------------------------------------------------------------
    def _open_remote(self) -> tuple[Bus, list[str]]:
        """A real cell: the drivers run elsewhere; the safety monitor runs here, beside the runtime,
        dialling the runtime's own session. Checked before a run record exists (a config error is
        the user's, exit 2)."""
        bus = Bus.open(BusSettings(config_file=self.zenoh_config))
        if self.monitor_zenoh is not None:  # the monitor signs in with its own identity
            return bus, ["--zenoh", str(self.monitor_zenoh)]
        endpoints = bus.listen_endpoints()
        if not endpoints:
            bus.close()
            raise DrapecellError(
                f"{self.zenoh_config}: the runtime's session must listen on a fixed endpoint "
                "(listen/endpoints, not port 0) so the safety monitor beside it can connect, "
                "or give the monitor its own config with --monitor-zenoh"
            )
        return bus, ["--zenoh", str(self.zenoh_config)] + [a for e in endpoints for a in ("--connect", e)]

    def _start_safety(self, recipe: Recipe, host: PluginHost, processes: Processes, link: list[str], record: RunRecord) -> None:
        """The safety monitor: started here, by the runtime itself, for every run — not a plugin."""
        import json

        safety = recipe.model.safety
        cell = recipe.model.cell
        T_flange_tcp, contact, tcp_points = np.eye(4), False, []
        if cell.tool is not None:
            tools = host.offered("tool")
            if cell.tool not in tools:
                raise DrapecellError(f"cell.tool {cell.tool!r} is not an installed tool; tools: {', '.join(tools) or 'none'}")
            spec = tools[cell.tool]
            faces = getattr(spec, "faces", None) or (spec,)  # a combined tool: every face's TCP
            T_flange_tcp = np.asarray(getattr(faces[0], "tcp_from_flange", np.eye(4)))
            tcp_points = [np.asarray(getattr(f, "tcp_from_flange", np.eye(4)))[:3, 3].tolist() for f in faces]
            contact = bool(getattr(spec, "contact", False))
            record.write_json("tool.json", tool_record(spec))
        sources = list(safety.person_sources)
        cameras = [d.name for d in cell.drivers if d.kind == "camera" and d.backend == "sim"]
        person_by_camera = safety.scripted_person is not None and bool(cameras) and self.zenoh_config is None
        if safety.scripted_person is not None and not person_by_camera and "scripted" not in sources:
            sources.append("scripted")
        if person_by_camera and not sources:
            sources = [f"camera:{name}" for name in cameras]
        config = {
            "cell": cell.id,
            "robot": cell.robot,
            "T_flange_tcp": T_flange_tcp.ravel().tolist(),
            "contact_tool": contact,
            "contact_tcp_speed_m_s": safety.contact_tcp_speed_m_s,
            "tcp_points_flange": tcp_points,
            "ssm": safety.ssm_overrides(),
            "person_sources": sources,
            "runtime_alive": self._alive_key(cell.id, record),
        }
        path = record.write_json("safety_monitor.json", config)
        child = processes.start_module("safety-monitor", "drapecell.core.safety.monitor", ["--config", str(path), *link])
        record.event("safety_started", pid=child.process.pid, person_sources=sources, contact_tool=contact)
        for source in sources:
            if source.startswith("camera:"):  # detection is heavy: its own process, reporting Humans
                camera = source.split(":", 1)[1]
                child = processes.start(
                    f"person-detector-{camera}",
                    ["person-detector", "--camera", camera, "--cell", cell.id, "--robot", cell.robot, *link[:4]],
                )
                record.event("person_detector_started", camera=camera, pid=child.process.pid)
        if safety.scripted_person is not None and not person_by_camera:
            person = safety.scripted_person
            args = [
                "scripted-person",
                "--cell",
                cell.id,
                "--path-json",
                json.dumps(person.path),
                "--speed",
                str(person.speed_m_s),
                "--start-after",
                str(person.start_after_s),
                "--dwell",
                str(person.dwell_s),
                "--leave" if person.leave else "--no-leave",
                *link,
            ]
            child = processes.start("scripted-person", args)
            record.event("scripted_person_started", pid=child.process.pid, path=person.path)

    @staticmethod
    def _alive_key(cell_id: str, record: RunRecord) -> str:
        """This run's liveliness token: the safety monitor stops the cell when it vanishes."""
        return alive_key(cell_id, "runtime", record.id)

    def _start_sim_cell(self, recipe: Recipe, host: PluginHost, bus: Bus, processes: Processes, record: RunRecord) -> None:
        link = ["--connect", bus.listen_endpoints()[0]]
        self._start_safety(recipe, host, processes, link, record)
        cell = recipe.model.cell
        for driver in cell.drivers:
            args = [
                "driver",
                driver.kind,
                "--backend",
                driver.backend,
                "--name",
                driver.name,
                "--cell",
                cell.id,
                *link,
                "--safety-timeout",
                str(recipe.model.safety.heartbeat_timeout_s),
            ]
            options = dict(driver.options)
            if driver.kind == "cobot":
                args += ["--robot", cell.robot, "--sim-speed", str(cell.sim_speed)]
                if cell.initial_joints_deg is not None:
                    args += ["--initial-joints-deg", ",".join(str(v) for v in cell.initial_joints_deg)]
            if driver.kind == "camera" and driver.backend == "sim" and "scene" not in options:
                options["scene"] = str(self._camera_scene(recipe, record, driver.name))
            child = processes.start(f"{driver.kind}-{driver.name}", [*args, *option_pairs(options)])
            record.event("driver_started", kind=driver.kind, name=driver.name, backend=driver.backend, pid=child.process.pid)

    def _camera_scene(self, recipe: Recipe, record: RunRecord, name: str) -> Path:
        """The sim camera's scene for this recipe: its mould where the recipe puts it, the arm, and
        the recipe's scripted person (walking from when the arm first moves), seen from the side."""
        from .safety.scripted_person import timeline

        model = recipe.model
        centre = list(model.mould.pose.position) if model.mould is not None else [-0.75, 0.0, 0.0]
        scene: dict[str, Any] = {
            "mould": str(recipe.resolve(model.mould.mesh)) if model.mould is not None else "tray",
            "mould_xyz": centre,
            "mould_rpy_deg": list(model.mould.pose.rpy_deg) if model.mould is not None else [0, 0, 0],
            "camera_eye": [centre[0] - 0.4, centre[1] + 1.8, centre[2] + 1.8],
            "camera_target": [centre[0] - 0.1, centre[1], centre[2] - 0.3],
            "resolution_scale": 0.5,
            "fps": 15.0,
            "robot": model.cell.robot,
            "robot_name": next(d.name for d in model.cell.drivers if d.kind == "cobot"),
        }
        person = model.safety.scripted_person
        if person is not None:
            scene["person"] = timeline(person.path, person.speed_m_s, person.start_after_s, person.dwell_s, person.leave)
            scene["person_clock_from_motion"] = True
        return record.write_json(f"camera_{name}_scene.json", scene)

    def _connect(self, recipe: Recipe, cell: Cell, processes: Processes, record: RunRecord) -> None:
        keys = [alive_key(cell.id, d.kind, d.name) for d in recipe.model.cell.drivers]
        keys.append(alive_key(cell.id, "safety", "monitor"))
        cell.safety_listeners.append(record.safety_listener())
        self._record_streams(recipe, cell, record)
        # the devices' state streams are recorded from now, not from when every device is alive:
        # a driver that is up streams while the others start, and a viewer beside the run draws it
        for driver in recipe.model.cell.drivers:
            if driver.kind == "grid":
                grid = cell.grid(driver.name)  # known to the cell, so a stop reaches it too
                grid.add_state_listener(record.grid_listener(driver.name))
                grid.add_state_listener(clock_skew_listener(record, driver.kind, driver.name))
            if driver.kind == "cobot":
                arm = cell.cobot(driver.name)
                arm.add_state_listener(record.state_listener(driver.name))
                arm.add_state_listener(clock_skew_listener(record, driver.kind, driver.name))
        self.say(f"waiting for {len(keys)} devices on cell {cell.id!r} …")
        cell.wait_alive(keys, self.connect_timeout_s, processes.first_dead)
        cell.wait_safety(timeout_s=5.0)
        for driver in recipe.model.cell.drivers:
            if driver.kind == "cobot":
                arm = cell.cobot(driver.name)
                state = arm.wait_state()
                if state.mode in ("protective_stop", "fault"):
                    # A stop latched before this run moved anything (e.g. a heartbeat gap while the
                    # cell started) is cleared once, explicitly, and recorded; during the run a
                    # latch ends the run instead.
                    record.event("reset_before_motion", device=driver.name, mode=state.mode, reason=state.reason)
                    arm.reset()
        record.event("cell_ready", devices=keys)

    def _record_streams(self, recipe: Recipe, cell: Cell, record: RunRecord) -> None:
        """People (``perception/humans``) and camera frames (at ``camera_record_hz``) into the record;
        a malformed message is left out, never fatal (the monitor judges its own inputs)."""
        from .errors import MessageError
        from .messages import Humans, decode, decode_rgbd, device_key, humans_key

        people = record.humans_listener()

        def on_humans(_key: str, payload: bytes) -> None:
            try:
                people(decode(Humans, payload))
            except MessageError:
                pass

        cell.bus.subscribe(humans_key(cell.id), on_humans)  # closed with the session
        if self.camera_record_hz <= 0:
            return
        for driver in recipe.model.cell.drivers:
            if driver.kind != "camera":
                continue
            frames = record.camera_listener(driver.name, 1.0 / self.camera_record_hz)

            def on_frame(_key: str, payload: bytes, frames=frames) -> None:
                try:
                    frames(*decode_rgbd(payload))
                except MessageError:
                    pass

            cell.bus.subscribe(device_key(cell.id, "camera", driver.name, "rgbd"), on_frame)

    # --- steps -----------------------------------------------------------------------------
    def _plan_and_execute(
        self, recipe: Recipe, host: PluginHost, cell: Cell, processes: Processes, record: RunRecord
    ) -> tuple[list[StepReport], str, str]:
        steps = recipe.model.steps
        statuses = [StepStatus() for _ in steps]
        reports = [StepReport(i, s.skill, Status.PENDING) for i, s in enumerate(steps)]
        self._reports = reports
        arms = {d.name for d in recipe.model.cell.drivers if d.kind == "cobot"}
        q_starts = {name: np.asarray(cell.cobot(name).wait_state().q) for name in arms}
        joint_names = {name: tuple(cell.cobot(name).wait_state().joint_names) for name in arms}
        self._progress_event = _progress_reporter(cell, record)

        def planning(i: int, skill: str) -> None:
            if i > 0:
                statuses[i - 1].to(Status.READY)
            statuses[i].to(Status.PLANNING)
            record.event("step_planning", index=i, skill=skill)

        self.control.planning = True  # before anyone is told planning began: a stop from then on ends it
        try:
            self.say(f"planning {len(steps)} step(s) …")
            record.event("planning_priority", detail="planning runs in a child process at lowered priority")
            if self.control.abort_reason:
                raise Interrupted(f"planning {self.control.abort_reason}")
            plans = self._obtain_plans(recipe, host, q_starts, joint_names, record, planning)
        except (PlanningError, Interrupted) as exc:
            interrupted = isinstance(exc, Interrupted)
            for i, status in enumerate(statuses):
                status.to(Status.FAILED if status.value is Status.PLANNING and not interrupted else Status.ABORTED)
                reports[i].status = status.value
                reports[i].reason = str(exc) if status.value is Status.FAILED or interrupted else "not run: planning failed"
            raise
        finally:
            self.control.planning = False
        statuses[-1].to(Status.READY)
        # the planned trajectories go into the record while the arm moves (a whole mould's plan
        # is a hundred MB: seconds to write); the results wait for them
        self._saving = _Background(
            lambda: [record.save_arrays(f"planned_step{i}.npz", **_trajectory_arrays(p)) for i, p in enumerate(plans)]
        )
        for i, plan in enumerate(plans):
            reports[i].planned_s, reports[i].summary = plan.duration, plan.summary
            record.event(
                "step_ready", index=i, skill=plan.skill, duration_s=plan.duration, summary=plan.summary, metrics=plan.metrics_record()
            )
        self._plans = plans
        watch = self._watch_progress(arms, cell, record)

        for i, plan in enumerate(plans):
            reason = self.control.abort_reason or cell.lost() or processes.first_dead()
            if not reason:
                try:
                    cell.wait_safety(timeout_s=2.0)
                except DriverError as exc:
                    reason = str(exc)
            if reason:
                for j in range(i, len(plans)):
                    statuses[j].to(Status.ABORTED)
                    reports[j].status = Status.ABORTED
                    reports[j].reason = reason
                return reports, "aborted" if self.control.abort_reason else "failed", reason
            self._reset_idle_latches(recipe, cell, record)
            status = statuses[i]
            status.to(Status.RUNNING)
            record.event("step_started", index=i, skill=plan.skill)
            self.say(f"step {i} ({plan.skill}): running{' — ' + plan.summary if plan.summary else ''}")
            host.notify("drapecell_step_started", run_id=record.id, index=i, skill=plan.skill)

            def follow(new: Status, reason: str = "", status=status, i=i, skill=plan.skill) -> None:
                if new is Status.RUNNING and status.value is Status.RUNNING:
                    self.say(f"step {i} ({skill}): moving")
                    return
                if new is not status.value:
                    status.to(new)
                    record.event("step_" + new.value, index=i, **({"reason": reason} if reason else {}))
                    self.say(f"step {i} ({skill}): {new.value}{' — ' + reason if reason else ''}")

            self.control.status_listener = follow
            skill = host.skills()[plan.skill]
            watch.update(step=i, ids={t.id: k for k, t in enumerate(plan.trajectories)}, seen=set())
            try:
                with progress.phases(watch.phase):
                    result: StepResult = skill.execute(plan, cell, self.control)
            except DriverError as exc:
                result = StepResult(Status.FAILED, str(exc))
            except Exception as exc:  # a plugin's own bug: name the plugin; the cell is stopped as for any failure
                owner = host.owner("skill", plan.skill) or "?"
                result = StepResult(Status.FAILED, f"plugin {owner!r} raised {type(exc).__name__} while executing: {exc}")
            status.to(result.status)
            reports[i].status, reports[i].reason, reports[i].executed_s = result.status, result.reason, result.duration_s
            record.save_coverage(i, getattr(result, "coverages", None))  # before the event: a viewer reads it then
            record.event(
                "step_finished",
                index=i,
                skill=plan.skill,
                status=result.status.value,
                reason=result.reason,
                duration_s=result.duration_s,
                metrics=result.metrics,
            )
            for message in host.notify("drapecell_step_finished", run_id=record.id, index=i, skill=plan.skill, result=result):
                record.event("plugin_error", message=message)
            if result.status is not Status.SUCCEEDED:
                for j in range(i + 1, len(plans)):
                    statuses[j].to(Status.ABORTED)
                    reports[j].status, reports[j].reason = Status.ABORTED, f"step {i} {result.status.value}"
                return reports, "aborted" if result.status is Status.ABORTED else "failed", f"step {i} ({plan.skill}): {result.reason}"
        assert all(s.value in TERMINAL for s in statuses)
        return reports, "succeeded", ""

    def _watch_progress(self, arms, cell: Cell, record: RunRecord) -> "_Watch":
        """Execution progress (trajectories the arm has begun, from its state stream) and judging
        progress (from the skill's judgement), as events and to ``on_progress``; returns the
        mutable state the step loop points at the running step."""
        import time

        watch = _Watch(step=0, ids={}, seen=set(), t=0.0)
        judged_at = [0.0]  # the last judging event's time: judging goes on beside the executing reports

        def report(phase: str, data: dict) -> None:
            data = {"step": watch["step"], **data}
            now = time.monotonic()
            if phase != "judging" or data["done"] >= data["total"] or now - judged_at[0] >= 1.0:
                if phase == "judging":
                    judged_at[0] = now
                watch["t"] = now
                self._progress_event(phase, data)
            self.on_progress(phase, data)

        def on_state(state) -> None:
            k = watch["ids"].get(state.trajectory_id)
            if k is not None and k not in watch["seen"]:
                watch["seen"].add(k)
                report("executing", {"done": len(watch["seen"]), "total": len(watch["ids"]), "detail": "trajectories begun"})

        for name in arms:
            cell.cobot(name).add_state_listener(on_state)
        watch["phase"] = report
        return watch

    # --- plans: a plan file, the plan cache, or planned in a child process ------------------
    def _check_plan_file(self, recipe: Recipe, host: PluginHost) -> tuple[dict[str, str], str]:
        """The recipe's plan hashes and key; with ``--plan``, its manifest checked against them first."""
        from .plan_file import check_inputs, read_manifest
        from .plan_hash import plan_inputs, plan_key

        inputs = plan_inputs(recipe, host)
        if self.plan_dir is not None:
            check_inputs(self.plan_dir, read_manifest(self.plan_dir), inputs)
        return inputs, plan_key(inputs)

    def _wait_for_viewer(self, bus, cell_id: str, record: RunRecord) -> None:
        """With ``--view``: wait (at most VIEWER_READY_TIMEOUT_S) until the viewer is drawing the
        cell, so that the picture has the run from its first motion (a viewer loading meshes on a
        loaded machine took longer than a cached plan's start). A viewer that does not come is
        recorded and the run goes on: watching is never a reason not to run."""
        import time

        from .limits import VIEWER_READY_TIMEOUT_S
        from .messages import viewer_ready_key

        if self._viewer is None:
            return
        ready = threading.Event()
        handle = bus.watch_alive(viewer_ready_key(cell_id, self._viewer.process.pid), lambda _key, alive: ready.set() if alive else None)
        started = time.monotonic()
        try:
            while not ready.wait(0.1):
                if self._viewer.process.poll() is not None or time.monotonic() - started > VIEWER_READY_TIMEOUT_S:
                    break
        finally:
            handle.close()
        waited = round(time.monotonic() - started, 2)
        if ready.is_set():
            record.event("viewer_ready", waited_s=waited)
        else:
            why = "it exited" if self._viewer.process.poll() is not None else f"not drawing after {VIEWER_READY_TIMEOUT_S:.0f} s"
            record.event("viewer_not_ready", waited_s=waited, detail=why)
            self.say(f"view: the viewer is not drawing ({why}); the run goes on without waiting for it")

    def _load_stored_plan(self, recipe: Recipe, host: PluginHost):
        """(scene, stored): the plan's scene and the plan a run may execute without planning —
        ``--plan``'s (manifest, plans), else the cache's (path, plans, manifest) for the recipe's
        key from any start (the start is checked once the arms are known), else None."""
        from .dry_run import cached_plans
        from .plan_file import load_plan
        from .planning import PlanScene

        inputs, key = self._plan_inputs
        scene = PlanScene.of(recipe, host)
        if self.plan_dir is not None:
            return scene, load_plan(self.plan_dir, scene, inputs)
        return scene, cached_plans(key, scene, inputs, None) if self.use_plan_cache else None

    def _obtain_plans(
        self, recipe: Recipe, host: PluginHost, q_starts: dict[str, np.ndarray], joint_names: dict[str, tuple], record: RunRecord, planning
    ) -> list[Plan]:
        """Every step's plan: from ``--plan`` (its arms must stand at its start), from the plan
        cache (an unchanged recipe from the same start), else planned in a child process — the
        runtime's process, with its zenoh session, never plans. Every plan, however it came, is
        checked against the connected arm before anything moves (core/plan_checks.py
        ``recheck_for_arm``: its joint names, every trajectory's joint checks against the robot
        model's limits, and the plan file's verdict of the TCP checks, made when it was written)."""
        from . import plan_cache
        from .plan_checks import recheck_for_arm
        from .plan_file import load_plan, plan_file_of, start_mismatch, step_verdicts
        from .plan_process import plan_in_child

        inputs, key = self._plan_inputs
        assert self._stored is not None, "the stored plan is loaded from run()"
        scene, stored = self._stored.result()
        steps = recipe.model.steps
        if self.plan_dir is not None:
            manifest, plans = stored
            problem = start_mismatch(manifest, q_starts, PLAN_START_TOLERANCE_RAD)
            if problem:
                raise PlanningError(f"--plan {self.plan_dir}: {problem}; move the arm there or plan again")
            source = f"plan file {plan_file_of(self.plan_dir)}"
            verdicts = step_verdicts(manifest)
        else:
            hit = stored if stored is not None and not start_mismatch(stored[2], q_starts, PLAN_START_TOLERANCE_RAD) else None
            if hit is not None:
                source, plans, verdicts = f"plan cache {hit[0]}", hit[1], step_verdicts(hit[2])
            else:
                seen = {"step": -1, "done": -1, "t": 0.0}

                def on_progress(data: dict) -> None:
                    import time

                    while seen["step"] < min(int(data.get("step", 0)), len(steps) - 1):
                        seen["step"] += 1
                        planning(seen["step"], steps[seen["step"]].skill)
                    now = time.monotonic()
                    if data.get("features_done") != seen["done"] or now - seen["t"] >= PROGRESS_EVENT_PERIOD_S:
                        seen["done"], seen["t"] = data.get("features_done"), now
                        self._progress_event("planning", data)
                    self.on_progress("planning", data)

                path, cleanup = plan_in_child(recipe.path, q_starts, on_progress, log_path=record.dir / "processes" / "planner.log")
                try:
                    manifest, plans = load_plan(path, scene, inputs)
                    verdicts = step_verdicts(manifest)
                    if self.use_plan_cache:
                        plan_cache.store(key, path)
                finally:
                    cleanup()
                source = "planned in a child process"
                for i in range(seen["step"] + 1, len(steps)):
                    planning(i, steps[i].skill)
        if not source.startswith("planned"):
            for i in range(len(steps)):
                planning(i, steps[i].skill)
        problem = recheck_for_arm(plans, scene.robot, scene.tools, joint_names, verdicts)
        if problem:
            raise PlanningError(f"{source}: {problem}")
        record.event("plan_source", source=source, key=key)
        self.say(f"plan: {source}")
        return plans

    def _reset_idle_latches(self, recipe: Recipe, cell: Cell, record: RunRecord) -> None:
        """A device that latched while standing idle between steps (a heartbeat gap while the next
        step was planned, say) is reset once, explicitly and on the record, before the step moves
        it — only while the monitor is alive and says go, so the driver's own rule (the cause must
        be gone) still decides."""
        for driver in recipe.model.cell.drivers:
            if driver.kind not in ("cobot", "grid"):
                continue
            device = cell.cobot(driver.name) if driver.kind == "cobot" else cell.grid(driver.name)
            state = device.wait_state()
            if state.mode == "protective_stop" and state.trajectory_id is None and not cell.safety_problem():
                record.event("reset_idle_latch", device=driver.name, reason=state.reason)
                try:
                    device.reset()
                except DriverError as exc:
                    record.event("reset_refused", device=driver.name, reason=str(exc))

    # --- results ---------------------------------------------------------------------------
    def _write_results(self, recipe: Recipe, record: RunRecord, outcome: RunOutcome) -> None:
        from .plots import plot_joint_motion

        joint_names = load_robot(recipe.model.cell.robot).joint_names
        safety = record.safety()
        if safety is not None:
            record.save_arrays("safety.npz", **safety)
        humans = record.humans()
        if humans is not None:
            record.save_arrays("humans.npz", **humans)
        for driver in recipe.model.cell.drivers:
            frames = record.camera_frames(driver.name) if driver.kind == "camera" else None
            if frames is not None:
                record.save_arrays(f"camera_{driver.name}.npz", **frames)
            strokes = record.grid(driver.name) if driver.kind == "grid" else None
            if strokes is not None:
                record.save_arrays(f"grid_{driver.name}.npz", **strokes)
        plans = getattr(self, "_plans", [])
        for driver in recipe.model.cell.drivers:
            if driver.kind != "cobot":
                continue
            executed = record.executed(driver.name)
            if executed is not None:
                record.save_arrays(f"executed_{driver.name}.npz", **executed)
            planned = [t for p in plans if p.device == driver.name for t in p.trajectories]
            if executed is not None or planned:
                plot_joint_motion(
                    record.dir / f"joints_{driver.name}.png",
                    joint_names,
                    planned,
                    executed,
                    f"{recipe.model.name}: arm {driver.name!r} ({outcome.status})",
                    (recipe.model.cell.sim_speed if self.zenoh_config is None else 1) / COBOT_STATE_RATE_HZ,
                )
        record.write_json(
            "summary.json",
            {
                "run_id": outcome.run_id,
                "status": outcome.status,
                "reason": outcome.reason,
                "recipe": str(recipe.path),
                "recipe_sha256": recipe.sha256,
                "steps": [{**r.__dict__, "status": r.status.value} for r in outcome.steps],
            },
        )


PLAN_START_TOLERANCE_RAD = 1e-4  # a plan file or cached plan runs only with every arm standing this close to its start
PROGRESS_EVENT_PERIOD_S = 2.0  # planning progress goes into events.jsonl at every feature and at least this often


def _progress_reporter(cell: Cell, record: RunRecord):
    """``report(phase, data)``: a progress report into the run record (``<phase>_progress`` in
    events.jsonl) and the same on the bus (``RunProgress`` on ``drapecell/<cell>/run/progress``),
    so a dashboard shows what the console's bars show. A report the bus cannot take is only
    recorded: progress never stops a run."""
    import itertools

    publisher = cell.bus.publisher(run_progress_key(cell.id))
    seq = itertools.count()
    lock = threading.Lock()  # executing reports come from the state stream's thread, judging from the step's

    def report(phase: str, data: dict) -> None:
        record.event(f"{phase}_progress", **data)
        try:
            with lock:
                publisher.put(progress.run_progress(record.id, phase, data, next(seq)))
        except Exception as exc:  # noqa: BLE001 - a closed session, a report that is not one: recorded, not raised
            record.event("progress_not_published", phase=phase, error=f"{type(exc).__name__}: {exc}")

    return report


class _Watch(dict):
    """The progress watch's state, with its reporter as ``phase``."""

    def phase(self, name: str, data: dict) -> None:
        self["phase"](name, data)


def _trajectory_arrays(plan: Plan) -> dict[str, Any]:
    """Per trajectory k: q{k}, dq{k}, ddq{k} (K × dof), dt{k} [s], joint_names{k}, id{k}; the plan's
    device and TCP reference paths (tool_path{m}: M × 3 [m] in base) for viewers and exports."""
    arrays: dict[str, Any] = {"device": np.array(plan.device), "skill": np.array(plan.skill)}
    for k, traj in enumerate(plan.trajectories):
        arrays[f"q{k}"], arrays[f"dq{k}"], arrays[f"ddq{k}"] = traj.q, traj.dq, traj.ddq
        arrays[f"dt{k}"] = np.array(traj.dt)
        arrays[f"joint_names{k}"] = np.array(traj.joint_names, dtype=str)
        arrays[f"id{k}"] = np.array(traj.id)
        if k < len(plan.tcps):
            arrays[f"tcp_from_flange{k}"] = np.asarray(plan.tcps[k], dtype=float)
    for m, path in enumerate(plan.tool_paths):
        path = np.asarray(path, dtype=float)
        arrays[f"tool_path{m}"] = path[:, :3, 3] if path.ndim == 3 else path[:, :3]
    return arrays


class _Background:
    """One call on its own thread; :meth:`result` waits for it and returns its value or raises
    its exception; :meth:`wait` only waits (a run that ends early still lets it finish)."""

    def __init__(self, call: Callable[[], Any]) -> None:
        self._value: Any = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, args=(call,), daemon=True)
        self._thread.start()

    def _run(self, call: Callable[[], Any]) -> None:
        try:
            self._value = call()
        except BaseException as exc:  # noqa: BLE001 - handed to whoever asks for the result
            self._error = exc

    def wait(self) -> None:
        self._thread.join()

    def result(self) -> Any:
        self._thread.join()
        if self._error is not None:
            raise self._error
        return self._value
