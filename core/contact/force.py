"""Contact in simulation: the pressing force of a tool from its interpenetration with the mould.

The sim cobot is position-controlled and knows nothing of the tool, so contact is modelled beside
it, for any sequence of TCP poses (planned, or executed: from the joint states the arm reported).
The working face is sampled (:mod:`core.contact.collision`); each sample that lies a depth δ behind the
mould surface presses with pressure k·δ, where k [N/m³] is the face's silicone (or blade) and the
ply stack as springs in series per unit area (a Winkler layer)::

    1/k = t_silicone / E_silicone + t_ply / E_ply

and the force is the sum of k·δ·dA over the face (constants in :mod:`core.limits`). This makes a
line contact (squeegee tip, roller) stiffen as its contact strip widens and a stamp's force grow
with its rolled contact patch, as a real compliant tool's does. The same evaluation gives the mould
points the face touched within the pressing tolerance, which is what coverage counts.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .collision import MouldDistance, ToolGeometry
from ..limits import (
    COLLABORATIVE_MAX_FORCE_N,
    MAX_PRESSING_DEPTH_M,
    PLY_STACK_COMPACTION_MODULUS_PA,
    PLY_STACK_THICKNESS_M,
    PRESSING_TOLERANCE_M,
    SILICONE_LAYER_M,
    SILICONE_MODULUS_PA,
    SQUEEGEE_MODULUS_PA,
)
from .collision import BLADE_WORKING_HEIGHT_M
from .far_field import CLEAR_MARGIN_M


def series_stiffness(tool_compliance_m3_n: float) -> float:
    """Stiffness per unit area [N/m³] of a tool layer of compliance ``t / E`` [m³/N] pressing the
    ply stack (the two in series)."""
    return 1.0 / (tool_compliance_m3_n + PLY_STACK_THICKNESS_M / PLY_STACK_COMPACTION_MODULUS_PA)


def silicone_stiffness() -> float:
    """A silicone-faced tool (roller, stamp) on the ply stack [N/m³]."""
    return series_stiffness(SILICONE_LAYER_M / SILICONE_MODULUS_PA)


def blade_stiffness() -> float:
    """A blade's working edge (squeegee) on the ply stack [N/m³]."""
    return series_stiffness(BLADE_WORKING_HEIGHT_M / SQUEEGEE_MODULUS_PA)


def area_stiffness(face) -> float:
    """Pressing stiffness per unit contact area of a face on the ply stack [N/m³]: what the face's
    spec says (``ContactFace.area_stiffness_n_m3``)."""
    own = getattr(face, "area_stiffness_n_m3", None)
    if own is None:
        raise TypeError(f"tool face {getattr(face, 'name', face)!r} has no area_stiffness_n_m3(): it is not a contact face")
    return float(own())


def force_cap(face) -> float:
    """The largest pressing force a face may apply: its own limit and the collaborative cap [N]."""
    return float(min(face.limits.max_force_n, COLLABORATIVE_MAX_FORCE_N))


@dataclass
class ContactProfile:
    """Contact of the working face at each of K poses."""

    force_n: np.ndarray  # K
    penetration_m: np.ndarray  # K, deepest face sample behind the mould surface (0: not touching)
    touched: list[np.ndarray] = field(repr=False)  # per pose, the mould points within the pressing tolerance

    @property
    def peak_force_n(self) -> float:
        return float(self.force_n.max()) if self.force_n.size else 0.0

    def touched_points(self) -> np.ndarray:
        return np.vstack(self.touched) if self.touched else np.zeros((0, 3))


class PlannedTouch:
    """The mould points a stroke's planned contact presses within the pressing tolerance (N × 3),
    kept from the contact check that accepted the stroke: the coverage of a feature's strokes is
    asked for again and again while its plan is made (touch-ups, a finisher's passes, the plan's
    summary), and the contact model over every pose costs as much each time. Workers' results
    carry it; a plan file leaves it out (hundreds of kB a stroke), and a loaded plan's strokes
    compute it again when asked."""

    __slots__ = ("points",)

    def __init__(self, points: np.ndarray) -> None:
        self.points = points

    def __getstate__(self):
        return self.points

    def __setstate__(self, points) -> None:
        self.points = points


ANCHOR_EVERY = 4  # along a path, every this many poses the face's near samples are all queried


