"""``auto_drape``: the whole mould from its geometry — features, a tool for each, strokes in order.

The rules selector gives every feature a tool kind (or the person). The arm carries one mounted
tool (``cell.tool``): with the combined tool every contact feature whose combined face passes the
selector's checks is done by switching faces, no tool change; with a single-purpose tool only the
features that tool was chosen for are done, and the rest are reported (another tool, or the
person). Areas are draped before edges, as a laminator fixes the ply's middle first and works it
out over the edges; within each group the features nearest the mould's centre come first. Every
feature is planned with its skill's own planner (squeegee, roller, stamp) from where the previous
one ended, so the whole sequence is planned before the arm moves and ``drapecell plan`` previews it.
A feature the robot was given but cannot plan is left for the person with the planner's reason.

With the suction grid mounted, the area the selector gives the grid is draped by the grid skill's
own planner (the recipe's ply, wave chosen from its fibre angle); a mould with nothing for the
mounted tool gets an empty plan that says who does what, so the run records the split — and its
step result says plainly that the robot draped nothing.

No tool kind is known here by name: each face kind's planner comes from the feature-planner
registry (``drapecell_register_feature_planners``), where the built-in squeegee, roller, stamp
and suction grid register as a third-party tool kind does.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from pydantic import Field

from drapecell.api import (
    map_units,
    percent,
    relink,
    shared,
    sharing,
    short_of_full,
    shortfall_text,
    HUMAN,
    AreaFeature,
    ContactPlan,
    Decision,
    Face,
    FeaturePlanner,
    Params,
    PlanContext,
    PlanningError,
    StepResult,
    Stroke,
    Workspace,
    coverage,
    execute_contact,
    face_of,
    feature_problems,
    hookimpl,
    is_multi_face,
    make_face,
    make_plan,
    mounted_problems,
    planned_touch,
    planner_for,
    progress,
    tool_faces,
)


class AutoDrapeParams(Params):
    selector: str = Field("rules", description="the tool selector plugin that assigns a tool to each feature")
    squeegee_force_n: float | None = Field(None, gt=0.0, description="squeegee pressing force [N] (default: its planner's, 25 N)")
    roller_force_n: float | None = Field(None, gt=0.0, description="roller pressing force [N] (default: its planner's, 25 N)")
    stamp_force_n: float | None = Field(None, gt=0.0, description="stamp pressing force [N] (default: its planner's, 40 N)")
    force_n: dict[str, float] = Field(default_factory=dict, description="pressing force [N] by tool kind, for any kind (a plugin's too)")
    features: list[str] | None = Field(None, description="only these feature ids (default: every feature)")

    def force_for(self, planner: FeaturePlanner) -> float:
        """The force [N] the recipe asks of this tool kind, else the planner's default."""
        named = {"squeegee": self.squeegee_force_n, "roller": self.roller_force_n, "stamp": self.stamp_force_n}
        return float(self.force_n.get(planner.tool_kind) or named.get(planner.tool_kind) or planner.default_force_n)


@dataclass
class Job:
    """One feature the mounted tool will drape: its decision, its face and its place in the order."""

    feature: Any
    decision: Decision
    face_kind: str
    face_name: str
    planner: FeaturePlanner | None = None


def feature_centre(feature) -> np.ndarray:
    if isinstance(feature, AreaFeature):
        return np.asarray(feature.centroid, dtype=float)
    return np.vstack(feature.polylines).mean(axis=0)


def drape_order(jobs: list[Job], centre: np.ndarray) -> list[Job]:
    """Areas before edges; within each, centre outwards (ties: larger first)."""

    def key(job: Job):
        f = job.feature
        size = f.area_m2 if isinstance(f, AreaFeature) else f.length_m
        d = float(np.linalg.norm((feature_centre(f) - centre)[:2]))
        return (0 if isinstance(f, AreaFeature) else 1, round(d, 3), -size, f.id)

    return sorted(jobs, key=key)


