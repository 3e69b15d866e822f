"""The simulated D455: ray-casts the cell (mould, table, the arm from its driver's state stream,
an optional scripted person) and publishes aligned RGB-D frames.

The scene comes from the ``scene`` option (a JSON ``CellScene`` file; the runtime writes one per
run from the recipe) or the default: the tray mould in front of the UR10, the camera 1.1 m
above it.
"""

from __future__ import annotations

import threading
from pathlib import Path
import time

import numpy as np
from pydantic import Field

from drapecell.core.driver_api import BackendOptions, DriverBackend, DriverOptions
from drapecell.core.hookspecs import hookimpl
from drapecell.core.messages import CameraInfo, CobotState, Intrinsics, decode, device_key
from drapecell.core.perception.align import align_color_to_depth, deproject
from drapecell.core.perception.cell_scene import CellScene
from drapecell.core.perception.scene import robot_mesh


class SimCameraOptions(BackendOptions):
    scene: Path | None = Field(
        default=None,
        description="JSON CellScene file (mould, camera pose, arm, person); none: the tray mould under a camera 1.1 m above it",
    )


class SimCamera:
    """A camera source for ``CameraNode``: renders the scene at time ``t`` [s since start]."""

    def __init__(self, scene: CellScene, name: str) -> None:
        self.scene, self.name = scene, name
        self.renderer = scene.renderer()
        self.person = scene.person_model()
        self.robot = None
        if scene.robot:
            from drapecell.core.robot import load_robot

            self.robot = load_robot(scene.robot)
        self._q: np.ndarray | None = None
        self._moving_since: float | None = None  # monotonic time the arm first ran
        self._lock = threading.Lock()

    def on_cobot_state(self, _key: str, payload: bytes) -> None:
        try:
            state = decode(CobotState, payload)
        except Exception:  # noqa: BLE001 - a bad state message is simply not drawn
            return
        with self._lock:
            self._q = np.asarray(state.q, dtype=float)
            if state.mode == "running" and self._moving_since is None:
                self._moving_since = time.monotonic()

    def info(self) -> CameraInfo:
        r = self.renderer
        di = r.depth_intrinsics
        return CameraInfo(
            name=self.name,
            model="sim D455 (ray cast)",
            width=di.width,
            height=di.height,
            fps=self.scene.fps,
            depth_scale=r.depth_scale,
            intrinsics=Intrinsics(**di.as_dict()),
            T_world_camera=r.T_world_camera.tolist(),
            depth_noise=r.noise.describe() if r.noise else "none",
        )

    def capture(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        moving = []
        with self._lock:
            q = None if self._q is None else self._q.copy()
        if self.robot is not None and q is not None and q.shape == (self.robot.dof,):
            moving.append(robot_mesh(self.robot, q))
        if self.person is not None:
            t_person = t
            if self.scene.person_clock_from_motion:  # the person's script starts when the arm does
                since = self._moving_since
                t_person = -1.0 if since is None else time.monotonic() - since
            moving.append(self.person.mesh(t_person))
        frame = self.renderer.render(moving, t)
        r = self.renderer
        points = deproject(frame.depth, r.depth_intrinsics, r.depth_scale)
        color = align_color_to_depth(points, frame.color, r.color_intrinsics, r.T_depth_color)
        return color, frame.depth


def serve(bus, options: DriverOptions, stop: threading.Event) -> None:
    """Run the sim camera until ``stop`` is set."""
    from .node import CameraNode

    path = options.backend_options.scene if options.backend_options is not None else None
    scene = CellScene.load(path) if path is not None else CellScene()
    camera = SimCamera(scene, options.name)
    handles = []
    if camera.robot is not None:
        handles.append(bus.subscribe(device_key(options.cell, "cobot", scene.robot_name, "state"), camera.on_cobot_state))
    node = CameraNode(bus, options.cell, options.name, camera)
    node.start()
    try:
        stop.wait()
    finally:
        node.shutdown()
        for h in handles:
            h.close()


@hookimpl
def drapecell_register_driver_backends() -> list[DriverBackend]:
    return [DriverBackend("camera", "sim", serve, "ray-cast D455 (mould, arm, scripted person), aligned RGB-D at 30 fps", SimCameraOptions)]
