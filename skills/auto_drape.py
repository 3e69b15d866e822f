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
mounted tool gets an empty plan that says who does what, so the run records the split.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from pydantic import Field

from drapecell.core.coverage import coverage
from drapecell.core.errors import PlanningError
from drapecell.core.geometry.features import AreaFeature
from drapecell.core.hookspecs import hookimpl
from drapecell.core.selection import HUMAN, Decision
from drapecell.core.skill import Params, PlanContext, StepResult
from drapecell.core.tools import CombinedToolSpec

from . import roller, squeegee, stamp
from ._contact import ContactPlan, Face, Stroke, Workspace, execute_contact, make_face, make_plan, planned_touch

CONTACT_KINDS = ("squeegee", "roller", "stamp")


class AutoDrapeParams(Params):
    selector: str = Field("rules", description="the tool selector plugin that assigns a tool to each feature")
    squeegee_force_n: float = Field(25.0, gt=0.0, description="squeegee pressing force [N]")
    roller_force_n: float = Field(25.0, gt=0.0, description="roller pressing force [N]")
    stamp_force_n: float = Field(40.0, gt=0.0, description="stamp pressing force [N]")
    features: list[str] | None = Field(None, description="only these feature ids (default: every feature)")


@dataclass
class Job:
    """One feature the mounted tool will drape: its decision, its face and its place in the order."""

    feature: Any
    decision: Decision
    face_kind: str
    face_name: str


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


def assign(decisions: list[Decision], tool, features: dict) -> tuple[list[Job], list[dict], list[dict]]:
    """(jobs for the mounted tool, features for another tool, features for the person), each with a reason."""
    jobs, other, person = [], [], []
    for d in decisions:
        if d.tool == HUMAN:
            person.append({"feature": d.feature_id, "reason": d.reason})
            continue
        if d.tool_kind not in CONTACT_KINDS:
            other.append({"feature": d.feature_id, "tool": d.tool, "reason": f"needs the {d.tool} ({d.reason})"})
            continue
        if isinstance(tool, CombinedToolSpec):
            face = tool.face(d.tool_kind)
            if face is not None and d.alternative == face.name:
                jobs.append(Job(features[d.feature_id], d, d.tool_kind, face.name))
            else:
                other.append({"feature": d.feature_id, "tool": d.tool,
                              "reason": f"needs the {d.tool}: the {tool.name} tool's {d.tool_kind} face does not suit it"})
        elif d.tool == tool.name:
            jobs.append(Job(features[d.feature_id], d, d.tool_kind, tool.name))
        else:
            other.append({"feature": d.feature_id, "tool": d.tool,
                          "reason": f"needs the {d.tool} ({d.tool_kind}); the mounted tool is {tool.name}"})
    return jobs, other, person


def plan_job(ws: Workspace, face: Face, job: Job, params: AutoDrapeParams, q: np.ndarray,
             skipped: list[str] | None = None) -> list[Stroke]:
    """The feature's strokes, planned by its own skill's planner (``skipped``: see stamp.plan_feature)."""
    skill = f"auto_drape ({job.face_kind})"
    if job.face_kind == "squeegee":
        p = squeegee.SqueegeeParams(feature=job.feature.id, force_n=params.squeegee_force_n)
        return squeegee.plan_feature(ws, face, job.feature, p, q, skill)
    if job.face_kind == "roller":
        p = roller.RollerParams(feature=job.feature.id, force_n=params.roller_force_n)
        return roller.plan_feature(ws, face, job.feature, p, q, skill)
    p = stamp.StampParams(feature=job.feature.id, force_n=params.stamp_force_n)
    return stamp.plan_feature(ws, face, job.feature, p, q, skill, skipped=skipped)


def finishes_with_roller(tool, job: Job) -> bool:
    """Whether what the stamp cannot press of this area goes to the same tool's roller face: a
    combined tool on a flat area (a tray's floor, where the tool's other faces stand out 0.14 m
    along the roll and hit the walls for all but the floor's middle)."""
    return (job.face_kind == "stamp" and isinstance(tool, CombinedToolSpec) and tool.face("roller") is not None
            and isinstance(job.feature, AreaFeature) and job.feature.kind == "flat")


