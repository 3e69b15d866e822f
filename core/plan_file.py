"""The plan file: a recipe's complete plan as one artifact, written by `drapecell plan` and run by
`drapecell run --plan`, with the content hashes of everything it was planned from.

The file (``plan.drapecell`` in the plan folder; docs/plan-file.md describes it) is a zip of two
members: ``manifest.json`` (format, the hashes of core/plan_hash.py, each arm's start pose, a line
per step, the SHA-256 of the second member) and ``plans.pickle`` (the steps' Plan objects exactly
as the skills returned them: trajectories with their ids, strokes, targets, metrics). What a plan
shares with its recipe — the recipe, the robot models and IK solvers, the mould and its
distance scene, the plugins' tools and selectors — is not copied into the pickle but named, and
rebuilt from the recipe when the plan is loaded (:class:`PlanScene`), so a loaded plan shares
one robot model and one collision scene per face as a planned one does. The manifest is read and
its hashes compared before anything is unpickled; a pickle is code, so load only plan files this
cell (or its planning machine) wrote.

Files are written to a temporary name and renamed into place, so an interrupted write leaves no
half-written plan.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import pickle
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import DrapecellError
from .planning import PlanScene
from .plan_hash import drapecell_version, plan_key, what_changed
from .robot import RobotModel
from .skill import Plan

FORMAT = 1
PLAN_FILE = "plan.drapecell"


class PlanMismatch(DrapecellError):
    """The plan file was made from other inputs than the recipe's present ones."""


@dataclass
class Manifest:
    format: int
    key: str
    inputs: dict[str, str]
    q_starts: dict[str, list[float]]
    steps: list[dict[str, Any]]
    drapecell: str
    created: float
    plans_sha256: str

    @classmethod
    def from_json(cls, data: dict) -> "Manifest":
        return cls(**{k: data[k] for k in cls.__dataclass_fields__})


from .contact.collision import MouldDistance as _MouldDistance  # noqa: E402  (the types a plan shares, named not copied)
from .contact.force import PlannedTouch as _PlannedTouch  # noqa: E402  (left out: a loaded stroke computes it again)
from .draping.surface import MeshSurface as _MeshSurface  # noqa: E402
from .motion.ik import IkSolver as _IkSolver  # noqa: E402


class _Pickler(pickle.Pickler):
    """Names the objects a plan shares with its scene instead of copying them."""

    def __init__(self, file, scene: PlanScene) -> None:
        super().__init__(file, protocol=pickle.HIGHEST_PROTOCOL)
        self.scene = scene
        self._tools = {id(v): k for k, v in scene.tools.items()}
        self._selectors = {id(v): k for k, v in scene.selectors.items()}

    def persistent_id(self, obj: Any):
        s = self.scene
        if obj is s.recipe:
            return ("recipe",)
        if obj is s.host:
            return ("host",)
        if s.mould is not None and obj is s.mould:
            return ("mould",)
        if obj is s.tools:
            return ("tools",)
        if obj is s.selectors:
            return ("selectors",)
        if isinstance(obj, RobotModel):
            return ("robot", obj.name, np.asarray(obj.T_flange_tcp, dtype=float).tolist())
        if isinstance(obj, _IkSolver):
            return ("ik", obj.robot, obj.settings)
        if isinstance(obj, _MouldDistance):
            return ("mould_distance",)
        if isinstance(obj, _PlannedTouch):
            return ("left_out",)
        if s.mould is not None and obj is s.mould.mesh:
            return ("mould_mesh",)
        if isinstance(obj, _MeshSurface):  # a grid drape's surface: its ray-casting scene is rebuilt
            return ("mesh_surface", obj.mesh)
        if id(obj) in self._tools and not isinstance(obj, (str, int, float)):
            return ("tool", self._tools[id(obj)])
        if id(obj) in self._selectors and not isinstance(obj, (str, int, float)):
            return ("selector", self._selectors[id(obj)])
        return None


class _Unpickler(pickle.Unpickler):
    """Rebuilds what :class:`_Pickler` named, once per load, from the present scene."""

    def __init__(self, file, scene: PlanScene) -> None:
        super().__init__(file)
        self.scene = scene
        self._robots: dict[bytes, RobotModel] = {}
        self._iks: dict[tuple, Any] = {}
        self._distance = None
        self._surfaces: dict[int, tuple] = {}

    def persistent_load(self, pid):
        s = self.scene
        kind = pid[0]
        if kind == "recipe":
            return s.recipe
        if kind == "host":
            return s.host
        if kind == "mould":
            return s.mould
        if kind == "tools":
            return s.tools
        if kind == "selectors":
            return s.selectors
        if kind == "tool":
            return s.tools[pid[1]]
        if kind == "selector":
            return s.selectors[pid[1]]
        if kind == "robot":
            T = np.asarray(pid[2], dtype=float)
            key = pid[1].encode() + T.tobytes()
            if key not in self._robots:
                bare = s.robot
                self._robots[key] = (
                    bare
                    if np.allclose(T, bare.T_flange_tcp, atol=0.0) and pid[1] == bare.name
                    else RobotModel(pid[1], bare.urdf, T_flange_tcp=T)
                )
            return self._robots[key]
        if kind == "ik":
            from .motion.ik import IkSolver

            robot, settings = pid[1], pid[2]
            key = (id(robot), pickle.dumps(settings))
            if key not in self._iks:
                self._iks[key] = IkSolver(robot, settings)
            return self._iks[key]
        if kind == "mould_mesh":
            return s.mould.mesh
        if kind == "left_out":
            return None
        if kind == "mesh_surface":
            from .draping.surface import MeshSurface

            mesh = pid[1]
            if id(mesh) not in self._surfaces:
                self._surfaces[id(mesh)] = (mesh, MeshSurface(mesh))
            return self._surfaces[id(mesh)][1]
        if kind == "mould_distance":
            from .contact.collision import MouldDistance

            if s.mould is None:
                raise pickle.UnpicklingError("the plan refers to a mould the recipe does not have")
            if self._distance is None:
                self._distance = MouldDistance(s.mould.mesh)
            return self._distance
        raise pickle.UnpicklingError(f"unknown reference {kind!r} in a plan file")