def assign(
    decisions: list[Decision], tool, features: dict, planners: dict[str, FeaturePlanner]
) -> tuple[list[Job], list[dict], list[dict]]:
    """(jobs for the mounted tool, features for another tool, features for the person), each with a reason."""
    jobs, other, person = [], [], []
    for d in decisions:
        if d.tool == HUMAN:
            person.append({"feature": d.feature_id, "reason": d.reason})
            continue
        planner = planners.get(d.tool_kind)
        if planner is None or planner.plan is None:
            other.append({"feature": d.feature_id, "tool": d.tool, "reason": f"needs the {d.tool} ({d.reason})"})
            continue
        feature = features[d.feature_id]
        if is_multi_face(tool):
            face = face_of(tool, d.tool_kind)
            if face is not None and d.alternative == face.name:
                job = Job(feature, d, d.tool_kind, face.name, planner)
            else:
                other.append(
                    {
                        "feature": d.feature_id,
                        "tool": d.tool,
                        "reason": f"needs the {d.tool}: the {tool.name} tool's {d.tool_kind} face does not suit it",
                    }
                )
                continue
        elif d.tool == tool.name:
            job = Job(feature, d, d.tool_kind, tool.name, planner)
        else:
            other.append(
                {"feature": d.feature_id, "tool": d.tool, "reason": f"needs the {d.tool} ({d.tool_kind}); the mounted tool is {tool.name}"}
            )
            continue
        if feature.kind not in planner.feature_kinds:
            person.append(
                {
                    "feature": d.feature_id,
                    "reason": f"the selector gave it the {job.face_name}, but the "
                    f"{d.tool_kind} planner drapes only {', '.join(planner.feature_kinds)} features, not {feature.kind}",
                }
            )
            continue
        jobs.append(job)
    return jobs, other, person


def plan_job(ws: Workspace, face: Face, job: Job, params: AutoDrapeParams, q: np.ndarray, skipped: list[str] | None = None) -> list[Stroke]:
    """The feature's strokes, planned by its tool kind's registered planner (``skipped``: parts left
    to the same tool's finisher face, see FeaturePlanner)."""
    planner = job.planner
    assert planner is not None and planner.plan is not None
    options = {} if skipped is None else {"skipped": skipped}
    return planner.plan(ws, face, job.feature, q, force_n=params.force_for(planner), skill=f"auto_drape ({job.face_kind})", **options)


def finisher_of(tool, job: Job, planners: dict[str, FeaturePlanner]) -> FeaturePlanner | None:
    """The planner whose face finishes what the job's planner cannot press of its area on the same
    tool (a combined tool's roller after its stamp on a tray's floor, where the tool's other faces
    stand out 0.14 m along the roll and hit the walls for all but the floor's middle), or None."""
    planner = job.planner
    if planner is None or planner.finisher is None or not is_multi_face(tool) or face_of(tool, planner.finisher) is None:
        return None
    if not isinstance(job.feature, AreaFeature) or job.feature.kind not in planner.finish_feature_kinds:
        return None
    finisher = planners.get(planner.finisher)
    return finisher if finisher is not None and finisher.finish_area is not None else None


def area_finish(
    ws: Workspace,
    face: Face,
    job: Job,
    finisher: FeaturePlanner,
    params: AutoDrapeParams,
    done: list[Stroke],
    q: np.ndarray,
    failed: list[str],
) -> list[Stroke]:
    """The finisher's passes over the samples of the job's area that ``done`` does not press (the
    passes no holding can run are named in ``failed``; the coverage reports what they leave)."""
    samples = ws.samples(job.feature)
    missed = samples.points[~coverage(samples, planned_touch(ws, done)).covered] if done else samples.points
    if not len(missed):
        return []
    assert finisher.finish_area is not None
    return finisher.finish_area(
        ws,
        face,
        job.feature,
        missed,
        q,
        force_n=params.force_for(finisher),
        skill=f"auto_drape ({finisher.tool_kind} finish)",
        failed=failed,
    )


def mounted_tool(ctx: PlanContext):
    name = ctx.recipe.model.cell.tool
    if name is None:
        raise PlanningError("auto_drape: no tool is mounted (set cell.tool to a contact tool or the combined tool)")
    tool = ctx.tools.get(name)
    if tool is None:
        raise PlanningError(f"auto_drape: cell.tool {name!r} is not offered by any tool plugin; known: {', '.join(sorted(ctx.tools))}")
    for face in tool_faces(tool):
        planner_for(ctx.feature_planners, face.kind, f"auto_drape: cell.tool {name!r}")
    return tool