def roller_finish(ws: Workspace, face: Face, job: Job, params: AutoDrapeParams, done: list[Stroke],
                  q: np.ndarray, failed: list[str]) -> list[Stroke]:
    """Roller passes over the samples of the job's area that ``done`` does not press (the passes
    no holding can run are named in ``failed``; the coverage reports what they leave)."""
    samples = ws.samples(job.feature)
    missed = samples.points[~coverage(samples, planned_touch(ws, done)).covered] if done else samples.points
    if not len(missed):
        return []
    p = roller.RollerParams(feature=job.feature.id, force_n=params.roller_force_n)
    return roller.plan_area_passes(ws, face, job.feature, missed, p, q, "auto_drape (roller finish)", failed)


def mounted_tool(ctx: PlanContext):
    name = ctx.recipe.model.cell.tool
    if name is None:
        raise PlanningError("auto_drape: no tool is mounted (set cell.tool to a contact tool or the combined tool)")
    tool = ctx.tools.get(name)
    if tool is None:
        raise PlanningError(f"auto_drape: cell.tool {name!r} is not offered by any tool plugin; known: {', '.join(sorted(ctx.tools))}")
    if not getattr(tool, "contact", False) and getattr(tool, "kind", "") != "suction_grid":
        raise PlanningError(f"auto_drape: the mounted tool {name!r} is neither a contact tool (squeegee, roller, stamp, "
                            f"combined) nor a suction grid")
    return tool


def summary_lines(features: list[dict], other: list[dict], person: list[dict]) -> list[str]:
    """One line per feature: what did it, how much of it, how hard; then what was left and why."""
    lines = []
    for f in features:
        cov = f.get("coverage")
        cov_txt = "not executed" if cov is None else f"{cov:.1%}"
        lines.append(f"{f['feature']:<8} {f['face']:<18} {f['strokes']:>3} strokes  coverage {cov_txt:>8}"
                     + (f"  force peak {f['peak_force_n']:.1f} N mean {f['mean_force_n']:.1f} N" if "peak_force_n" in f else ""))
    for o in other:
        lines.append(f"{o['feature']:<8} another tool: {o['reason']}")
    for p in person:
        lines.append(f"{p['feature']:<8} person: {p['reason']}")
    return lines


