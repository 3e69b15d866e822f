"""Tool-state estimation: every cup's pose from a depth scan of the grid seen from below.

FlexDraper's tool state sensor scans the cup array from below; the 3D data are split into one
cell per cup by a fixed grid, planes are fitted by RANSAC for an initial pose (the cup's face),
and point-to-plane ICP aligns the cup's CAD model to the data. The face normal and its distance
come from a least-squares refit over the RANSAC inliers (thousands of points: robust to depth
noise), the position on that plane from ICP (the rim and sides constrain it; a plane cannot) —
on noisy scans ICP's own normal, leaning on noisy side-wall normals, is several times worse. The same here, with open3d; the
scan is simulated by ray casting the cups at known (true) poses with a pinhole camera, so the
estimate can be scored against the truth. A cup is a cylinder; its pose is the centre of its
face and the face normal (a cylinder's turn about its axis is not observable).

Frames: everything in the tool frame (z towards the mould, so the face normals point at a
camera below along +z).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CUP_RADIUS_M = 0.030
CUP_HEIGHT_M = 0.025


@dataclass(frozen=True)
class Camera:
    """A pinhole depth camera below the grid looking up (−z in the tool frame)."""

    position: tuple[float, float, float] = (0.0, 0.0, 1.2)
    width: int = 1280
    height: int = 1024
    focal_px: float = 1100.0
    depth_noise_m: float = 0.0  # Gaussian, along each ray


@dataclass
class CupEstimate:
    position: np.ndarray  # (N, 3) face centres [m]
    normal: np.ndarray  # (N, 3) unit face normals
    points: np.ndarray  # (N,) scan points used per cup
    fitness: np.ndarray  # (N,) ICP inlier fraction


def cup_mesh():
    """The cup's CAD model in its own frame: face centre at the origin, face normal +z, body behind it."""
    import open3d as o3d

    mesh = o3d.geometry.TriangleMesh.create_cylinder(CUP_RADIUS_M, CUP_HEIGHT_M, resolution=64, split=1)
    mesh.translate((0.0, 0.0, -CUP_HEIGHT_M / 2))
    mesh.compute_vertex_normals()
    return mesh


def cup_pose(position: np.ndarray, normal: np.ndarray) -> np.ndarray:
    z = normal / np.linalg.norm(normal)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, position
    return T


