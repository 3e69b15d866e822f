"""Surface paths: a curve on the mould becomes a smooth TCP path (step 1 of the motion pipeline, docs/architecture.md).

The input is plain numpy — points and outward surface normals in the mould frame plus the mould
pose — so that any source (an edge polyline from feature extraction, a line across an area, a
taught demonstration) can feed it. The output is geometry only: timing comes later, and the
path is sampled densely and evenly in arc length so that IK and timing see a smooth curve.

Tool frame convention (what a tool spec's ``T_flange_tcp`` must agree with): the TCP z axis
points from the flange into the surface (along the inward normal), the x axis along the stroke
direction, y = z × x. ``yaw_rad`` turns the tool about the normal (e.g. to put a roller's axis
along an edge) and ``tilt_rad`` leans it about its y axis (e.g. a squeegee's attack angle).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import make_interp_spline, make_splprep

from ..errors import PlanningError
from ..limits import APPROACH_CLEARANCE_M, PATH_SPACING_M

APPROACH, CONTACT, RETRACT = 0, 1, 2
KIND_NAMES = {APPROACH: "approach", CONTACT: "contact", RETRACT: "retract"}


@dataclass
class ToolPath:
    """N TCP poses along a stroke, in the frame the mould pose was given in (``world``).

    ``s`` is the arc length of the TCP position [m]; ``stops`` are indices where the path has
    a corner (the tool must come to rest there, e.g. between landing and stroking) and always
    include the first and last point; ``kind`` labels each point approach, contact or retract.
    """

    T: np.ndarray  # N × 4 × 4
    s: np.ndarray  # N [m], strictly increasing
    stops: np.ndarray  # sorted indices into the path, first 0 and last N-1
    kind: np.ndarray  # N ints: APPROACH, CONTACT, RETRACT

    @property
    def points(self) -> int:
        return int(self.T.shape[0])

    @property
    def positions(self) -> np.ndarray:
        return self.T[:, :3, 3]

    @property
    def length(self) -> float:
        return float(self.s[-1] - self.s[0])

    def transformed(self, T_new_old: np.ndarray) -> "ToolPath":
        """The same path expressed in another frame (e.g. the robot base: ``inv(T_world_base)``)."""
        return ToolPath(np.asarray(T_new_old) @ self.T, self.s.copy(), self.stops.copy(), self.kind.copy())


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _clean_input(points: np.ndarray, normals: np.ndarray, T_world_mould: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World-frame points and unit normals with repeated points dropped; errors name the input index."""
    points = np.asarray(points, dtype=float)
    normals = np.asarray(normals, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] < 2:
        raise PlanningError(f"a surface path needs at least 2 points as an N × 3 array, got shape {list(points.shape)}")
    if normals.shape != points.shape:
        raise PlanningError(f"normals must match points ({list(points.shape)}), got shape {list(normals.shape)}")
    bad = np.flatnonzero(~np.all(np.isfinite(points) & np.isfinite(normals), axis=1))
    if bad.size:
        raise PlanningError("surface path input is not finite", index=int(bad[0]))
    length = np.linalg.norm(normals, axis=1)
    bad = np.flatnonzero(length < 1e-9)
    if bad.size:
        raise PlanningError("surface normal has zero length", index=int(bad[0]), position=tuple(points[bad[0]]))
    R, t = T_world_mould[:3, :3], T_world_mould[:3, 3]
    points = points @ R.T + t
    normals = (normals / length[:, None]) @ R.T
    keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-9])
    points, normals = points[keep], normals[keep]
    if points.shape[0] < 2:
        raise PlanningError("a surface path needs at least 2 distinct points")
    flips = np.flatnonzero(np.einsum("ij,ij->i", normals[:-1], normals[1:]) <= 0.0)
    if flips.size:
        raise PlanningError(
            "surface normals turn by 90 degrees or more between neighbouring points (flipped normals?)",
            index=int(flips[0] + 1),
            position=tuple(points[flips[0] + 1]),
        )
    return points, normals


def _fit(points: np.ndarray, normals: np.ndarray, smoothing: float):
    """Splines p(u), n(u) over chord length u; exact through the points unless smoothing > 0.

    Positions are quintic (C4) because the stroke direction is their derivative: the joints then
    stay C3 in the orientation they follow, and their jerk along the path stays bounded. Normals
    enter the orientation directly, so cubic (C2) suffices. Fewer points lower the degree.
    """
    u = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    k_p = 5 if len(u) >= 6 else (3 if len(u) >= 4 else 1)
    k_n = 3 if len(u) >= 4 else 1
    if smoothing > 0.0 and k_p == 5:
        # make_splprep's s bounds the sum of squared distances to the input points
        spline_p, u = make_splprep(points.T, u=u, k=k_p, s=len(u) * smoothing**2)
        spline_n = make_interp_spline(u, normals, k=k_n)
        return (lambda x, nu=0: spline_p(x, nu).T), spline_n, u
    return make_interp_spline(u, points, k=k_p), make_interp_spline(u, normals, k=k_n), u