def _face_distances(geometry: ToolGeometry, P: np.ndarray, mould: MouldDistance, tolerance: float, prefilter: bool):
    """(signed distance K × N, closest mould points K × N × 3, nearest the open border K × N) of
    every working-face sample at poses ``P`` that can come within ``tolerance`` of the mould; the
    others (their cluster's sphere farther than that in front of it, or the sample seen farther
    at a neighbouring anchor pose than it has moved since) are inf, not looked at."""
    face = geometry.face
    clusters = geometry.face_clusters
    if prefilter:
        centres = np.einsum("kij,cj->kci", P[:, :3, :3], clusters.centres) + P[:, None, :3, 3]
        d_cl, _, _, border_cl = mould.query_border(centres.reshape(-1, 3))
        near_cl = (d_cl.reshape(len(P), -1) <= clusters.radii + tolerance) | border_cl.reshape(len(P), -1)
        queried = near_cl[:, clusters.of_point]  # K × N
    else:
        queried = np.ones((len(P), len(face)), bool)
    d = np.full((len(P), len(face)), np.inf)
    closest = np.zeros((len(P), len(face), 3))
    border = np.zeros((len(P), len(face)), bool)
    anchor = np.ones(len(P), bool)
    if prefilter and len(P) > 2:
        # Along a path, poses follow each other a path spacing apart: every ANCHOR_EVERY-th pose
        # (and the last) is queried first, and a sample between two anchors that one of them saw
        # farther in front of the mould (not nearest its rim) than it has moved since, plus the
        # tolerance, can neither press nor touch (distance is 1-Lipschitz, as for the clusters)
        anchor[:] = False
        anchor[::ANCHOR_EVERY] = True
        anchor[-1] = True
    kk, nn = np.nonzero(queried & anchor[:, None])
    world = np.einsum("kij,kj->ki", P[kk, :3, :3], face[nn]) + P[kk, :3, 3]
    if len(world):
        d[kk, nn], closest[kk, nn], _, border[kk, nn] = mould.query_border(world)
    if not anchor.all():
        kk, nn = np.nonzero(queried & ~anchor[:, None])
        world = np.einsum("kij,kj->ki", P[kk, :3, :3], face[nn]) + P[kk, :3, 3]
        at = np.flatnonzero(anchor)
        clear = np.zeros(len(kk), bool)
        for a in (at[np.searchsorted(at, kk) - 1], at[np.searchsorted(at, kk)]):  # the anchors before and after
            seen = np.isfinite(d[a, nn]) & ~border[a, nn]
            moved = np.linalg.norm(world - (np.einsum("kij,kj->ki", P[a, :3, :3], face[nn]) + P[a, :3, 3]), axis=1)
            clear |= seen & (d[a, nn] - moved > tolerance + CLEAR_MARGIN_M)
        kk, nn, world = kk[~clear], nn[~clear], world[~clear]
        if len(world):
            d[kk, nn], closest[kk, nn], _, border[kk, nn] = mould.query_border(world)
    return d, closest, border


