"""Tool identity and pose from its ArUco marker: detect (OpenCV 6 × 6 bits, dictionary of 50),
then ``solvePnP`` with the marker's four corners (IPPE_SQUARE; OpenCV 5 has no
``estimatePoseSingleMarkers``), then the flange pose through the marker's known mounting."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera_model import Intrinsics
from .scene import ARUCO_DICTIONARY, ToolModel, marker_corners


@dataclass
class MarkerPose:
    marker_id: int
    tool: str | None  # the tool this marker is mounted on, or None for an unknown id
    T_world_flange: np.ndarray | None
    T_camera_marker: np.ndarray
    reprojection_px: float


def _detector():
    import cv2

    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, ARUCO_DICTIONARY))
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.ArucoDetector(dictionary, params)


_DETECTOR = None


def detect_tools(color: np.ndarray, intr: Intrinsics, T_world_camera: np.ndarray,
                 tools: dict[int, ToolModel]) -> list[MarkerPose]:
    """Every marker in an RGB image (taken by a camera with ``intr`` at ``T_world_camera``)."""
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
        ok, rvec, tvec = cv2.solvePnP(obj, img, intr.K, None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
        if not ok:
            continue
        proj, _ = cv2.projectPoints(obj, rvec, tvec, intr.K, None)
        err = float(np.sqrt(np.mean(np.sum((proj.reshape(4, 2) - img) ** 2, axis=1))))
        T_cm = np.eye(4)
        T_cm[:3, :3] = cv2.Rodrigues(rvec)[0]
        T_cm[:3, 3] = tvec.ravel()
        T_wf = None if tool is None else T_world_camera @ T_cm @ np.linalg.inv(tool.T_flange_marker)
        found.append(MarkerPose(int(marker_id), tool.name if tool else None, T_wf, T_cm, err))
    return found


def pose_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(translation error [m], rotation error [rad]) between two poses."""
    dt = float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]))
    R = T_est[:3, :3].T @ T_true[:3, :3]
    return dt, float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