def _frames(tangent: np.ndarray, normal: np.ndarray, yaw_rad: float, tilt_rad: float, positions: np.ndarray) -> np.ndarray:
    """Tool rotations from the surface normal and stroke direction (module docstring: convention)."""
    x = tangent - np.einsum("ij,ij->i", tangent, normal)[:, None] * normal
    size = np.linalg.norm(x, axis=1)
    bad = np.flatnonzero(size < 1e-6 * np.maximum(np.linalg.norm(tangent, axis=1), 1e-12))
    if bad.size:
        raise PlanningError(
            "the stroke runs along the surface normal here, so the tool has no stroke direction",
            index=int(bad[0]),
            position=tuple(positions[bad[0]]),
        )
    x = x / size[:, None]
    z = -normal
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=2)  # columns x, y, z
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    ct, st = np.cos(tilt_rad), np.sin(tilt_rad)
    # positive yaw is counter-clockwise about the outward normal, i.e. clockwise about the tool z
    R_yaw = np.array([[cy, sy, 0.0], [-sy, cy, 0.0], [0.0, 0.0, 1.0]])
    # positive tilt turns z towards -x: the flange leads the contact point along the stroke
    R_tilt = np.array([[ct, 0.0, -st], [0.0, 1.0, 0.0], [st, 0.0, ct]])
    return R @ (R_yaw @ R_tilt)


def _straight(start: np.ndarray, end: np.ndarray, spacing: float) -> np.ndarray:
    """Evenly spaced points from ``start`` to ``end`` (both included)."""
    count = max(int(np.ceil(np.linalg.norm(end - start) / spacing - 1e-9)), 1) + 1
    return start + np.linspace(0.0, 1.0, count)[:, None] * (end - start)


def surface_path(
    points: np.ndarray,
    normals: np.ndarray,
    *,
    T_world_mould: np.ndarray | None = None,
    depth: float = 0.0,
    yaw_rad: float = 0.0,
    tilt_rad: float = 0.0,
    clearance: float = APPROACH_CLEARANCE_M,
    spacing: float = PATH_SPACING_M,
    smoothing: float = 0.0,
) -> ToolPath:
    """A smooth TCP path along a curve on the mould, with approach and retract along the normal.

    Args:
        points: N × 3 curve points on the surface, in the mould frame [m], in stroke order.
        normals: N × 3 outward surface normals at those points (any length > 0).
        T_world_mould: the mould's pose; the path comes out in the same frame (identity: mould frame).
        depth: how far the TCP is pressed into the surface along the inward normal [m].
        yaw_rad: tool rotation from "x along the stroke", counter-clockwise about the outward
            normal as seen from outside the surface (π/2 puts x across the stroke, to the left).
        tilt_rad: lean about the tool's y axis; positive puts the flange ahead of the contact
            point along the stroke (a pulled squeegee), negative behind it (pushed).
        clearance: approach and retract length along the normal [m]; 0 leaves them out.
        spacing: distance between neighbouring path points [m].
        smoothing: 0 passes exactly through the points (a quintic spline); > 0 lets the curve miss
            them by about this much RMS [m] to smooth out a jagged mesh polyline.

    Raises:
        PlanningError: with the index of the offending input or path point.
    """
    if spacing <= 0.0 or clearance < 0.0 or smoothing < 0.0:
        raise PlanningError(f"spacing must be > 0 and clearance, smoothing >= 0 (got {spacing}, {clearance}, {smoothing})")
    T_world_mould = np.eye(4) if T_world_mould is None else np.asarray(T_world_mould, dtype=float)
    points, normals = _clean_input(points, normals, T_world_mould)
    spline_p, spline_n, u = _fit(points, normals, smoothing)

    # arc length of the fitted curve on a dense grid, then even resampling in arc length
    dense_u = np.linspace(u[0], u[-1], max(20 * len(u), 200))
    dense_s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(spline_p(dense_u), axis=0), axis=1))])
    count = max(int(np.ceil(dense_s[-1] / spacing - 1e-9)), 1) + 1
    u_even = np.interp(np.linspace(0.0, dense_s[-1], count), dense_s, dense_u)
    surface = spline_p(u_even)
    tangent = spline_p(u_even, 1)
    normal = _unit(spline_n(u_even))
    contact = surface - depth * normal
    R = _frames(tangent, normal, yaw_rad, tilt_rad, surface)

    segments_p = [contact]
    segments_R = [R]
    kinds = [np.full(len(contact), CONTACT)]
    if clearance > 0.0:
        approach = _straight(contact[0] + clearance * normal[0], contact[0], spacing)[:-1]
        retract = _straight(contact[-1], contact[-1] + clearance * normal[-1], spacing)[1:]
        segments_p = [approach, contact, retract]
        segments_R = [np.repeat(R[:1], len(approach), axis=0), R, np.repeat(R[-1:], len(retract), axis=0)]
        kinds = [np.full(len(approach), APPROACH), kinds[0], np.full(len(retract), RETRACT)]
    positions = np.concatenate(segments_p)
    T = np.tile(np.eye(4), (len(positions), 1, 1))
    T[:, :3, :3] = np.concatenate(segments_R)
    T[:, :3, 3] = positions
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(positions, axis=0), axis=1))])
    kind = np.concatenate(kinds)
    stops = [0, len(positions) - 1]
    if clearance > 0.0:
        stops += [len(segments_p[0]), len(segments_p[0]) + len(contact) - 1]
    return ToolPath(T, s, np.array(sorted(set(stops))), kind)


def line_path(start: np.ndarray, end: np.ndarray, normal: np.ndarray, **options) -> ToolPath:
    """A straight stroke across a flat area from ``start`` to ``end`` with one surface normal."""
    start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    points = np.stack([start, end])
    return surface_path(points, np.stack([normal, normal]).astype(float), **options)
