"""Tool identity and pose from its ArUco marker: detect (OpenCV 6 × 6 bits, dictionary of 50,
sub-pixel corners), ``solvePnPGeneric`` with IPPE_SQUARE on the four corners (OpenCV 5 has no
``estimatePoseSingleMarkers``), then the flange pose through the marker's known mounting.

Why depth: a small marker seen nearly face-on is the textbook planar-pose ambiguity. Its four
corners fit two poses, tilted either way about the line of sight, almost equally well (IPPE
returns both), and a fraction of a pixel of corner noise decides between them: tilt errors up
to 28° were measured with the corners alone (bench_perception). The aligned depth image measures the
marker's plane directly (about 1000 depth pixels on a 70 mm plate at 0.8 m), so when it is
given the pose is chosen and corrected with it:

1. the depth pixels whose points project inside the detected quad (shrunk towards its centre)
   and lie near the marker are fitted with a plane (RANSAC, then least squares on its inliers):
   the depth imager sits 59 mm beside the colour one, so past the plate's edges it sees what is
   behind, which lands inside the quad too;
2. of the two IPPE poses, the one whose marker normal agrees better with that plane is taken;
3. the corners' lines of sight are cut with the plane, and the marker's model is fitted to those
   four 3-D corners (Kabsch): depth fixes the plane's tilt and distance (better than a 40-pixel
   marker's perspective and size can), the image fixes where in the plane the corners are, so
   the rotation about the normal too (IPPE's own was 1–4° off at steep tilts).

Without depth (``depth=None``) the pose is IPPE's better-reprojecting solution, as before.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera_model import Intrinsics
from .scene import ARUCO_DICTIONARY, ToolModel, marker_corners

MIN_PLANE_POINTS = 30  # fewer depth points on the marker than this: keep the corners-only pose
QUAD_SHRINK = 0.8  # depth points are taken inside the quad scaled by this about its centre
PLANE_INLIER_M = 0.004  # depth points this near the plane count as the marker's (D455: σ ≈ 1-2 mm at 0.6-1 m)


@dataclass
class MarkerPose:
    marker_id: int
    tool: str | None  # the tool this marker is mounted on, or None for an unknown id
    T_world_flange: np.ndarray | None
    T_camera_marker: np.ndarray
    reprojection_px: float
    depth_points: int = 0  # depth points the marker's plane was fitted to (0: corners only)


@dataclass(frozen=True)
class DepthView:
    """The depth stream beside the colour image: ``depth`` [units] from a camera with ``intr``,
    and ``T_depth_color`` the colour camera's pose in the depth camera's frame."""

    depth: np.ndarray
    intr: Intrinsics
    T_depth_color: np.ndarray
    depth_scale: float


def _detector():
    import cv2

    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, ARUCO_DICTIONARY))
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.ArucoDetector(dictionary, params)


_DETECTOR = None


def detect_tools(
    color: np.ndarray, intr: Intrinsics, T_world_camera: np.ndarray, tools: dict[int, ToolModel], depth: DepthView | None = None
) -> list[MarkerPose]:
    """Every marker in an RGB image (taken by a camera with ``intr`` at ``T_world_camera``);
    with ``depth``, each pose is chosen and corrected by the marker's plane measured in depth."""
    import cv2

    global _DETECTOR
    if _DETECTOR is None:
        _DETECTOR = _detector()
    gray = cv2.cvtColor(np.ascontiguousarray(color), cv2.COLOR_RGB2GRAY)
    corners, ids, _ = _DETECTOR.detectMarkers(gray)
    found = []
    if ids is None:
        return found
    for c, marker_id in zip(corners, ids.ravel()):
        tool = tools.get(int(marker_id))
        length = tool.marker_length_m if tool else 0.07
        obj = marker_corners(length).astype(np.float64)
        img = c.reshape(4, 2).astype(np.float64)
        n, rvecs, tvecs, errs = cv2.solvePnPGeneric(obj, img, intr.K, None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
        if not n:
            continue
        poses = [_pose(r, t) for r, t in zip(rvecs, tvecs)]
        T_cm = poses[int(np.argmin(np.ravel(errs)))]
        used = 0
        if depth is not None:
            plane = marker_plane(depth, img, intr, T_cm, length)
            if plane is not None:
                normal, point, used = plane
                T_cm = max(poses, key=lambda T: float(T[:3, 2] @ normal))
                T_cm = fit_on_plane(obj, img, intr, normal, point, fallback=onto_plane(T_cm, normal, point))
        proj, _ = cv2.projectPoints(obj, cv2.Rodrigues(T_cm[:3, :3])[0], T_cm[:3, 3], intr.K, None)
        err = float(np.sqrt(np.mean(np.sum((proj.reshape(4, 2) - img) ** 2, axis=1))))
        T_wf = None if tool is None else T_world_camera @ T_cm @ np.linalg.inv(tool.T_flange_marker)
        found.append(MarkerPose(int(marker_id), tool.name if tool else None, T_wf, T_cm, err, used))
    return found


def _pose(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    import cv2

    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))[0]
    T[:3, 3] = np.ravel(tvec)
    return T


