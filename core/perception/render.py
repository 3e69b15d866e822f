"""Ray-cast RGB-D rendering of a cell (open3d ``RaycastingScene``), as a D455 would see it.

Two scenes: the static one (mould, table) is built once; the moving elements (tools, robot,
person) are a small second scene rebuilt per frame, and each ray keeps the nearer hit — so a
frame costs two casts, not a BVH build of the whole mould. The colour camera and the depth
camera are separate imagers 59 mm apart, as on the D455; ``align_color_to_depth`` (perception.
align) puts them back together exactly as the preprocessing does for a real recording.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cloud import Box, rgbd_to_cloud
from .camera_model import DepthNoise, Intrinsics, color_from_depth_camera, d455_color, d455_depth, depth_to_units
from .primitives import SceneMesh, merge

LIGHT_DIR = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])  # towards the light, world


@dataclass
class RawFrame:
    """One capture: colour in the colour camera, depth [units] and labels in the depth camera."""

    t: float
    color: np.ndarray  # Hc × Wc × 3 uint8
    depth: np.ndarray  # Hd × Wd uint16, 0 = no depth
    label: np.ndarray  # Hd × Wd uint8: what each depth pixel shows (primitives.LABEL_*), 255 = nothing


def pixel_rays(intr: Intrinsics, T_world_camera: np.ndarray) -> np.ndarray:
    """H × W × 6 rays (origin, direction) with the direction's camera-z equal to 1, so the hit
    distance is the z-depth; pixel centres at integer coordinates (OpenCV convention)."""
    u, v = np.meshgrid(np.arange(intr.width, dtype=np.float64), np.arange(intr.height, dtype=np.float64))
    d_cam = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], axis=-1)
    d_world = d_cam @ T_world_camera[:3, :3].T
    origin = np.broadcast_to(T_world_camera[:3, 3], d_world.shape)
    return np.concatenate([origin, d_world], axis=-1).astype(np.float32)


def _scene(mesh: SceneMesh):
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    if len(mesh.faces):
        scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)), o3d.core.Tensor(mesh.faces.astype(np.uint32)))
    return scene


class Renderer:
    """Renders colour and depth of ``static`` plus per-frame moving elements.

    ``T_world_camera`` is the depth camera's pose; the colour camera is ``T_depth_color`` from it.
    """

    def __init__(
        self,
        static: list[SceneMesh],
        T_world_camera: np.ndarray,
        *,
        depth_intrinsics: Intrinsics | None = None,
        color_intrinsics: Intrinsics | None = None,
        T_depth_color: np.ndarray | None = None,
        noise: DepthNoise | None = DepthNoise(),
        depth_scale: float = 0.001,
        seed: int = 0,
    ) -> None:
        import open3d as o3d

        self._o3d = o3d
        self.depth_intrinsics = depth_intrinsics or d455_depth()
        self.color_intrinsics = color_intrinsics or d455_color()
        self.T_world_camera = np.asarray(T_world_camera, dtype=float)
        self.T_depth_color = color_from_depth_camera() if T_depth_color is None else np.asarray(T_depth_color, dtype=float)
        self.noise = noise
        self.depth_scale = depth_scale
        self.rng = np.random.default_rng(seed)
        self.static = merge(static)
        self._static_scene = _scene(self.static)
        self._depth_rays = o3d.core.Tensor(pixel_rays(self.depth_intrinsics, self.T_world_camera).reshape(-1, 6))
        self._color_rays = o3d.core.Tensor(pixel_rays(self.color_intrinsics, self.T_world_camera @ self.T_depth_color).reshape(-1, 6))

    @property
    def T_world_color(self) -> np.ndarray:
        return self.T_world_camera @ self.T_depth_color

    def _cast(self, rays, dynamic: SceneMesh, dynamic_labels: np.ndarray):
        """Nearest hit per ray over both scenes: z [m], face normal, albedo, label (255 = none)."""
        hit = self._static_scene.cast_rays(rays)
        z = hit["t_hit"].numpy().astype(np.float64)
        normal = hit["primitive_normals"].numpy().astype(np.float64)
        ids = hit["primitive_ids"].numpy().astype(np.int64)
        found = np.isfinite(z)
        albedo = np.zeros((len(z), 3))
        albedo[found] = self.static.colors[ids[found]]
        label = np.full(len(z), 255, dtype=np.uint8)
        label[found] = self.static.label
        if len(dynamic.faces):
            hit2 = _scene(dynamic).cast_rays(rays)
            z2 = hit2["t_hit"].numpy().astype(np.float64)
            nearer = np.isfinite(z2) & ~(z2 >= z)
            ids2 = hit2["primitive_ids"].numpy().astype(np.int64)
            z[nearer] = z2[nearer]
            normal[nearer] = hit2["primitive_normals"].numpy()[nearer]
            albedo[nearer] = dynamic.colors[ids2[nearer]]
            label[nearer] = dynamic_labels[ids2[nearer]]
        return z, normal, albedo, label

    def cloud(self, frame: RawFrame, box: Box | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """``frame`` as the cloud a RealSense pipeline would give (world XYZ [m] and RGB, inside
        ``box``) with the simulator's labels carried along: ``(N × 6 cloud, N labels)``."""
        return rgbd_to_cloud(
            frame.depth,
            frame.color,
            self.depth_intrinsics,
            self.color_intrinsics,
            self.T_depth_color,
            self.T_world_camera,
            self.depth_scale,
            box,
            frame.label,
        )

    def render(self, moving: list[SceneMesh], t: float = 0.0) -> RawFrame:
        """One frame with the moving elements where they are now."""
        dynamic = merge(moving)
        labels = np.concatenate([np.full(len(m.faces), m.label, dtype=np.uint8) for m in moving]) if moving else np.zeros(0, np.uint8)
        di, ci = self.depth_intrinsics, self.color_intrinsics
        # colour: Lambert shading of the albedo, a little sensor noise
        _, n, albedo, _ = self._cast(self._color_rays, dynamic, labels)
        shade = 0.35 + 0.65 * np.abs(n @ LIGHT_DIR)
        rgb = albedo * shade[:, None] * 255.0 + self.rng.normal(0.0, 2.0, albedo.shape)
        color = np.clip(rgb, 0, 255).astype(np.uint8).reshape(ci.height, ci.width, 3)
        # depth: z with the stereo noise model, in depth units
        z, n, _, label = self._cast(self._depth_rays, dynamic, labels)
        if self.noise is not None:
            d = self._depth_rays.numpy()[:, 3:].astype(np.float64)
            cos_inc = np.abs(np.sum(n * d, axis=1)) / np.linalg.norm(d, axis=1)
            z = self.noise.apply(z, cos_inc, di.fx, self.rng)
        depth = depth_to_units(z, self.depth_scale).reshape(di.height, di.width)
        label = np.where(depth.ravel() == 0, 255, label).astype(np.uint8).reshape(di.height, di.width)
        return RawFrame(t, color, depth, label)