def tool_problems(ctx, name: str | None) -> list:
    """``check``'s view of the mounted tool: every face kind has a registered planner."""
    tool = ctx.tools.get(name) if name else None
    if tool is None:
        return []
    missing = sorted({f.kind for f in tool_faces(tool) if f.kind not in ctx.feature_planners})
    if not missing:
        return []
    return [
        (
            ("/", "cell", "tool"),
            f"no feature planner for tool kind {missing[0]!r} of {name!r} "
            f"(registered: {', '.join(sorted(ctx.feature_planners)) or 'none'}); auto_drape cannot plan with it",
        )
    ]


def summary_lines(features: list[dict], other: list[dict], person: list[dict]) -> list[str]:
    """One line per feature: what did it, how much of it, how hard; then what was left and why."""
    lines = []
    for f in features:
        cov = f.get("coverage")
        cov_txt = "not executed" if cov is None else percent(cov)  # a shortfall never reads 100 %
        lines.append(
            f"{f['feature']:<8} {f['face']:<18} {f['strokes']:>3} strokes  coverage {cov_txt:>8}"
            + (f"  force peak {f['peak_force_n']:.1f} N mean {f['mean_force_n']:.1f} N" if "peak_force_n" in f else "")
        )
    for o in other:
        lines.append(f"{o['feature']:<8} another tool: {o['reason']}")
    for p in person:
        lines.append(f"{p['feature']:<8} person: {p['reason']}")
    return lines


@dataclass
class FeaturePlan:
    """One feature's part of the plan: its strokes and its line in the order, or why the person does it."""

    strokes: list[Stroke]
    entry: dict | None = None
    person: dict | None = None


class _Faces:
    """The mounted tool's working faces, made on first use (one robot model and IK solver per face)."""

    def __init__(self, ctx: PlanContext, tool) -> None:
        self.ctx, self.tool, self.faces = ctx, tool, {}

    def __call__(self, kind: str) -> Face:
        if kind not in self.faces:
            spec = face_of(self.tool, kind)
            planner = self.ctx.feature_planners[kind]
            self.faces[kind] = make_face(self.ctx, self.tool, spec, planner.planning_tcp(spec) if planner.planning_tcp else None)
        return self.faces[kind]


def _scene(ctx: PlanContext) -> tuple[Workspace, _Faces]:
    """The workspace and faces of the plan ``ctx`` belongs to: the planner's own in its process, a
    worker's (made once per step) elsewhere."""
    return shared(ctx, "auto_drape", lambda: (Workspace.of(ctx, "auto_drape"), _Faces(ctx, mounted_tool(ctx))))


def plan_feature(ctx: PlanContext, job: Job, params: AutoDrapeParams, q: np.ndarray) -> FeaturePlan:
    """One feature's strokes from joint state ``q`` (its finisher's passes included), or why the
    person does it. Depends only on its arguments, so it runs in any process (core/plan_parallel.py)."""
    ws, working_face = _scene(ctx)
    tool = working_face.tool
    finisher = finisher_of(tool, job, ctx.feature_planners)
    skipped: list[str] | None = [] if finisher is not None else None
    try:
        planned = plan_job(ws, working_face(job.face_kind), job, params, q, skipped)
    except PlanningError as exc:
        return FeaturePlan([], person={"feature": job.feature.id, "reason": f"the robot could not plan it with {job.face_name}: {exc}"})
    entry = {"feature": job.feature.id, "face": job.face_name, "strokes": len(planned), "reason": job.decision.reason}
    if skipped and finisher is not None:
        failed: list[str] = []
        finish = area_finish(
            ws, working_face(finisher.tool_kind), job, finisher, params, planned, planned[-1].trajectory.q[-1] if planned else q, failed
        )
        kind = finisher.tool_kind
        entry.update(
            face=f"{job.face_name} + {face_of(tool, kind).name}",
            strokes=len(planned) + len(finish),
            **{
                f"tiles_left_to_{kind}": len(skipped),
                f"{kind}_passes": len(finish),
                "first_tile_left": skipped[0],
                f"{kind}_passes_not_planned": len(failed),
            },
            **({"first_pass_not_planned": failed[0]} if failed else {}),
        )
        planned = planned + finish
    if not planned:
        return FeaturePlan(
            [],
            person={
                "feature": job.feature.id,
                "reason": f"the robot could not plan any of it with {job.face_name}: {skipped[0] if skipped else 'no strokes'}",
            },
        )
    return FeaturePlan(planned, entry=entry)