def dumps_plans(plans: list[Plan], scene: PlanScene) -> bytes:
    buffer = io.BytesIO()
    _Pickler(buffer, scene).dump(plans)
    return buffer.getvalue()


def loads_plans(data: bytes, scene: PlanScene) -> list[Plan]:
    return _Unpickler(io.BytesIO(data), scene).load()


def _atomic_write(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def save_plan(
    path: Path,
    plans: list[Plan],
    scene: PlanScene,
    inputs: dict[str, str],
    q_starts: dict[str, np.ndarray],
    verdicts: list[str] | None = None,
) -> Manifest:
    """Write the plan file at ``path`` (atomically) and return its manifest; ``verdicts`` (one per
    step, core/plan_checks.py ``plan_verdicts``) go into its steps as ``checked``."""
    data = dumps_plans(plans, scene)
    manifest = Manifest(
        FORMAT,
        plan_key(inputs),
        dict(inputs),
        {arm: [float(v) for v in q] for arm, q in q_starts.items()},
        [
            {
                "index": i,
                "skill": p.skill,
                "device": p.device,
                "trajectories": len(p.trajectories),
                "duration_s": round(p.duration, 4),
                "summary": p.summary,
                **({"checked": verdicts[i]} if verdicts is not None else {}),
            }
            for i, p in enumerate(plans)
        ],
        drapecell_version(),
        time.time(),
        hashlib.sha256(data).hexdigest(),
    )

    def write(f) -> None:
        with zipfile.ZipFile(f, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as z:
            z.writestr("manifest.json", json.dumps(manifest.__dict__, indent=2) + "\n")
            z.writestr("plans.pickle", data)

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    _atomic_write(Path(path), write)
    return manifest


def plan_file_of(location: Path) -> Path:
    """The plan file of a plan folder (or the file itself)."""
    location = Path(location)
    return location / PLAN_FILE if location.is_dir() else location


def read_manifest(location: Path) -> Manifest:
    path = plan_file_of(location)
    if not path.is_file():
        raise DrapecellError(f"--plan {location}: no plan file {path} (write one with drapecell plan RECIPE --out DIR)")
    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("manifest.json"))
        manifest = Manifest.from_json(data)
    except (zipfile.BadZipFile, KeyError, ValueError, TypeError) as exc:
        raise DrapecellError(f"{path}: not a drapecell plan file ({exc})") from None
    if manifest.format != FORMAT:
        raise DrapecellError(f"{path}: plan file format {manifest.format}, this drapecell reads format {FORMAT}; re-plan")
    return manifest


def check_inputs(location: Path, manifest: Manifest, inputs: dict[str, str]) -> None:
    """Raise :class:`PlanMismatch` naming every part that changed since the plan was made."""
    changed = what_changed(manifest.inputs, inputs)
    if changed:
        raise PlanMismatch(
            f"{plan_file_of(location)}: the plan was made from another {', '.join(changed)} "
            f"than the present one; re-plan with drapecell plan"
        )


def load_plan(location: Path, scene: PlanScene, inputs: dict[str, str]) -> tuple[Manifest, list[Plan]]:
    """The plans of a plan file whose hashes match ``inputs`` (checked before unpickling)."""
    path = plan_file_of(location)
    manifest = read_manifest(path)
    check_inputs(path, manifest, inputs)
    with zipfile.ZipFile(path) as z:
        data = z.read("plans.pickle")
    if hashlib.sha256(data).hexdigest() != manifest.plans_sha256:
        raise DrapecellError(f"{path}: the plan file is damaged (its plans do not match the manifest's hash); re-plan")
    return manifest, loads_plans(data, scene)


def step_verdicts(manifest: Manifest) -> list[str | None]:
    """Each step's check verdict as the file keeps it ('' passed, a failure line, None not kept)."""
    return [step.get("checked") for step in manifest.steps]


def start_mismatch(manifest: Manifest, q_starts: dict[str, np.ndarray], tolerance_rad: float) -> str:
    """'' when every arm stands where the plan starts; else one line naming the arm and the joint."""
    for arm, q_plan in manifest.q_starts.items():
        if arm not in q_starts:
            return f"the plan moves arm {arm!r}, which the cell does not have"
        d = np.abs(np.asarray(q_starts[arm], dtype=float) - np.asarray(q_plan, dtype=float))
        if d.max() > tolerance_rad:
            j = int(np.argmax(d))
            return (
                f"arm {arm!r} stands {np.degrees(d[j]):.2f}° from the plan's start at joint {j} "
                f"(the plan starts at {np.round(np.degrees(q_plan), 2).tolist()} deg)"
            )
    return ""