def simulate_scan(positions: np.ndarray, normals: np.ndarray, camera: Camera = Camera(), seed: int = 0) -> np.ndarray:
    """Ray-cast the cups at their true poses: (P, 3) scan points in the tool frame."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    base = cup_mesh()
    for p, n in zip(positions, normals):
        m = o3d.geometry.TriangleMesh(base)
        m.transform(cup_pose(p, n))
        scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(m))
    c = np.asarray(camera.position, dtype=float)
    # camera frame: z forward (up the tool's −z), x along the tool's x, y = z × x
    R = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # rows: camera axes in the tool frame
    extrinsic = np.eye(4)
    extrinsic[:3, :3], extrinsic[:3, 3] = R, -R @ c
    K = np.array([[camera.focal_px, 0, camera.width / 2], [0, camera.focal_px, camera.height / 2], [0, 0, 1]])
    rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(o3d.core.Tensor(K), o3d.core.Tensor(extrinsic), camera.width, camera.height)
    hit = scene.cast_rays(rays)
    t = hit["t_hit"].numpy().ravel()
    r = rays.numpy().reshape(-1, 6)
    ok = np.isfinite(t)
    direction = r[ok, 3:] / np.linalg.norm(r[ok, 3:], axis=1, keepdims=True)
    distance = t[ok] * np.linalg.norm(r[ok, 3:], axis=1)
    if camera.depth_noise_m > 0:
        distance = distance + np.random.default_rng(seed).normal(0.0, camera.depth_noise_m, distance.shape)
    return r[ok, :3] + direction * distance[:, None]


def segment(points: np.ndarray, nominal_xy: np.ndarray, pitch_m: float) -> list[np.ndarray]:
    """Points per cup: the fixed grid cell (half a pitch round its nominal position) each falls in."""
    from scipy.spatial import cKDTree

    distance, nearest = cKDTree(nominal_xy).query(points[:, :2], distance_upper_bound=pitch_m / 2)
    return [points[(nearest == i) & np.isfinite(distance)] for i in range(len(nominal_xy))]


def estimate_cup(cell_points: np.ndarray, noise_m: float = 0.0, seed: int = 0):
    """(face centre, face normal, ICP fitness) of one cup from its cell's points."""
    import open3d as o3d

    if len(cell_points) < 50:
        return np.full(3, np.nan), np.full(3, np.nan), 0.0
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cell_points))
    threshold = max(0.5e-3, 3.0 * noise_m)
    o3d.utility.random.seed(seed)
    plane, inliers = cloud.segment_plane(distance_threshold=threshold, ransac_n=3, num_iterations=300)
    normal = np.asarray(plane[:3], dtype=float)
    normal /= np.linalg.norm(normal)
    if normal[2] < 0:  # the face looks at the camera below (+z)
        normal = -normal
    face = cell_points[inliers]
    centred = face - face.mean(axis=0)
    refit = np.linalg.svd(centred, full_matrices=False)[2][2]  # least squares over the RANSAC inliers
    normal = refit if refit @ normal > 0 else -refit
    init = cup_pose(face.mean(axis=0), normal)
    model = cup_mesh().sample_points_uniformly(4000, use_triangle_normal=True)
    model = model.select_by_index(np.flatnonzero(np.asarray(model.normals) @ np.array([0, 0, 1.0]) > -0.5))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(20))
    cloud.orient_normals_towards_camera_location(face.mean(axis=0) + normal)
    result = o3d.pipelines.registration.registration_icp(
        model,
        cloud,
        max(2e-3, 3 * noise_m),
        init,
        o3d.pipelines.registration.TransformationEstimationPointToPlane(),
        o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=50),
    )
    T = np.asarray(result.transformation)
    # the face's plane fit (thousands of points) fixes the normal and the distance along it; ICP
    # (the cup's rim and sides) fixes where on that plane the cup is
    centre = T[:3, 3] - ((T[:3, 3] - face.mean(axis=0)) @ normal) * normal
    if np.linalg.norm(centre - face.mean(axis=0)) > CUP_RADIUS_M / 3 or result.fitness < 0.3:
        # ICP slid off (a planar face lets it): keep the face's centroid, the RANSAC estimate
        return face.mean(axis=0), normal, float(result.fitness)
    return centre, normal, float(result.fitness)


def estimate_cups(points: np.ndarray, nominal_xy: np.ndarray, pitch_m: float, noise_m: float = 0.0) -> CupEstimate:
    """Every cup's pose from one scan (RANSAC plane → initial pose → point-to-plane ICP)."""
    cells = segment(points, nominal_xy, pitch_m)
    out = [estimate_cup(c, noise_m, seed=i) for i, c in enumerate(cells)]
    return CupEstimate(
        np.array([o[0] for o in out]), np.array([o[1] for o in out]), np.array([len(c) for c in cells]), np.array([o[2] for o in out])
    )


def errors(estimate: CupEstimate, positions: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per cup: position error [m] and normal error [rad] against the truth."""
    position = np.linalg.norm(estimate.position - positions, axis=1)
    cos = np.einsum("ij,ij->i", estimate.normal, normals / np.linalg.norm(normals, axis=1, keepdims=True))
    return position, np.arccos(np.clip(cos, -1.0, 1.0))


def random_tool_state(
    nominal: np.ndarray, seed: int = 0, max_offset_m: float = 0.003, max_tilt_deg: float = 5.0, max_stroke_m: float = 0.03
) -> tuple[np.ndarray, np.ndarray]:
    """True cup poses of an underactuated grid without a ply: offsets, tilts and strokes at random."""
    rng = np.random.default_rng(seed)
    n = len(nominal)
    positions = nominal + np.c_[rng.uniform(-max_offset_m, max_offset_m, (n, 2)), rng.uniform(0, max_stroke_m, n)]
    tilt = np.radians(rng.uniform(0, max_tilt_deg, n))
    azimuth = rng.uniform(0, 2 * math.pi, n)
    normals = np.c_[np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt)]
    return positions, normals
