"""The executed motion's judgement: what the arm really pressed, stroke by stroke.

A contact plan's strokes are judged from the states the arm reported while it ran each one:
the force profile of the working face, the whole tool's clearance and which samples of the
plan's features the face came within the pressing tolerance of (coverage). ``execute_contact``
judges each stroke on a thread of its own as soon as the arm has finished it, while the arm runs
the next: a whole mould's judgement takes minutes, and a shop wants the verdict when the motion
ends, not minutes later. What is judged, and how, does not depend on when it is done: a stroke
judged during the motion and one judged after it give the same row, and a feature's coverage is
the union of what every stroke pressed, whatever order they were judged in.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

from drapecell.core.cell import execute_trajectories
from drapecell.core.contact.collision import body_clearance
from drapecell.core.contact.coverage import COVERAGE_RADIUS_M, Coverage
from drapecell.core.contact.force import face_contact
from drapecell.core.limits import COBOT_STATE_RATE_HZ
from drapecell.core.motion.kinematics import BatchKinematics
from drapecell.core.plots import percent
from drapecell.core.skill import Status, StepResult

if TYPE_CHECKING:
    from drapecell.core.contact.strokes import ContactPlan

EXECUTED_STEP_M = 0.001  # the executed motion is judged at poses this far apart along the TCP's travel (coverage)
EXECUTED_EXACT_M = 0.002  # the tool body's clearance in the judgement is exact under this, a lower bound above
FORCE_PROFILE_HZ = 25.0  # the executed force profile in the step's metrics is resampled to this


def follow_plan(states, planned: np.ndarray) -> np.ndarray:
    """Joint positions of the motion between the reported states, rebuilt along the plan.

    A state stream samples the arm at 125 Hz of wall time; a sim cell running ``sim_speed`` times
    faster than real time samples its motion that much more sparsely (16 mm apart at 0.1 m/s and
    20×), too sparse to judge coverage within 2 mm, and no interpolant of the samples alone knows
    that the arm stopped at a path corner between two of them. So each state is matched to the
    planned sample it is nearest (in joint space, moving forward only), and between two states the
    motion is the planned one shifted by the measured deviations at both ends, blended linearly:
    the arm's real deviations at every state, the plan's shape in between.
    """
    q = np.array([s.q for s in states], dtype=float)
    planned = np.asarray(planned, dtype=float)
    if len(q) < 2 or len(planned) < 2:
        return q
    index = np.zeros(len(q), dtype=int)
    start = 0
    for k, qk in enumerate(q):
        start += int(np.argmin(np.linalg.norm(planned[start:] - qk, axis=1)))
        index[k] = start
    out = [q[:1]]
    for k in range(len(q) - 1):
        i0, i1 = index[k], index[k + 1]
        if i1 <= i0:
            out.append(q[k + 1 : k + 2])
            continue
        u = ((np.arange(i0 + 1, i1 + 1) - i0) / (i1 - i0))[:, None]
        e0, e1 = q[k] - planned[i0], q[k + 1] - planned[i1]
        out.append(planned[i0 + 1 : i1 + 1] + (1 - u) * e0 + u * e1)
    return np.vstack(out)


def _resample(t: np.ndarray, values: np.ndarray, rate: float) -> list[float]:
    if len(t) < 2:
        return [round(float(v), 2) for v in values]
    grid = np.arange(t[0], t[-1], 1.0 / rate)
    return [round(float(v), 2) for v in np.interp(grid, t, values)]


class ExecutedJudgement:
    """The judgement of one contact plan's executed strokes, built up a stroke at a time.

    ``judge(k)`` judges stroke ``k`` from the states its trajectory collected (``states_of(id)``)
    and folds what it pressed into every feature's coverage: per feature a covered flag per
    sample, and per tool face the same, so which face pressed a sample first is known without
    keeping the millions of touched points a whole mould's strokes produce. ``result`` gives
    the step's metrics (in stroke order, whatever order the strokes were judged in).
    """

    def __init__(self, plan: ContactPlan, states_of: Callable[[str], list]) -> None:
        self.plan = plan
        self.states_of = states_of
        self.rows: dict[int, dict] = {}
        self._covered = {fid: np.zeros(len(s.points), bool) for fid, s in plan.targets.items()}
        self._by_face: dict[str, dict[str, np.ndarray]] = {fid: {} for fid in plan.targets}
        self._face_first: dict[str, int] = {}  # face name → the first stroke of it that had states
        self._face_pressed: set[str] = set()  # faces whose executed contact touched anything
        r = COVERAGE_RADIUS_M
        self._boxes = {
            fid: (s.points.min(axis=0) - r, s.points.max(axis=0) + r) if len(s.points) else None for fid, s in plan.targets.items()
        }

    def judge(self, k: int) -> None:
        """Judge stroke ``k`` (once: a second call is ignored)."""
        if k in self.rows:
            return
        from drapecell.core.contact.strokes import _subsample  # spacing along the TCP's travel, as planned

        stroke = self.plan.strokes[k]
        states = self.states_of(stroke.trajectory.id)
        if not states:
            self.rows[k] = {"label": stroke.label, "feature": stroke.feature_id, "executed_states": 0}
            return
        q = follow_plan(states, stroke.trajectory.q)
        t = np.arange(len(q)) * (stroke.trajectory.dt if len(q) > len(states) else 1.0 / COBOT_STATE_RATE_HZ)
        # the plan's 2 ms samples are far finer than needed; spaced along the planning TCP (the stamp's roll axis
        # moves on while its face centre stops at mid-roll)
        keep = _subsample(q, stroke.face.plan_robot, EXECUTED_STEP_M)
        t, q = t[keep], q[keep]
        poses = BatchKinematics(stroke.face.robot).tcp_poses(q)
        ws = self.plan.workspace
        profile = face_contact(stroke.face.geometry, poses, ws.mould, stroke.face.stiffness)
        # the body at the planning check's spacing, exact where it comes within EXECUTED_EXACT_M (a lower bound beyond)
        clearance = body_clearance(stroke.face.geometry, poses[::2], ws.mould, exact_m=EXECUTED_EXACT_M)
        face = stroke.face.spec.name
        self._face_first[face] = min(self._face_first.get(face, k), k)
        self._press(profile.touched_points(), face)
        pressing = profile.force_n > 0
        self.rows[k] = {
            "label": stroke.label,
            "feature": stroke.feature_id,
            "face": face,
            "executed_states": len(states),
            "depth_m": stroke.depth_m,
            "planned_peak_force_n": round(float(stroke.planned_force_n.max()), 2),
            "peak_force_n": round(profile.peak_force_n, 2),
            "mean_contact_force_n": round(float(profile.force_n[pressing].mean()), 2) if pressing.any() else 0.0,
            "min_body_clearance_m": round(clearance.min_distance_m, 5),
            "force_profile_n": _resample(t, profile.force_n, FORCE_PROFILE_HZ),
        }

    def _press(self, points: np.ndarray, face: str) -> None:
        """Mark the samples within the coverage radius of ``points`` (mould points the face came
        within the pressing tolerance of) covered, for any stroke and for ``face``."""
        if not len(points):
            return
        self._face_pressed.add(face)
        tree = cKDTree(points, balanced_tree=False, compact_nodes=False)
        lo, hi = points.min(axis=0), points.max(axis=0)
        for fid, samples in self.plan.targets.items():
            box = self._boxes[fid]
            if box is None or np.any(box[1] < lo) or np.any(box[0] > hi):
                continue  # no sample of it within the radius of these points
            near = np.flatnonzero(np.all((samples.points >= lo - COVERAGE_RADIUS_M) & (samples.points <= hi + COVERAGE_RADIUS_M), axis=1))
            if not len(near):
                continue
            d, _ = tree.query(samples.points[near], distance_upper_bound=COVERAGE_RADIUS_M)
            hit = near[np.isfinite(d)]
            self._covered[fid][hit] = True
            self._by_face[fid].setdefault(face, np.zeros(len(samples.points), bool))[hit] = True

    def result(self, coverages: dict | None = None, interrupted: str | None = None) -> dict:
        """The step's metrics from the strokes judged; a stroke not judged reads ``"judged": False``
        (``interrupted`` says why). ``coverages``, when given, receives each feature's Coverage."""
        per_stroke = [
            self.rows.get(k, {"label": s.label, "feature": s.feature_id, "judged": False}) for k, s in enumerate(self.plan.strokes)
        ]
        names = tuple(sorted((f for f in self._face_first if f in self._face_pressed), key=self._face_first.__getitem__))
        features = []
        for fid, samples in self.plan.targets.items():
            covered = self._covered[fid]
            total = float(samples.weight.sum())
            fraction = float(samples.weight[covered].sum() / total) if total > 0 else 0.0
            cov = Coverage(samples.feature_id, fraction, covered.copy(), samples)
            if coverages is not None:
                by = np.full(len(samples.points), -1, dtype=np.int64)
                for i, name in enumerate(names):
                    mask = self._by_face[fid].get(name)
                    if mask is not None:
                        by[(by < 0) & mask] = i
                cov.faces, cov.pressed_by = names, by
                coverages[fid] = cov
            features.append({**cov.as_dict(), "tool": self.plan.assignments.get(fid)})
        peaks = [s["peak_force_n"] for s in per_stroke if "peak_force_n" in s]
        clear = [s["min_body_clearance_m"] for s in per_stroke if "min_body_clearance_m" in s]
        return {
            "coverage": {f["feature"]: f["fraction"] for f in features},
            "features": features,
            "peak_force_n": max(peaks) if peaks else 0.0,
            "min_body_clearance_m": min(clear) if clear else None,
            "strokes": per_stroke,
            **({"judgement_interrupted": interrupted} if interrupted else {}),
        }

    def judge_rest(self, stop: Callable[[], str | None] = lambda: None) -> str | None:
        """Judge every stroke not judged yet, in order, until ``stop()`` gives a reason (returned)."""
        from drapecell.core.progress import judged  # the progress bars' strokes judged / total

        total = len(self.plan.strokes)
        for k in range(total):
            if k in self.rows:
                continue
            judged(len(self.rows), total)
            reason = stop()
            if reason:
                return reason
            self.judge(k)
        judged(total, total)
        return None