class AutoDrapeSkill:
    name: ClassVar[str] = "auto_drape"
    Params: ClassVar[type[AutoDrapeParams]] = AutoDrapeParams

    def __init__(self) -> None:
        self._ply_executors: dict[str, Any] = {}  # tool kind → how its whole-ply plans run (set when planned)

    def check(self, params: AutoDrapeParams, ctx) -> list:
        found = mounted_problems(ctx, None, self.name) + tool_problems(ctx, ctx.recipe.cell.tool)
        if params.selector not in ctx.selectors:
            found.append((("selector",), f"no tool selector {params.selector!r}; selectors: {', '.join(sorted(ctx.selectors)) or 'none'}"))
        unknown_kinds = sorted(set(params.force_n) - set(ctx.feature_planners))
        if unknown_kinds:
            found.append(
                (
                    ("force_n", unknown_kinds[0]),
                    f"no feature planner for tool kind {unknown_kinds[0]!r}; "
                    f"registered: {', '.join(sorted(ctx.feature_planners)) or 'none'}",
                )
            )
        if params.features is not None:
            found += feature_problems(ctx, params.features, ("features",), self.name)
        elif getattr(ctx.recipe, "mould", None) is None:
            found.append(((), "auto_drape needs the recipe's mould (no 'mould' section)"))
        return found

    def plan(self, ctx: PlanContext, params: AutoDrapeParams) -> ContactPlan:
        ws = Workspace.of(ctx, self.name)
        tool = mounted_tool(ctx)
        selector = ctx.selectors.get(params.selector)
        if selector is None:
            raise PlanningError(f"auto_drape: no tool selector {params.selector!r}; known: {', '.join(sorted(ctx.selectors))}")
        features = {f.id: f for f in ws.features.all()}
        if params.features is not None:
            unknown = [f for f in params.features if f not in features]
            if unknown:
                raise PlanningError(f"auto_drape: the mould has no feature {unknown[0]!r}; its features: {', '.join(features)}")
        selection = selector.select(ws.features, ctx.tools, ctx.material)
        decisions = [d for d in selection.decisions if params.features is None or d.feature_id in params.features]
        whole = ctx.feature_planners.get(getattr(tool, "kind", ""))
        if whole is not None and whole.plan_ply is not None:
            return self._plan_ply(ctx, tool, whole, decisions, selection)
        jobs, other, person = assign(decisions, tool, features, ctx.feature_planners)
        centre = 0.5 * (ctx.mould.mesh.vertices.min(axis=0) + ctx.mould.mesh.vertices.max(axis=0))
        jobs = drape_order(jobs, centre)
        progress.features_planned(len(jobs))  # features planned / total, for the progress bars
        faces = _Faces(ctx, tool)
        strokes: list[Stroke] = []
        order = []
        q0 = np.asarray(ctx.q_start, dtype=float)

        def started(i: int) -> None:
            progress.feature_started(jobs[i].feature.id)

        def arrived(i: int, unit: FeaturePlan, remote: bool) -> None:
            if remote:  # planned in another process: its strokes are counted here
                progress.feature_started(jobs[i].feature.id)
                for _ in unit.strokes:
                    progress.stroke_planned()

        # every feature planned from the step's start pose, apart (on every core, see
        # core/plan_parallel.py), then joined in order: each feature's first stroke re-linked by a
        # free move from where the one before it ended, or, where that swing cannot be made,
        # the feature planned again from there. The plan is the same on one worker or many.
        with sharing(ctx, "auto_drape", (ws, faces)):
            units = map_units(ctx, plan_feature, [(job, params, q0) for job in jobs], faces, on_start=started, on_result=arrived)
            q = q0
            for job, unit in zip(jobs, units):
                if unit.strokes and not np.array_equal(q, q0):
                    try:
                        unit.strokes[0] = relink(ws, unit.strokes[0], q)
                    except PlanningError:
                        unit = plan_feature(ctx, job, params, q)
                if unit.entry is None:
                    person.append(unit.person)
                    continue
                strokes += unit.strokes
                q = unit.strokes[-1].trajectory.q[-1]
                order.append(unit.entry)
        if not strokes and not (other or person):
            raise PlanningError("auto_drape: the mould has no features")
        targets = {o["feature"]: ws.samples(features[o["feature"]]) for o in order}
        switches = sum(1 for a, b in zip(strokes, strokes[1:]) if a.face.spec.name != b.face.spec.name)
        summary = (
            f"{len(order)} features with {tool.name} ({len(strokes)} strokes, {switches} face switches"
            f"{', no tool change' if is_multi_face(tool) else ''}); "
            f"{len(other)} for another tool, {len(person)} for the person"
        )
        if not strokes:
            summary = (
                f"nothing draped by the robot: no feature of this mould is for {tool.name}; "
                f"{len(other)} for another tool, {len(person)} for the person"
            )
        plan = make_plan(
            self.name,
            ws,
            strokes,
            targets,
            summary,
            {
                "order": order,
                "other_tool": other,
                "human": person,
                "face_switches": switches,
                "mounted_tool": tool.name,
                "selection_notes": selection.notes,
            },
        )
        # a feature given to the robot that the plan does not press whole is said to be, with what
        # is left and beside which features (and whose), not left for the run's verdict to find
        holders = {f: "not in this step" for f in features} | {o["feature"]: "for the robot" for o in order}
        holders |= {p["feature"]: "for the person" for p in person} | {o["feature"]: "for another tool" for o in other}
        short = short_of_full(ws, strokes, targets, plan.metrics["planned_coverage"], holders)
        for entry in order:
            if entry["feature"] in short:
                entry["short_of_full"] = short[entry["feature"]]
        if short:
            plan.summary += "; " + "; ".join(shortfall_text(fid, s) for fid, s in short.items())
        return plan

    def _plan_ply(self, ctx: PlanContext, tool, planner: FeaturePlanner, decisions: list[Decision], selection):
        """The whole ply with a tool that drapes it at once (the suction grid), when the selector gives it an area."""
        kind = planner.tool_kind
        grid_areas = [d for d in decisions if d.tool_kind == kind]
        person = [{"feature": d.feature_id, "reason": d.reason} for d in decisions if d.tool == HUMAN]
        other = [
            {"feature": d.feature_id, "tool": d.tool, "reason": f"needs the {d.tool} ({d.reason})"}
            for d in decisions
            if d.tool != HUMAN and d.tool_kind != kind
        ]
        if not grid_areas:
            reasons = "; ".join(f"{x['feature']}: {x['reason']}" for x in other + person)
            raise PlanningError(f"auto_drape: the selector gives the {tool.name} no area of this mould: {reasons}")
        assert planner.plan_ply is not None
        plan = planner.plan_ply(ctx, tool, grid_areas)
        plan.skill = self.name
        plan.metrics["ply_planner"] = kind
        self._ply_executors[kind] = planner.execute_ply
        plan.summary = f"{', '.join(d.feature_id for d in grid_areas)} with {tool.name}: {plan.summary}"
        plan.metrics.update(
            {
                "order": [{"feature": d.feature_id, "face": tool.name, "reason": d.reason} for d in grid_areas],
                "other_tool": other,
                "human": person,
                "mounted_tool": tool.name,
                "selection_notes": selection.notes,
            }
        )
        return plan

    def execute(self, plan, cell, control) -> StepResult:
        if "ply_planner" in plan.metrics:
            return self._ply_executors[plan.metrics["ply_planner"]](plan, cell, control)
        result = execute_contact(plan, cell, control)
        m = result.metrics
        if not plan.strokes:
            result.reason = f"nothing draped by the robot ({plan.summary})"
        per_feature = []
        for o in plan.metrics["order"]:
            fid = o["feature"]
            strokes = [s for s in m.get("strokes", []) if s["feature"] == fid and s.get("executed_states")]
            peaks = [s["peak_force_n"] for s in strokes]
            means = [s["mean_contact_force_n"] for s in strokes if s["mean_contact_force_n"] > 0]
            entry = {"feature": fid, "face": o["face"], "strokes": o["strokes"], "coverage": m.get("coverage", {}).get(fid)}
            if peaks:
                entry.update(peak_force_n=max(peaks), mean_force_n=round(float(np.mean(means)), 2) if means else 0.0)
            per_feature.append(entry)
        m["by_feature"] = per_feature
        m["summary"] = summary_lines(per_feature, plan.metrics["other_tool"], plan.metrics["human"])
        return result


@hookimpl
def drapecell_register_skills() -> list:
    return [AutoDrapeSkill()]