def marker_plane(
    depth: DepthView, quad_px: np.ndarray, color_intr: Intrinsics, T_color_marker: np.ndarray, length_m: float
) -> tuple[np.ndarray, np.ndarray, int] | None:
    """(unit normal towards the camera, a point on it, points used) of the marker's plane in the
    colour camera's frame, from the depth pixels that land inside the detected quad; None when
    fewer than ``MIN_PLANE_POINTS`` do."""
    T_dc = np.asarray(depth.T_depth_color, dtype=float)
    T_cd = np.linalg.inv(T_dc)
    # the depth pixels around the marker: its corners (either IPPE pose is close enough) in depth
    corners = (T_color_marker[:3, :3] @ marker_corners(length_m).T).T + T_color_marker[:3, 3]
    cd = corners @ T_dc[:3, :3].T + T_dc[:3, 3]
    if np.any(cd[:, 2] <= 0):
        return None
    di = depth.intr
    u = cd[:, 0] / cd[:, 2] * di.fx + di.cx
    v = cd[:, 1] / cd[:, 2] * di.fy + di.cy
    u0, u1 = max(0, int(np.floor(u.min())) - 3), min(di.width, int(np.ceil(u.max())) + 4)
    v0, v1 = max(0, int(np.floor(v.min())) - 3), min(di.height, int(np.ceil(v.max())) + 4)
    if u1 <= u0 or v1 <= v0:
        return None
    sub = depth.depth[v0:v1, u0:u1]
    vv, uu = np.nonzero(sub > 0)
    z = sub[vv, uu].astype(np.float64) * depth.depth_scale
    pd = np.column_stack([(uu + u0 - di.cx) / di.fx * z, (vv + v0 - di.cy) / di.fy * z, z])
    pc = pd @ T_cd[:3, :3].T + T_cd[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        px = np.column_stack([pc[:, 0] / pc[:, 2] * color_intr.fx + color_intr.cx, pc[:, 1] / pc[:, 2] * color_intr.fy + color_intr.cy])
    centre = quad_px.mean(axis=0)
    pts = pc[_inside_convex(px, centre + QUAD_SHRINK * (quad_px - centre))]
    # the depth camera sees past the plate's edges (parallax): keep points near the marker
    pts = pts[np.linalg.norm(pts - T_color_marker[:3, 3], axis=1) < 0.75 * length_m]
    if len(pts) < MIN_PLANE_POINTS:
        return None
    normal, point = _ransac_plane(pts, PLANE_INLIER_M)
    inliers = np.abs((pts - point) @ normal) < PLANE_INLIER_M
    if inliers.sum() < MIN_PLANE_POINTS:
        return None
    pts = pts[inliers]
    normal, point = _fit_plane(pts)
    if normal @ point > 0:  # face the camera (at the origin)
        normal = -normal
    return normal, point, len(pts)


def _ransac_plane(pts: np.ndarray, tol_m: float, tries: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """The plane through three of the points with the most points within ``tol_m`` (seeded:
    the same points give the same plane)."""
    rng = np.random.default_rng(0)
    tri = pts[rng.integers(0, len(pts), size=(tries, 3))]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-12
    n, p0 = n[ok] / norm[ok, None], tri[ok, 0]
    if len(n) == 0:
        return _fit_plane(pts)
    count = (np.abs((pts[None, :, :] - p0[:, None, :]) @ n[:, :, None])[..., 0] < tol_m).sum(axis=1)
    b = int(np.argmax(count))
    return n[b], p0[b]


def _fit_plane(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares plane (unit normal, centroid) of N × 3 points."""
    c = pts.mean(axis=0)
    return np.linalg.svd(pts - c, full_matrices=False)[2][2], c


def _inside_convex(p: np.ndarray, quad: np.ndarray) -> np.ndarray:
    """Whether each 2-D point of ``p`` (N × 2) is inside the convex quadrilateral ``quad`` (4 × 2,
    either winding); NaN points are outside."""
    side = []
    for i in range(4):
        a, b = quad[i], quad[(i + 1) % 4]
        side.append((b[0] - a[0]) * (p[:, 1] - a[1]) - (b[1] - a[1]) * (p[:, 0] - a[0]))
    s = np.stack(side)
    return np.all(s > 0, axis=0) | np.all(s < 0, axis=0)


def onto_plane(T_color_marker: np.ndarray, normal: np.ndarray, point: np.ndarray) -> np.ndarray:
    """The pose turned by the least rotation so its z axis is ``normal``, and its origin moved
    along its line of sight onto the plane through ``point``."""
    T = T_color_marker.copy()
    z = T[:3, 2]
    axis = np.cross(z, normal)
    s, c = np.linalg.norm(axis), float(np.clip(z @ normal, -1.0, 1.0))
    if s > 1e-12:
        k = axis / s
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        angle = np.arctan2(s, c)
        R = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)
        T[:3, :3] = R @ T[:3, :3]
    ray = T[:3, 3] / np.linalg.norm(T[:3, 3])
    denom = float(normal @ ray)
    if abs(denom) > 1e-6:
        T[:3, 3] = ray * float(normal @ point) / denom
    return T


def fit_on_plane(
    obj: np.ndarray, img: np.ndarray, intr: Intrinsics, normal: np.ndarray, point: np.ndarray, fallback: np.ndarray
) -> np.ndarray:
    """The marker pose from its corners' lines of sight cut with the measured plane: the model's
    corners ``obj`` fitted to those four 3-D points (Kabsch). Depth fixes the plane, the image
    the corners' places in it; ``fallback`` where a line of sight misses the plane."""
    rays = np.column_stack([(img[:, 0] - intr.cx) / intr.fx, (img[:, 1] - intr.cy) / intr.fy, np.ones(len(img))])
    along = rays @ normal
    if np.any(np.abs(along) < 1e-6):
        return fallback
    P = rays * (float(normal @ point) / along)[:, None]
    if np.any(P[:, 2] <= 0):
        return fallback
    qc, pc = obj.mean(axis=0), P.mean(axis=0)
    U, _, Vt = np.linalg.svd((obj - qc).T @ (P - pc))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    T = np.eye(4)
    T[:3, :3] = Vt.T @ D @ U.T
    T[:3, 3] = pc - T[:3, :3] @ qc
    return T


def pose_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(translation error [m], rotation error [rad]) between two poses."""
    dt = float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]))
    R = T_est[:3, :3].T @ T_true[:3, :3]
    return dt, float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
