"""People from a depth camera: points not explained by the static scene or by the robot's own
body at its current joint state, clustered.

The static scene is learnt, not modelled: the farthest depth seen per pixel over the first
frames (the cell must be empty of people while the monitor starts; a moving arm uncovers what
it hid). A point nearer than that background by more than ``foreground_m`` is foreground; one
within the arm's capsules (plus a margin) at its present joints is the arm itself; what remains
is grouped into clusters a person-sized distance apart, and clusters too small to be a person
(noise, a flying speck) are dropped. Works on a subsampled image: people are large.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..limits import ROBOT_BODY_RADIUS_M
from .people import segment_distances


@dataclass(frozen=True)
class DetectorParams:
    stride: int = 4  # use every n-th pixel in both directions
    background_frames: int = 10  # frames learnt before detection starts
    foreground_m: float = 0.10  # nearer than the background by this much (at 1 m) is something new
    noise_per_m2: float = 0.015  # …plus this × z², since stereo depth error grows with distance squared
    robot_margin_m: float = 0.08  # beyond the arm's capsule radius, still the arm (calibration, motion blur)
    cluster_m: float = 0.15  # points this close belong to one body
    min_points: int = 15  # fewer points than this is not a person
    max_range_m: float = 6.0  # the D455's useful depth range
    cell_radius_m: float = 4.0  # people farther than this from the robot's base are outside the cell


class DepthPeopleDetector:
    def __init__(self, params: DetectorParams = DetectorParams()) -> None:
        self.params = params
        self._background: np.ndarray | None = None
        self._seen = 0

    @property
    def ready(self) -> bool:
        return self._seen >= self.params.background_frames

    def _points(self, z: np.ndarray, rows: np.ndarray, cols: np.ndarray, intrinsics, T_world_camera: np.ndarray) -> np.ndarray:
        x = (cols - intrinsics.cx) * z / intrinsics.fx
        y = (rows - intrinsics.cy) * z / intrinsics.fy
        camera = np.stack([x, y, z], axis=1)
        T = np.asarray(T_world_camera, dtype=float)
        return camera @ T[:3, :3].T + T[:3, 3]

    def update(
        self, depth: np.ndarray, depth_scale: float, intrinsics, T_world_camera: np.ndarray, skeletons: list[np.ndarray]
    ) -> list[np.ndarray] | None:
        """People (each an array of its points in world) in this frame; None while still learning."""
        p = self.params
        z = depth[:: p.stride, :: p.stride].astype(np.float64) * depth_scale
        z[(z <= 0) | (z > p.max_range_m)] = np.nan
        if self._background is None:
            self._background = np.full_like(z, np.nan)
        if not self.ready:
            self._background = np.fmax(self._background, z)  # the farthest seen: what people and the arm hid
            self._seen += 1
            return None
        background = self._background
        threshold = p.foreground_m + p.noise_per_m2 * z * z
        new = np.isfinite(z) & ((z < background - threshold) | ~np.isfinite(background))
        rows, cols = np.nonzero(new)
        if rows.size == 0:
            return []
        points = self._points(z[rows, cols], rows * p.stride, cols * p.stride, intrinsics, T_world_camera)
        points = points[np.linalg.norm(points[:, :2], axis=1) <= p.cell_radius_m]  # the cell frame is the arm's base
        for skeleton in skeletons:
            d = segment_distances(points, skeleton[:-1], skeleton[1:]).min(axis=1)
            points = points[d > ROBOT_BODY_RADIUS_M + p.robot_margin_m]
            if not len(points):
                return []
        pairs = cKDTree(points).query_pairs(p.cluster_m, output_type="ndarray")
        n = len(points)
        graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)) if len(pairs) else coo_matrix((n, n))
        count, labels = connected_components(graph, directed=False)
        people = [points[labels == k] for k in range(count)]
        return [person for person in people if len(person) >= p.min_points]