def face_contact(
    geometry: ToolGeometry,
    poses: np.ndarray,
    mould: MouldDistance,
    stiffness: float,
    tolerance: float = PRESSING_TOLERANCE_M,
    chunk: int = 300_000,
    prefilter: bool = True,
) -> ContactProfile:
    """Force, penetration and touched mould points of the working face at TCP ``poses`` (K × 4 × 4, base).

    ``prefilter`` False queries every face sample of every pose near the mould (the same figures,
    slower: for the tests that check the cluster prefilter changes nothing)."""
    face = geometry.face
    area = geometry.area[geometry.working]
    poses = np.asarray(poses, dtype=float).reshape(-1, 4, 4)
    forces = np.zeros(len(poses))
    depth = np.zeros(len(poses))
    touched: list[np.ndarray] = [np.zeros((0, 3))] * len(poses)
    # a pose whose face's bounding sphere stays farther than the tolerance in front of the mould
    # touches nothing (distance is 1-Lipschitz); one nearest the open rim is checked anyway, as a
    # point can reach under the sheet there without crossing it (see MouldDistance)
    active = _active_poses(face, poses, mould, tolerance)
    # likewise per cluster of face samples: only those of clusters whose sphere comes within the
    # tolerance (or nearest the rim) are queried; the others are farther than the tolerance in
    # front of the mould, so they neither press nor touch (the same figures as querying them all)
    step = max(chunk // max(len(face), 1), 1)
    for start in range(0, len(active), step):
        ks = active[start : start + step]
        d, closest, _ = _face_distances(geometry, poses[ks], mould, tolerance, prefilter)
        pen = np.maximum(-d, 0.0)
        forces[ks] = stiffness * (pen * area).sum(axis=1)
        depth[ks] = pen.max(axis=1)
        near = d <= tolerance
        for j, k in enumerate(ks):
            touched[k] = closest[j][near[j]]
    return ContactProfile(forces, depth, touched)


def _active_poses(face: np.ndarray, poses: np.ndarray, mould: MouldDistance, tolerance: float) -> np.ndarray:
    """The poses at which the face's bounding sphere comes within ``tolerance`` of the mould (or nearest its rim)."""
    centre = 0.5 * (face.min(axis=0) + face.max(axis=0))
    radius = float(np.linalg.norm(face - centre, axis=1).max()) if len(face) else 0.0
    d_c, _, _, border = mould.query_border(np.einsum("kij,j->ki", poses[:, :3, :3], centre) + poses[:, :3, 3])
    return np.flatnonzero((d_c <= radius + tolerance) | border)


class PressedFace:
    """The working face at fixed TCP poses, each pressed along its own unit ``directions`` by
    depths that change from call to call (the search for the depth of a force, a path's depth
    regulated point by point): each call's forces are :func:`face_contact`'s at those depths.

    Between calls a sample moves by exactly the change of its pose's depth, and distance is
    1-Lipschitz, so a sample whose last distance in front of the mould (not nearest its rim)
    exceeds that change cannot press: only the samples that can are queried again. A search
    that closes in on a depth queries the pressing strip only."""

    def __init__(
        self,
        geometry: ToolGeometry,
        poses: np.ndarray,
        directions: np.ndarray,
        mould: MouldDistance,
        stiffness: float,
        tolerance: float = PRESSING_TOLERANCE_M,
    ) -> None:
        self.geometry, self.mould, self.stiffness, self.tolerance = geometry, mould, stiffness, tolerance
        self.poses = np.asarray(poses, dtype=float).reshape(-1, 4, 4)
        self.directions = np.broadcast_to(np.array(directions, dtype=float), (len(self.poses), 3))
        self._d: np.ndarray | None = None  # K × N: each sample's distance when last looked at (a lower bound for those not)
        self._at = np.zeros((len(self.poses), len(geometry.face)))  # the depth it was looked at
        self._rim = np.zeros((len(self.poses), len(geometry.face)), bool)  # it was nearest the open rim

    def forces(self, depths: np.ndarray) -> np.ndarray:
        """The pressing force [N] at each pose pressed ``depths`` [m] along its direction."""
        depths = np.broadcast_to(np.asarray(depths, dtype=float), (len(self.poses),))
        T = self.poses.copy()
        T[:, :3, 3] += depths[:, None] * self.directions
        face, area = self.geometry.face, self.geometry.area[self.geometry.working]
        if self._d is None:
            d = np.full((len(T), len(face)), np.inf)
            rim = np.zeros(d.shape, bool)
            active = _active_poses(face, T, self.mould, self.tolerance)
            if len(active):
                d[active], _, rim[active] = _face_distances(self.geometry, T[active], self.mould, self.tolerance, True)
            # a sample not looked at is farther than the tolerance in front of the mould
            self._d, self._rim = np.where(np.isfinite(d), d, self.tolerance), rim
            self._at[:] = depths[:, None]
            pen = np.maximum(-d, 0.0)
            return self.stiffness * (pen * area).sum(axis=1)
        may_press = (self._d - np.abs(depths[:, None] - self._at) <= CLEAR_MARGIN_M) | self._rim
        kk, nn = np.nonzero(may_press)
        pen = np.zeros((len(T), len(face)))
        if len(kk):
            world = np.einsum("kij,kj->ki", T[kk, :3, :3], face[nn]) + T[kk, :3, 3]
            d, _, _, rim = self.mould.query_border(world)
            self._d[kk, nn], self._at[kk, nn], self._rim[kk, nn] = d, depths[kk], rim
            pen[kk, nn] = np.maximum(-d, 0.0)
        return self.stiffness * (pen * area).sum(axis=1)


def depth_for_force(
    geometry: ToolGeometry,
    pose_at_surface: np.ndarray,
    pressing_direction: np.ndarray,
    mould: MouldDistance,
    stiffness: float,
    force_n: float,
    max_depth: float = MAX_PRESSING_DEPTH_M,
) -> float:
    """How far to press the face along ``pressing_direction`` (unit, into the mould) for ``force_n``.

    ``pose_at_surface`` is the TCP pose with the face just touching (depth 0). The force grows
    monotonically with depth, so bisection finds it to 1 µm. Raises ValueError when even
    ``max_depth`` gives less than ``force_n`` (the face does not reach the mould there).
    """
    pressed = PressedFace(geometry, np.asarray(pose_at_surface, dtype=float)[None], pressing_direction, mould, stiffness)

    def force(depth: float) -> float:
        return float(pressed.forces(np.array([depth]))[0])

    if force(max_depth) < force_n:
        raise ValueError(f"pressing {max_depth * 1000:.1f} mm deep gives only {force(max_depth):.1f} N of the {force_n:.1f} N asked for")
    lo, hi = 0.0, max_depth
    while hi - lo > 1e-6:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if force(mid) < force_n else (lo, mid)
    return hi