def evaluate_executed(plan: ContactPlan, states_of, coverages: dict | None = None, stop=lambda: None) -> dict:
    """Force profiles and coverage from the states the arm reported (``states_of(trajectory_id)``),
    the motion between states rebuilt along the plan (``follow_plan``).
    ``coverages``, when given, receives each feature's Coverage (which samples were covered).
    ``stop()`` returning a reason ends the judgement early (a long run's takes minutes, and a
    person who stops the run must not wait for it): the strokes not judged are reported so."""
    judgement = ExecutedJudgement(plan, states_of)
    interrupted = judgement.judge_rest(stop)
    return judgement.result(coverages, interrupted)


class _Alongside:
    """A thread judging the strokes the arm has finished, in the order it finished them, while it
    runs the next. A failure in it is kept and raised by :meth:`close`."""

    def __init__(self, judgement: ExecutedJudgement) -> None:
        self.judgement = judgement
        self._queue: queue.Queue[int | None] = queue.Queue()
        self._error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._work, name="judge-executed", daemon=True)
        self._thread.start()

    def _work(self) -> None:
        from drapecell.core.progress import judged

        total = len(self.judgement.plan.strokes)
        while (k := self._queue.get()) is not None:
            if self._stop.is_set() or self._error is not None:
                continue
            try:
                self.judgement.judge(k)
                judged(len(self.judgement.rows), total)
            except BaseException as exc:  # noqa: BLE001 - raised again by close(), on the step's thread
                self._error = exc

    def finished(self, k: int) -> None:
        self._queue.put(k)

    def close(self, abandon: bool = False) -> None:
        """Wait for the strokes handed over (``abandon``: only for the one being judged)."""
        if abandon:
            self._stop.set()
        self._queue.put(None)
        self._thread.join()
        if self._error is not None:
            raise self._error


