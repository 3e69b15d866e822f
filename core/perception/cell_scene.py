"""The sim camera's scene: which mould where, where the camera is, the robot and a scripted person.

A scene is plain data (``CellScene``), loadable from JSON so a test or a safety scenario can put a
person into the cell without code. World is the robot's base frame, as in the recipes (the
demo's mould sits at x = −0.75 m in front of the UR10).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DrapecellError
from .camera_model import d455_color, d455_depth, look_at
from .render import Renderer
from .scene import ScriptedPerson, mould_element, table_element

FLOOR_BELOW_TABLE_M = 0.75  # the table top is world z = 0
EXAMPLE_MOULDS = Path(__file__).resolve().parents[2] / "examples" / "moulds"


@dataclass
class CellScene:
    """Everything the sim camera renders; lengths in m, times in s."""

    mould: str = "tray"  # an example mould's name or a mesh path
    mould_xyz: tuple[float, float, float] = (-0.75, 0.0, 0.0)
    mould_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    camera_eye: tuple[float, float, float] = (-0.75, -0.05, 1.1)
    camera_target: tuple[float, float, float] = (-0.75, 0.0, 0.0)
    resolution_scale: float = 1.0  # 1.0 = 848 × 480
    fps: float = 30.0
    robot: str | None = "ur10"  # render this arm from the cobot driver's state …
    robot_name: str = "arm"  # … on drapecell/<cell>/cobot/<robot_name>/state
    person: list[list[float]] | None = None  # (t, x, y) waypoints of a scripted person, t from start …
    person_clock_from_motion: bool = False  # … or from the moment the arm first moves (recipe runs)
    person_reach: float = 0.5
    seed: int = 0
    extra: dict = field(default_factory=dict)

    @classmethod
    def load(cls, path: str | Path) -> "CellScene":
        try:
            raw = json.loads(Path(path).read_text())
            return cls(**raw)
        except (OSError, ValueError, TypeError) as exc:
            raise DrapecellError(f"{path}: not a usable camera scene: {exc}") from exc

    def T_world_mould(self) -> np.ndarray:
        from ..robot import pose_from_xyz_rpy

        return pose_from_xyz_rpy(list(self.mould_xyz), list(np.radians(self.mould_rpy_deg)))

    def mould_mesh(self):
        from ..geometry.mesh import load_mesh

        path = Path(self.mould)
        if not path.suffix:
            path = EXAMPLE_MOULDS / f"{self.mould}.ply"
        if not path.exists():
            raise DrapecellError(f"camera scene: mould {self.mould!r} not found (looked for {path})")
        return load_mesh(path, pose=self.T_world_mould())

    def person_model(self) -> ScriptedPerson | None:
        return None if not self.person else ScriptedPerson(np.asarray(self.person), reach=self.person_reach, floor_z=-FLOOR_BELOW_TABLE_M)

    def renderer(self) -> Renderer:
        mesh = self.mould_mesh()
        centre = np.asarray(self.mould_xyz[:2], dtype=float)
        T = look_at(self.camera_eye, self.camera_target)
        floor = table_element(centre, (12.0, 12.0), top_z=-FLOOR_BELOW_TABLE_M)
        floor.colors[:] = (0.45, 0.42, 0.4)
        return Renderer(
            [mould_element(mesh.vertices, mesh.faces), table_element(centre, (1.6, 1.2)), floor],
            T,
            depth_intrinsics=d455_depth(self.resolution_scale),
            color_intrinsics=d455_color(self.resolution_scale),
            seed=self.seed,
        )