class AutoDrapeSkill:
    name: ClassVar[str] = "auto_drape"
    Params: ClassVar[type[AutoDrapeParams]] = AutoDrapeParams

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
        if getattr(tool, "kind", "") == "suction_grid":
            return self._plan_grid(ctx, tool, decisions, selection)
        jobs, other, person = assign(decisions, tool, features)
        centre = 0.5 * (ctx.mould.mesh.vertices.min(axis=0) + ctx.mould.mesh.vertices.max(axis=0))
        jobs = drape_order(jobs, centre)
        from drapecell.core import progress  # features planned / total, for the progress bars
        progress.features_planned(len(jobs))
        faces: dict[str, Face] = {}
        strokes: list[Stroke] = []
        order = []
        q = ctx.q_start
        def face_of(kind: str) -> Face:
            if kind not in faces:
                spec = tool.face(kind) if isinstance(tool, CombinedToolSpec) else tool
                faces[kind] = make_face(ctx, tool, spec, stamp.roll_axis(spec) if kind == "stamp" else None)
            return faces[kind]

        for job in jobs:
            progress.feature_started(job.feature.id)
            skipped = [] if finishes_with_roller(tool, job) else None
            try:
                planned = plan_job(ws, face_of(job.face_kind), job, params, q, skipped)
            except PlanningError as exc:
                person.append({"feature": job.feature.id, "reason": f"the robot could not plan it with {job.face_name}: {exc}"})
                continue
            entry = {"feature": job.feature.id, "face": job.face_name, "strokes": len(planned), "reason": job.decision.reason}
            if skipped:
                failed: list[str] = []
                finish = roller_finish(ws, face_of("roller"), job, params, planned, planned[-1].trajectory.q[-1] if planned else q,
                                       failed)
                entry.update(face=f"{job.face_name} + {tool.face('roller').name}", strokes=len(planned) + len(finish),
                             tiles_left_to_roller=len(skipped), roller_passes=len(finish), first_tile_left=skipped[0],
                             roller_passes_not_planned=len(failed), **({"first_pass_not_planned": failed[0]} if failed else {}))
                planned = planned + finish
            if not planned:
                person.append({"feature": job.feature.id, "reason": f"the robot could not plan any of it with {job.face_name}: "
                               f"{skipped[0] if skipped else 'no strokes'}"})
                continue
            strokes += planned
            q = planned[-1].trajectory.q[-1]
            order.append(entry)
        if not strokes and not (other or person):
            raise PlanningError("auto_drape: the mould has no features")
        targets = {o["feature"]: ws.samples(features[o["feature"]]) for o in order}
        switches = sum(1 for a, b in zip(strokes, strokes[1:]) if a.face.spec.name != b.face.spec.name)
        summary = (f"{len(order)} features with {tool.name} ({len(strokes)} strokes, {switches} face switches"
                   f"{', no tool change' if isinstance(tool, CombinedToolSpec) else ''}); "
                   f"{len(other)} for another tool, {len(person)} for the person")
        return make_plan(self.name, ws, strokes, targets, summary,
                         {"order": order, "other_tool": other, "human": person, "face_switches": switches,
                          "mounted_tool": tool.name, "selection_notes": selection.notes})

    def _plan_grid(self, ctx: PlanContext, tool, decisions: list[Decision], selection):
        """The whole ply with the suction grid, when the selector gives it the grid's area."""
        from .grid_wave_drape import GridWaveDrapeSkill, GridWaveParams

        grid_areas = [d for d in decisions if d.tool_kind == "suction_grid"]
        person = [{"feature": d.feature_id, "reason": d.reason} for d in decisions if d.tool == HUMAN]
        other = [{"feature": d.feature_id, "tool": d.tool, "reason": f"needs the {d.tool} ({d.reason})"}
                 for d in decisions if d.tool != HUMAN and d.tool_kind != "suction_grid"]
        if not grid_areas:
            reasons = "; ".join(f"{x['feature']}: {x['reason']}" for x in other + person)
            raise PlanningError(f"auto_drape: the selector gives the suction grid no area of this mould: {reasons}")
        grids = [d.name for d in ctx.recipe.model.cell.drivers if d.kind == "grid"]
        if not grids:
            raise PlanningError("auto_drape: the suction grid is mounted but cell.drivers has no grid driver")
        plan = GridWaveDrapeSkill().plan(ctx, GridWaveParams(grid=grids[0], tool=tool.name))
        plan.skill = self.name
        plan.summary = f"{', '.join(d.feature_id for d in grid_areas)} with {tool.name}: {plan.summary}"
        plan.metrics.update({"order": [{"feature": d.feature_id, "face": tool.name, "reason": d.reason} for d in grid_areas],
                             "other_tool": other, "human": person, "mounted_tool": tool.name,
                             "selection_notes": selection.notes})
        return plan

    def execute(self, plan, cell, control) -> StepResult:
        from .grid_wave_drape import GridWaveDrapeSkill, GridWavePlan

        if isinstance(plan, GridWavePlan):
            result = GridWaveDrapeSkill().execute(plan, cell, control)
            result.metrics["summary"] = ([f"{o['feature']:<8} {o['face']}: {plan.summary}" for o in plan.metrics["order"]]
                                         + [f"{o['feature']:<8} another tool: {o['reason']}" for o in plan.metrics["other_tool"]]
                                         + [f"{p['feature']:<8} person: {p['reason']}" for p in plan.metrics["human"]])
            return result
        result = execute_contact(plan, cell, control)
        m = result.metrics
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