def execute_contact(plan: ContactPlan, cell, control) -> StepResult:
    """Run the strokes, judging each one the arm has finished while it runs the next (force
    profile, body clearance, coverage); the strokes left (the one a stop cut short, any not run)
    are judged after the motion, unless the run was stopped (then they read not judged)."""
    arm = cell.cobot(plan.device)
    judgement = ExecutedJudgement(plan, arm.states_of)
    stroke_of = {s.trajectory.id: k for k, s in enumerate(plan.strokes)}
    alongside = _Alongside(judgement)
    try:
        result = execute_trajectories(
            plan, cell, control, on_done=lambda traj: alongside.finished(stroke_of[traj.id]) if traj.id in stroke_of else None
        )
    except BaseException:
        alongside.close(abandon=True)
        raise
    motion_ended = time.monotonic()
    alongside.close(abandon=bool(control.abort_reason))
    coverages: dict = {}
    interrupted = judgement.judge_rest(stop=lambda: control.abort_reason)
    metrics = judgement.result(coverages, interrupted)
    # how long the verdict came after the motion: what a person at the cell waits for
    metrics["judged_after_motion_s"] = round(time.monotonic() - motion_ended, 2)
    result.coverages = coverages  # per feature, which samples were covered (for recorders)
    metrics.update({k: v for k, v in plan.metrics.items() if k.startswith("human") or k in ("other_tool", "order")})
    result.metrics.update(metrics)
    if result.status is Status.SUCCEEDED:
        short = {f: c for f, c in metrics["coverage"].items() if c < 1.0}
        if short:
            result.reason = "coverage below 100 %: " + ", ".join(f"{f} {percent(c)}" for f, c in short.items())
    return result
