"""The predicted expert motion for a region: the shipped flow predictor rolled out from a start scene.

The start scene is what the dataset's camera would see the moment before the expert's tool
touches the region: the mould under the bird's-eye camera (``demos.demo_renderer``), the chosen
tool descending along the region's normal onto its centre (the last four frames of the demos'
approach, 30 fps), each frame preprocessed exactly as the dataset is (``rgbd_to_cloud``, voxel
thinning, FPS to M points). The motion predictor (read-only: ``models.rollout``) then predicts
``horizon`` frames; the proposed path is the mean of the tool's points per predicted frame, and
the proposal a contact skill can seed a stroke with is that path's part along the surface, laid
on the mould (``strokes.stroke_seed``: start, direction, length, contact points, and how much of
the prediction only pressed in).

Cheap by design (four renders at half resolution and a short rollout, about a second) and only
as good as the flow model: on the held-out dome it moves the tool's points by a few per cent
more truly than standing still (core/learning/README.md), so a proposal is a hint of direction,
not a trajectory to execute. Trajectories come from the mould geometry (``motion/``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .people import min_jerk
from .regions import Region
from .strokes import StrokeSeed, stroke_seed

APPROACH_S = 0.6  # the demos draw 0.4–0.8 s
LIFT_M = 0.12  # the demos' approach height
TILT_RAD = np.radians(15.0)  # the middle of the demos' 5–25° lean


@dataclass
class ProposedMotion:
    region: str
    tool: str
    start_tcp: np.ndarray  # (3,) where the tool is in the last observed frame [m]
    path: np.ndarray  # (horizon + 1) × 3: the seen tool points' mean, observed then predicted [m]
    tool_points: int  # how many of the M points the camera saw on the tool
    seconds: float
    stroke: StrokeSeed | None = None  # the path along the surface (None: the tool hid from the camera)

    @property
    def tcp_path(self) -> np.ndarray:
        """The TCP moved as the tool's points are predicted to move: (horizon + 1) × 3 [m]."""
        return self.start_tcp + (self.path - self.path[0])

    @property
    def step_m(self) -> np.ndarray:
        """Predicted displacement per frame [m]."""
        return np.linalg.norm(np.diff(self.path, axis=0), axis=1)

    def as_dict(self) -> dict:
        return {
            "region": self.region,
            "tool": self.tool,
            "start_tcp": self.start_tcp.round(5).tolist(),
            "path": self.path.round(5).tolist(),
            "tcp_path": self.tcp_path.round(5).tolist(),
            "tool_points": self.tool_points,
            "predicted_travel_mm": float(self.step_m[1:].sum() * 1000.0),
            "stroke": self.stroke.as_dict() if self.stroke is not None else None,
            "seconds": self.seconds,
        }


def start_poses(region: Region, frames: int = 4, fps: float = 30.0) -> np.ndarray:
    """frames × 4 × 4 TCP poses: the end of an approach along the normal onto the region's centre,
    z into the surface, x along the region's tangent, leaning by ``TILT_RAD`` like the demos."""
    z = -region.normal
    x = region.tangent - np.dot(region.tangent, z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = np.cos(TILT_RAD), np.sin(TILT_RAD)
    R = np.column_stack([x, y, z]) @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    out = np.tile(np.eye(4), (frames, 1, 1))
    for i in range(frames):
        t = APPROACH_S - (frames - 1 - i) / fps
        h = LIFT_M * (1.0 - float(min_jerk(np.array(t / APPROACH_S))))
        out[i, :3, :3], out[i, :3, 3] = R, region.centre + region.normal * h
    return out


def propose_motion(
    model,
    region: Region,
    tool_kind: str,
    horizon: int = 10,
    points: int = 512,
    resolution_scale: float = 0.5,
    voxel_m: float = 0.008,
    seed: int = 0,
) -> ProposedMotion:
    """Roll ``model`` (a ``MotionPredictor``) out ``horizon`` frames from the start scene of
    ``tool_kind`` on ``region``. ``points``, ``resolution_scale`` and ``voxel_m`` should be the
    model's dataset build settings (its card's ``dataset.config``)."""
    import torch

    from ..perception.cloud import Box, sample_cloud
    from .dataset import mould_cad_cloud
    from .demos import Surface, default_tools, demo_renderer
    from .models import rollout

    if region.mesh is None:
        raise ValueError(f"region {region.id} has no mould mesh to render a start scene on")
    started = time.perf_counter()
    rng = np.random.default_rng(seed)
    tool = default_tools()[tool_kind]
    renderer = demo_renderer(region.mesh, scale=resolution_scale, seed=seed)
    box = Box.around(region.mesh.vertices)
    T_tcp = start_poses(region)
    clouds, labels = [], []
    for i, T in enumerate(T_tcp):
        T_flange = T @ np.linalg.inv(tool.T_flange_tcp[tool_kind])
        frame = renderer.render([tool.mesh.transformed(T_flange)], i / 30.0)
        cloud, lab = renderer.cloud(frame, box)
        c, lb = sample_cloud(cloud, points, voxel_m, rng, lab)
        clouds.append(c)
        labels.append(lb)
    frames = torch.from_numpy(np.stack(clouds)[None].astype(np.float32))
    mould = torch.from_numpy(mould_cad_cloud(region.mesh, points, seed)[None]) if model.cfg.mould else None
    on_tool = np.asarray(labels[-1]) == 1
    with torch.no_grad():
        future = rollout(model.eval(), frames, horizon, mould)
    seen = [frames[0, -1, :, :3].numpy()] + [f[0, :, :3].numpy() for f in future]
    stroke = None
    if on_tool.any():
        path = np.stack([p[on_tool].mean(axis=0) for p in seen]).astype(float)
        surface = Surface(region.mesh)
        stroke = stroke_seed(path, region.normal, lambda q: surface.closest(q)[0])
    else:  # the tool hid from the camera: no proposal beyond where it should be
        path = np.repeat(T_tcp[-1, :3, 3][None], horizon + 1, axis=0)
    return ProposedMotion(region.id, tool.name, T_tcp[-1, :3, 3].copy(), path, int(on_tool.sum()), time.perf_counter() - started, stroke)
