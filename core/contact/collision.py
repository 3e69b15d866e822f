"""Tool bodies as sampled surfaces, and their distance to the mould along a motion.

A contact tool touches the mould with its working face only; everything else of it (blade
flanks, a roller's fork, a stamp's block, the holder up to the flange, the other faces of a
combined tool) must stay clear. Both are sampled as points on the tool's surface in the working
face's TCP frame (z into the surface, x along the stroke, TCP at the face's lowest point), each
with the surface area it stands for, so the contact model can integrate pressure over them and
the collision check can find the nearest body point. Sizes not in a tool spec (blade height,
fork, holder) are the plausible hand-tool sizes below.

Mould distances come from an open3d ``RaycastingScene``: the moulds are open sheets, so the
sign comes from the closest face's normal (negative: behind the surface, i.e. inside the mould).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..tools import RollerSpec, SqueegeeSpec, StampSpec, is_multi_face
from .far_field import FarField

SAMPLE_SPACING_M = 0.0015  # surface sampling of working faces (resolves a 1 mm blade tip's contact)
BODY_SPACING_M = 0.004  # sampling of the rest of the body
BLADE_HEIGHT_M = 0.035  # squeegee blade from its tip to the holder
BLADE_WORKING_HEIGHT_M = 0.003  # the blade's flanks this close to the tip are part of its working edge
FORK_GAP_M = 0.002  # roller fork arms stand this far beyond the roller's ends
FORK_ARM_HALF_M = 0.004  # half width of a fork arm around the axle
STAMP_BLOCK_HEIGHT_M = 0.03  # silicone block above the stamp's face
STAMP_RIM_M = 0.002  # rounded silicone rim of the stamp's block, counted with its face
HOLDER_HALF_M = 0.012  # square holder from the tool body to the flange
CLEARANCE_EXACT_M = 0.01  # body clearances under this are exact; larger ones are a lower bound
CLUSTER_M = 0.02  # body samples are grouped in cubes this size, each bounded by a sphere, to skip far ones
GROUP_M = 0.06  # body clusters grouped in cubes this size, for the verdict-only check of a long motion
PART_M = 0.006  # a cluster's samples grouped once more in cubes this size, for the verdict-only check near the mould
FACE_CLUSTER_M = 0.008  # working-face samples likewise, for the contact model (smaller: a face touches along a strip)


@dataclass
class ToolGeometry:
    """Surface samples of one tool, in the working face's TCP frame [m, m²]."""

    name: str
    points: np.ndarray  # N × 3
    area: np.ndarray  # N, the surface area each point stands for
    working: np.ndarray  # N bool: part of the working face (may press into the ply)

    @property
    def body(self) -> np.ndarray:
        return self.points[~self.working]

    @property
    def face(self) -> np.ndarray:
        return self.points[self.working]

    @cached_property
    def body_clusters(self) -> "BodyClusters":
        return BodyClusters.of(self.body, CLUSTER_M)

    @cached_property
    def face_clusters(self) -> "FaceClusters":
        return FaceClusters.of(self.face, FACE_CLUSTER_M)

    def moved(self, T: np.ndarray, name: str | None = None) -> "ToolGeometry":
        """The same samples expressed in another frame: ``T`` maps this TCP frame into it."""
        return ToolGeometry(name or self.name, self.points @ T[:3, :3].T + T[:3, 3], self.area.copy(), self.working.copy())


@dataclass
class BodyClusters:
    """Body samples grouped in small cubes, each with a bounding sphere: a cube whose sphere is
    farther from the mould than its radius cannot have a sample behind the surface, so the
    exact distance query is needed only for the cubes near it (usually a few around the face)."""

    points: np.ndarray  # body samples, sorted by cluster
    starts: np.ndarray  # C, first sample of each cluster in ``points``
    sizes: np.ndarray  # C
    centres: np.ndarray  # C × 3
    radii: np.ndarray  # C

    @classmethod
    def of(cls, body: np.ndarray, size: float) -> "BodyClusters":
        if len(body) == 0:
            return cls(body.reshape(0, 3), np.zeros(0, int), np.zeros(0, int), np.zeros((0, 3)), np.zeros(0))
        keys = np.floor(body / size).astype(np.int64)
        _, inverse = np.unique(keys, axis=0, return_inverse=True)
        inverse = inverse.ravel()
        order = np.argsort(inverse, kind="stable")
        points = body[order]
        sizes = np.bincount(inverse)
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        centres = np.add.reduceat(points, starts, axis=0) / sizes[:, None]
        spread = np.linalg.norm(points - np.repeat(centres, sizes, axis=0), axis=1)
        radii = np.maximum.reduceat(spread, starts)
        return cls(points, starts, sizes, centres, radii)

    @cached_property
    def parts(self) -> "ClusterParts":
        """Each cluster's samples grouped once more in PART_M cubes, each bounded by a sphere."""
        return ClusterParts.of(self, PART_M)

    @cached_property
    def probes(self) -> np.ndarray:
        """One sample per group (the nearest its centre), indices into ``points``: where a motion
        that swings the tool through the mould shows a sample inside it first."""
        group_of, centres, _ = self.groups
        if len(group_of) == 0:
            return np.zeros(0, int)
        of_point = np.repeat(group_of, self.sizes)
        gap = np.linalg.norm(self.points - centres[of_point], axis=1)
        order = np.lexsort((gap, of_point))
        first = np.searchsorted(of_point[order], np.arange(len(centres)))
        return order[first]

    @cached_property
    def groups(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The clusters grouped once more in GROUP_M cubes: (each cluster's group, group centres,
        group radii bounding their clusters' spheres), for skipping a far part of the body at once."""
        if len(self.centres) == 0:
            return np.zeros(0, int), np.zeros((0, 3)), np.zeros(0)
        _, inverse = np.unique(np.floor(self.centres / GROUP_M).astype(np.int64), axis=0, return_inverse=True)
        inverse = inverse.ravel()
        counts = np.bincount(inverse)
        centres = np.stack([np.bincount(inverse, weights=self.centres[:, k]) for k in range(3)], axis=1) / counts[:, None]
        radii = np.zeros(len(counts))
        np.maximum.at(radii, inverse, np.linalg.norm(self.centres - centres[inverse], axis=1) + self.radii)
        return inverse, centres, radii


@dataclass
class ClusterParts:
    """The samples of each body cluster in smaller cubes with bounding spheres: a free move that
    sweeps the tool near the mould brings hundreds of clusters within their radius of it, most of
    whose samples are still clear; a part whose sphere is clear of the mould (and not nearest its
    rim) needs no sample of it looked at."""

    first: np.ndarray  # C, each cluster's first part (a cluster's parts are consecutive)
    count: np.ndarray  # C, its number of parts
    centres: np.ndarray  # P × 3
    radii: np.ndarray  # P
    starts: np.ndarray  # P, each part's first entry in ``order``
    sizes: np.ndarray  # P
    order: np.ndarray  # indices into BodyClusters.points, part by part

    @classmethod
    def of(cls, clusters: BodyClusters, size: float) -> "ClusterParts":
        C = len(clusters.sizes)
        cluster_of = np.repeat(np.arange(C), clusters.sizes)
        keys = np.c_[cluster_of, np.floor(clusters.points / size).astype(np.int64)]
        if len(keys) == 0:
            empty = np.zeros(0, int)
            return cls(np.zeros(C, int), np.zeros(C, int), np.zeros((0, 3)), np.zeros(0), empty, empty, empty)
        unique, inverse = np.unique(keys, axis=0, return_inverse=True)  # sorted by cluster first
        inverse = inverse.ravel()
        order = np.argsort(inverse, kind="stable")
        sizes = np.bincount(inverse)
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        points = clusters.points[order]
        centres = np.add.reduceat(points, starts, axis=0) / sizes[:, None]
        radii = np.maximum.reduceat(np.linalg.norm(points - np.repeat(centres, sizes, axis=0), axis=1), starts)
        part_cluster = unique[:, 0]
        first = np.searchsorted(part_cluster, np.arange(C))
        return cls(first, np.bincount(part_cluster, minlength=C), centres, radii, starts, sizes, order)


def _ranges(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """``starts[i], starts[i] + 1, …, starts[i] + counts[i] - 1`` for every i, concatenated."""
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    return np.repeat(starts - offsets, counts) + np.arange(counts.sum())


@dataclass
class FaceClusters:
    """The working face's samples grouped in small cubes, each with a bounding sphere, the samples
    kept in their own order: the contact model queries only the samples of cubes whose sphere
    comes within the pressing tolerance of the mould (a stamp's or roller's face touches along a
    strip; the rest of it cannot press nor touch)."""

    of_point: np.ndarray  # N, each sample's cluster
    centres: np.ndarray  # C × 3
    radii: np.ndarray  # C

    @classmethod
    def of(cls, face: np.ndarray, size: float) -> "FaceClusters":
        if len(face) == 0:
            return cls(np.zeros(0, int), np.zeros((0, 3)), np.zeros(0))
        _, inverse = np.unique(np.floor(face / size).astype(np.int64), axis=0, return_inverse=True)
        inverse = inverse.ravel()
        counts = np.bincount(inverse)
        centres = np.stack([np.bincount(inverse, weights=face[:, k]) for k in range(3)], axis=1) / counts[:, None]
        radii = np.zeros(len(counts))
        np.maximum.at(radii, inverse, np.linalg.norm(face - centres[inverse], axis=1))
        return cls(inverse, centres, radii)


def _grid(a_len: float, b_len: float, spacing: float) -> tuple[np.ndarray, np.ndarray, float]:
    na, nb = max(int(np.ceil(a_len / spacing)), 1), max(int(np.ceil(b_len / spacing)), 1)
    a = (np.arange(na) + 0.5) / na * a_len - a_len / 2
    b = (np.arange(nb) + 0.5) / nb * b_len - b_len / 2
    A, B = np.meshgrid(a, b, indexing="ij")
    return A.ravel(), B.ravel(), (a_len / na) * (b_len / nb)


def _box(center: np.ndarray, size: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points on the six faces of an axis-aligned box, with their areas."""
    pts, areas = [], []
    for axis in range(3):
        u, v = [k for k in range(3) if k != axis]
        A, B, dA = _grid(size[u], size[v], spacing)
        for side in (-0.5, 0.5):
            p = np.zeros((A.size, 3))
            p[:, axis] = side * size[axis]
            p[:, u], p[:, v] = A, B
            pts.append(p + center)
            areas.append(np.full(A.size, dA))
    return np.vstack(pts), np.concatenate(areas)


def _holder(bottom_z: float, flange_z: float) -> tuple[np.ndarray, np.ndarray]:
    """The holder from the top of the tool body (z = bottom_z) up to the flange (z = flange_z < bottom_z)."""
    height = bottom_z - flange_z
    if height <= 1e-6:
        return np.zeros((0, 3)), np.zeros(0)
    size = np.array([2 * HOLDER_HALF_M, 2 * HOLDER_HALF_M, height])
    return _box(np.array([0.0, 0.0, flange_z + height / 2]), size, BODY_SPACING_M)


def _flange_z(spec) -> float:
    """Where the flange lies on the TCP's z axis (the holder runs up to it)."""
    T_tcp_flange = np.linalg.inv(np.asarray(spec.tcp_from_flange, dtype=float))
    return float(T_tcp_flange[2, 3])


def squeegee_geometry(spec: SqueegeeSpec) -> ToolGeometry:
    """Blade: width along y, thickness along x, a rounded tip at the TCP; its flanks near the tip work.

    Any spec with ``name``, ``blade_width_m``, ``blade_thickness_m``, ``tip_radius_m`` and
    ``tcp_from_flange`` is sampled so (a plugin's narrower blade, say)."""
    r, t, w = spec.tip_radius_m, spec.blade_thickness_m, spec.blade_width_m
    pts, areas, work = [], [], []
    # rounded tip: half-cylinder about y, of radius r, lowest at z = 0 (a blade thicker than 2r has a flat between)
    n_arc = max(int(np.ceil(np.pi * r / (SAMPLE_SPACING_M / 3))), 6)
    ang = (np.arange(n_arc) + 0.5) / n_arc * np.pi - np.pi / 2  # -90°..90° from straight down
    ys = (np.arange(max(int(np.ceil(w / SAMPLE_SPACING_M)), 1)) + 0.5) / max(int(np.ceil(w / SAMPLE_SPACING_M)), 1) * w - w / 2
    flat = max(t - 2 * r, 0.0)
    for a in ang:
        x = r * np.sin(a) + np.sign(a) * flat / 2
        z = -r + r * np.cos(a)
        pts.append(np.c_[np.full(ys.size, x), ys, np.full(ys.size, z)])
        areas.append(np.full(ys.size, (np.pi * r / n_arc) * (w / ys.size)))
        work.append(np.ones(ys.size, bool))
    # flanks from the tip up to the holder
    zs = np.arange(r + SAMPLE_SPACING_M / 2, BLADE_HEIGHT_M, SAMPLE_SPACING_M)
    for side in (-1.0, 1.0):
        Z, Y = np.meshgrid(zs, ys, indexing="ij")
        p = np.c_[np.full(Z.size, side * max(t / 2, r)), Y.ravel(), -Z.ravel()]
        pts.append(p)
        areas.append(np.full(Z.size, SAMPLE_SPACING_M * w / ys.size))
        work.append(Z.ravel() <= BLADE_WORKING_HEIGHT_M)
    hp, ha = _holder(-BLADE_HEIGHT_M, _flange_z(spec))
    return ToolGeometry(spec.name, np.vstack([*pts, hp]), np.concatenate([*areas, ha]), np.concatenate([*work, np.zeros(len(hp), bool)]))


def roller_geometry(spec: RollerSpec) -> ToolGeometry:
    """Silicone cylinder with its axis along the TCP's y (yaw π/2 puts it along an edge), held by a fork."""
    r, w = spec.radius_m, spec.width_m
    n_arc = max(int(np.ceil(2 * np.pi * r / SAMPLE_SPACING_M)), 12)
    ang = np.arange(n_arc) / n_arc * 2 * np.pi
    ys = (np.arange(max(int(np.ceil(w / SAMPLE_SPACING_M)), 1)) + 0.5) / max(int(np.ceil(w / SAMPLE_SPACING_M)), 1) * w - w / 2
    A, Y = np.meshgrid(ang, ys, indexing="ij")
    cyl = np.c_[r * np.sin(A.ravel()), Y.ravel(), -r + r * np.cos(A.ravel())]
    cyl_area = np.full(len(cyl), (2 * np.pi * r / n_arc) * (w / ys.size))
    # fork: an arm beside each end, from the axle up to a yoke above the roller
    yoke_z = -(2 * r + 0.006)
    arms = []
    for side in (-1.0, 1.0):
        y = side * (w / 2 + FORK_GAP_M)
        center = np.array([0.0, y, (-r + yoke_z) / 2])
        arms.append(_box(center, np.array([2 * FORK_ARM_HALF_M, 0.002, (-r) - yoke_z + 2 * FORK_ARM_HALF_M]), SAMPLE_SPACING_M))
    yoke = _box(np.array([0.0, 0.0, yoke_z - 0.002]), np.array([2 * FORK_ARM_HALF_M, w + 2 * FORK_GAP_M + 0.002, 0.004]), BODY_SPACING_M)
    hp, ha = _holder(yoke_z - 0.004, _flange_z(spec))
    body = [arms[0], arms[1], yoke, (hp, ha)]
    pts = np.vstack([cyl, *[b[0] for b in body]])
    areas = np.concatenate([cyl_area, *[b[1] for b in body]])
    working = np.concatenate([np.ones(len(cyl), bool), np.zeros(len(pts) - len(cyl), bool)])
    return ToolGeometry(spec.name, pts, areas, working)


def stamp_face(spec: StampSpec, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points and outward normals of the stamp's curved face at arc position ``sigma`` along x (y = 0).

    The face is a cylinder of radius ``rolloff_radius_m`` about an axis parallel to y through
    (0, 0, -R): its centre line lies at the TCP and it curves up towards the flange.
    """
    R = spec.rolloff_radius_m
    a = np.asarray(sigma, dtype=float) / R
    points = np.stack([R * np.sin(a), np.zeros_like(a), -R + R * np.cos(a)], axis=-1)
    normals = np.stack([np.sin(a), np.zeros_like(a), np.cos(a)], axis=-1)
    return points, normals


def stamp_geometry(spec: StampSpec) -> ToolGeometry:
    """Curved silicone face (length along x, the roll direction), block sides and top, holder."""
    L, W = spec.length_m, spec.width_m
    S, Y, dA = _grid(L, W, SAMPLE_SPACING_M)
    face, _ = stamp_face(spec, S)
    face[:, 1] = Y
    edge_z = float(stamp_face(spec, np.array([L / 2]))[0][0, 2])
    top_z = edge_z - STAMP_BLOCK_HEIGHT_M
    body_p, body_a = [], []
    # the block's four sides from the face's rim up to its top
    xs_end = float(stamp_face(spec, np.array([L / 2]))[0][0, 0])
    for side in (-1.0, 1.0):
        # ends (normal ±x): from the face's end line up to the top
        # (the lowest STAMP_RIM_M of the block is its rounded silicone rim: part of the face)
        Zs, Ys, dA2 = _grid(edge_z - STAMP_RIM_M - top_z, W, BODY_SPACING_M)
        body_p.append(np.c_[np.full(Zs.size, side * xs_end), Ys, (edge_z - STAMP_RIM_M + top_z) / 2 + Zs])
        body_a.append(np.full(Zs.size, dA2))
        # sides (normal ±y): above the curved face's rim
        Xs, Zs2, dA3 = _grid(2 * xs_end, edge_z - top_z + 0.0, BODY_SPACING_M)
        rim_z = -spec.rolloff_radius_m + np.sqrt(np.maximum(spec.rolloff_radius_m**2 - Xs**2, 0.0))
        frac = (Zs2 + (edge_z - top_z) / 2) / (edge_z - top_z)  # 0..1 from the top down to the rim
        z = top_z + frac * (rim_z - top_z)
        keep = z < rim_z - STAMP_RIM_M  # the rounded rim is part of the working face
        body_p.append(np.c_[Xs[keep], np.full(keep.sum(), side * W / 2), z[keep]])
        body_a.append(np.full(keep.sum(), dA3))
    Xt, Yt, dAt = _grid(2 * xs_end, W, BODY_SPACING_M)
    body_p.append(np.c_[Xt, Yt, np.full(Xt.size, top_z)])
    body_a.append(np.full(Xt.size, dAt))
    hp, ha = _holder(top_z, _flange_z(spec))
    body_p.append(hp)
    body_a.append(ha)
    body = np.vstack(body_p)
    return ToolGeometry(
        spec.name,
        np.vstack([face, body]),
        np.concatenate([np.full(len(face), dA), *body_a]),
        np.concatenate([np.ones(len(face), bool), np.zeros(len(body), bool)]),
    )


def face_geometry(spec) -> ToolGeometry:
    """The sampled geometry of one contact tool (or face), in its own TCP frame: what its spec
    samples (``ContactFace.surface_samples``)."""
    own = getattr(spec, "surface_samples", None)
    if own is None:
        raise TypeError(f"tool {getattr(spec, 'name', spec)!r} is not a contact tool face (no surface_samples())")
    return own()


def coarse(geometry: ToolGeometry, spacing: float) -> ToolGeometry:
    """One sample per ``spacing`` cube (areas summed into it): a face that is only body to the
    collision check needs no contact-model resolution, and the check's cost grows with its points."""
    keys = np.floor(geometry.points / spacing).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    area = np.bincount(inverse.ravel(), weights=geometry.area, minlength=len(first))
    return ToolGeometry(geometry.name, geometry.points[first], area, geometry.working[first])


def _coarse_body(geometry: ToolGeometry) -> ToolGeometry:
    """The working face as sampled for the contact model; the rest thinned to BODY_SPACING_M.

    The body only has to stay off the mould: over a surface curving at radius R ≥ 10 mm (the
    smallest example fillet), a flat body panel sampled every s can dip between its samples by
    s²/8R: 0.2 mm at 4 mm is the body check's resolution.
    """
    work = ToolGeometry(
        geometry.name, geometry.points[geometry.working], geometry.area[geometry.working], geometry.working[geometry.working]
    )
    body = coarse(
        ToolGeometry(
            geometry.name, geometry.points[~geometry.working], geometry.area[~geometry.working], geometry.working[~geometry.working]
        ),
        BODY_SPACING_M,
    )
    return ToolGeometry(
        geometry.name,
        np.vstack([work.points, body.points]),
        np.concatenate([work.area, body.area]),
        np.concatenate([work.working, body.working]),
    )


def tool_geometry(tool, face) -> ToolGeometry:
    """The whole tool's geometry in ``face``'s TCP frame: that face works, everything else is body.

    For a combined tool every other face (and its holder) is body, placed by the faces' flange poses.
    """
    own = _coarse_body(face_geometry(face))
    if not is_multi_face(tool):
        return own
    T_tcp_flange = np.linalg.inv(np.asarray(face.tcp_from_flange, dtype=float))
    parts = [own]
    for other in tool.faces:
        if other.name == face.name:
            continue
        g = coarse(face_geometry(other), BODY_SPACING_M)
        g = g.moved(T_tcp_flange @ np.asarray(other.tcp_from_flange, dtype=float))
        parts.append(ToolGeometry(g.name, g.points, g.area, np.zeros(len(g.points), bool)))
    return ToolGeometry(
        tool.name + ":" + face.name,
        np.vstack([p.points for p in parts]),
        np.concatenate([p.area for p in parts]),
        np.concatenate([p.working for p in parts]),
    )


def _border_by_face(faces: np.ndarray, vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per face, the end points of its edges that lie on the sheet's open border (F × 3 × 2 × 3,
    NaN where an edge is shared by two faces), and those of its corners that lie on it (F × 3 × 3,
    NaN for the others): a face can touch the rim at a corner only, and a point beyond the rim
    whose closest point is that corner is beyond the rim as much as one nearest a border edge."""
    edges = np.stack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], axis=1)  # F × 3 × 2
    key = np.sort(edges, axis=2).reshape(-1, 2)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    border = (counts[inverse.ravel()] == 1).reshape(len(faces), 3)
    ends = np.full((len(faces), 3, 2, 3), np.nan)
    ends[border] = vertices[edges[border]]
    on = np.zeros(len(vertices), bool)
    on[edges[border].ravel()] = True
    corners = np.full((len(faces), 3, 3), np.nan)
    corner = on[faces]
    corners[corner] = vertices[faces[corner]]
    return ends, corners


class MouldDistance:
    """Signed distance to an open mould sheet (negative behind it) and the closest surface points.

    The sheet is the top of the mould block: a point is behind it when its closest point is on a
    face and it lies on the face's back. A point whose closest point is on the sheet's open border
    (beyond the mould's rim) is outside: there, the sign would flip without the surface being
    crossed, and beyond the rim there is nothing to press or hit.
    """

    def __init__(self, mesh) -> None:
        import open3d as o3d

        self._o3d = o3d
        tmesh = o3d.t.geometry.TriangleMesh()
        tmesh.vertex.positions = o3d.core.Tensor(np.asarray(mesh.vertices, dtype=np.float32))
        tmesh.triangle.indices = o3d.core.Tensor(np.asarray(mesh.faces, dtype=np.int32))
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(tmesh)
        v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
        n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        self.face_normals = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-18)
        self._border_edges, self._border_corners = _border_by_face(f, v)
        self._at_border = np.isfinite(self._border_edges[:, :, 0, 0]).any(axis=1) | np.isfinite(self._border_corners[:, :, 0]).any(axis=1)
        self._bounds = (v.min(axis=0), v.max(axis=0))

    @cached_property
    def far(self) -> FarField:
        """Exact clearances kept on a grid around the mould, to show far spheres clear at once."""
        return FarField(*self._bounds, lambda p: self.query_border(p)[::3])

    def query(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(signed distance [m], closest points, closest face ids) for N × 3 points."""
        d, closest, faces, _ = self._query(points, all_borders=False)
        return d, closest, faces

    def query_border(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``query`` and, per point, whether its closest point is on the open border."""
        return self._query(points, all_borders=True)

    def _query(self, points: np.ndarray, all_borders: bool):
        p = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 3)
        ans = self.scene.compute_closest_points(self._o3d.core.Tensor(p))
        closest = ans["points"].numpy().astype(float)
        faces = ans["primitive_ids"].numpy().astype(np.int64)
        delta = np.asarray(points, dtype=float).reshape(-1, 3) - closest
        dist = np.linalg.norm(delta, axis=1)
        behind = np.einsum("ij,ij->i", delta, self.face_normals[faces]) < 0.0
        on_border = np.zeros(len(p), bool)
        at_border_face = self._at_border[faces]
        check = np.flatnonzero(at_border_face if all_borders else at_border_face & behind)
        if len(check):
            on_border[check] = self._on_border(closest[check], faces[check])
        behind &= ~on_border
        return np.where(behind, -dist, dist), closest, faces, on_border

    def under_rim(
        self, centres: np.ndarray, radii: np.ndarray, closest: np.ndarray, faces: np.ndarray, on_border: np.ndarray
    ) -> np.ndarray:
        """Which spheres nearest the open border (``query_border``'s answer for their ``centres``)
        reach behind the plane of the rim's face there: only those can hold a point under the
        sheet without crossing it. One wholly in front of that plane, beyond a flat rim (a plate's
        or flange's edge: the sheet is flat at the scale of a sphere), holds none."""
        height = np.einsum("ij,ij->i", np.asarray(centres, dtype=float) - closest, self.face_normals[faces])
        return on_border & (height <= radii)

    def _on_border(self, closest: np.ndarray, faces: np.ndarray, tol: float = 1e-6) -> np.ndarray:
        """Which closest points lie on their face's border edge or border corner."""
        e = self._border_edges[faces]  # K × 3 × 2 × 3
        a, b = e[:, :, 0], e[:, :, 1]
        ab = b - a
        t = np.clip(np.einsum("kej,kej->ke", closest[:, None] - a, ab) / np.maximum(np.einsum("kej,kej->ke", ab, ab), 1e-30), 0, 1)
        d = np.linalg.norm(a + t[..., None] * ab - closest[:, None], axis=2)
        corner = np.linalg.norm(self._border_corners[faces] - closest[:, None], axis=2)
        d = np.concatenate([d, corner], axis=1)
        return np.nanmin(np.where(np.isfinite(d), d, np.inf), axis=1) < tol

    def cast_down(self, origins: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ray hits from ``origins`` along ``direction``: (hit points (nan where none), face ids (-1))."""
        o = np.asarray(origins, dtype=np.float32).reshape(-1, 3)
        d = np.broadcast_to(np.asarray(direction, dtype=np.float32), o.shape)
        rays = self._o3d.core.Tensor(np.ascontiguousarray(np.hstack([o, d])))
        ans = self.scene.cast_rays(rays)
        t = ans["t_hit"].numpy().astype(float)
        ids = ans["primitive_ids"].numpy().astype(np.int64)
        hit = np.isfinite(t)
        pts = np.full(o.shape, np.nan)
        pts[hit] = o[hit] + t[hit, None] * d[hit]
        ids[~hit] = -1
        return pts, ids


@dataclass
class Clearance:
    """The tool body's closest approach to the mould along a motion."""

    min_distance_m: float  # smallest signed distance of any body point (negative: inside the mould)
    pose_index: int
    point: np.ndarray  # that body point, in base

    @property
    def ok(self) -> bool:
        return self.min_distance_m >= 0.0


VERDICT_PAIRS = 512  # (pose, cluster) pairs checked at a time when only the verdict is asked
VERDICT_SAMPLES = 20_000  # and samples of their parts queried at a time (the check ends at the first batch with one inside)


def body_clearance(
    geometry: ToolGeometry,
    poses: np.ndarray,
    mould: MouldDistance,
    chunk: int = 200_000,
    exact_m: float = CLEARANCE_EXACT_M,
    groups: bool = True,
) -> Clearance:
    """How close the body (not the working face) comes to the mould at TCP ``poses`` (K × 4 × 4, base).

    The body's samples are grouped in small clusters with bounding spheres. Only clusters whose
    sphere reaches the mould (or lies behind it, or reaches under its open rim, from where a sample
    can get under the sheet without crossing it: ``MouldDistance.under_rim``) are checked point by
    point; then clusters are
    checked in order of their lower bound (centre distance less radius) until none could be
    nearer than the nearest point found or ``exact_m``: the verdict is always the exhaustive
    check's, the figure too when under ``exact_m`` (a lower bound above it), at a fraction of the
    queries when most poses are far from the mould. ``exact_m = 0`` asks for the verdict only: the
    check ends at the first point found inside the mould, whose depth is then not the deepest.

    Clusters are first skipped by the group (``groups``; False: the same result, slower): a group
    of clusters whose sphere is farther than ``exact_m`` in front of the mould (and not nearest
    its rim) holds no sample behind it nor any nearer than ``exact_m``, so its clusters are looked
    at only when nothing is nearer than ``exact_m`` at all (then the figure is the smallest
    cluster bound, as without groups; asked for the verdict only, the group's bound stands).
    Clusters nearest the rim that do not reach under it are likewise checked point by point only
    then, so the figures are those of checking every cluster nearest the rim.

    Spheres far from the mould are shown clear by the mould's far field (``MouldDistance.far``)
    without a query, by the same premise as a cluster's sphere; asked for the verdict only, one
    probe sample per group is looked at first at every pose, and one inside ends the check.
    """
    clusters = geometry.body_clusters
    poses = np.asarray(poses, dtype=float)
    if len(poses) == 0 or len(clusters.points) == 0:
        return Clearance(np.inf, 0, np.zeros(3))
    C = len(clusters.sizes)
    bound = np.empty((len(poses), C))
    must = np.empty((len(poses), C), bool)
    skipped = np.zeros((len(poses), C), bool)  # clusters of groups clear of the mould: not looked at yet
    step = max(chunk // max(C, 1), 1)
    if exact_m <= 0.0:
        # the verdict only: a free move that swings the tool through the mould usually has one of
        # a few samples spread over the body inside it somewhere; those are looked at first, at
        # every pose (the far field answering for the ones far from the mould), and one inside
        # ends the check before the spheres are looked at
        found = _probe(clusters, poses, mould)
        if found is not None:
            return found
    group_of, group_centres, group_radii = clusters.groups

    relaxed = np.zeros((len(poses), C), bool)  # nearest the rim but not reaching under it: not checked yet

    def look_at(kk: np.ndarray, cc: np.ndarray) -> None:
        """Each (pose, cluster)'s lower bound, and whether it must be checked point by point (one
        nearest the rim only if it reaches under it, ``under_rim``)."""
        centres = np.einsum("kij,kj->ki", poses[kk, :3, :3], clusters.centres[cc]) + poses[kk, :3, 3]
        if exact_m <= 0.0:
            # the verdict only: a cluster the far field shows clear needs no query (whether it is
            # nearest the rim matters only to the figure of a check that asks for one)
            clear, lower = mould.far.clear(centres, clusters.radii[cc], 0.0)
            bound[kk[clear], cc[clear]] = lower[clear]
            must[kk[clear], cc[clear]] = False
            relaxed[kk[clear], cc[clear]] = False
            kk, cc, centres = kk[~clear], cc[~clear], centres[~clear]
        d_c, closest, faces, border = mould.query_border(centres)
        under = mould.under_rim(centres, clusters.radii[cc], closest, faces, border)
        bound[kk, cc] = d_c - clusters.radii[cc]
        must[kk, cc] = (d_c - clusters.radii[cc] <= 0.0) | under
        relaxed[kk, cc] = border & ~must[kk, cc]

    for start in range(0, len(poses), step):
        P = poses[start : start + step]
        rows = slice(start, start + len(P))
        if groups:
            g = np.einsum("kij,nj->kni", P[:, :3, :3], group_centres) + P[:, None, :3, 3]
            radii_g = np.tile(group_radii, len(P))
            # groups the far field shows clear by more than exact_m are skipped without a query:
            # such a group could hold no sample behind the mould nor nearer than exact_m, as one
            # whose exact bound says so (one nearest the rim is then inside a ball that holds none)
            clear, lower = mould.far.clear(g.reshape(-1, 3), radii_g, max(exact_m, 0.0))
            flat_bound, border_g = lower, np.zeros(len(clear), bool)
            if not clear.all():
                d_g, _, _, border_g[~clear] = mould.query_border(g.reshape(-1, 3)[~clear])
                flat_bound[~clear] = d_g - radii_g[~clear]
            bound_g = flat_bound.reshape(len(P), -1)
            live = ((bound_g <= max(exact_m, 0.0)) | border_g.reshape(len(P), -1))[:, group_of]
            bound[rows] = bound_g[:, group_of]
            must[rows] = False
            skipped[rows] = ~live
            kk, cc = np.nonzero(live)
            if len(kk):
                look_at(start + kk, cc)
            continue
        centres = np.einsum("kij,nj->kni", P[:, :3, :3], clusters.centres) + P[:, None, :3, 3]
        d_c, _, _, border = mould.query_border(centres.reshape(-1, 3))
        bound[rows] = d_c.reshape(len(P), C) - clusters.radii
        must[rows] = (bound[rows] <= 0.0) | border.reshape(len(P), C)
    best = (np.inf, 0, np.zeros(3))
    pairs = np.argwhere(must)
    done = must.copy()
    while True:
        if len(pairs) and exact_m <= 0.0:
            # the verdict only: the likeliest pairs first, and done at the first point inside
            pairs = pairs[np.argsort(bound[pairs[:, 0], pairs[:, 1]], kind="stable")]
            for a in range(0, len(pairs), VERDICT_PAIRS):
                best = min(best, _verdict_pairs(clusters, poses, pairs[a : a + VERDICT_PAIRS], mould, chunk), key=lambda b: b[0])
                if best[0] < 0.0:
                    return Clearance(float(best[0]), int(best[1]), best[2])
        elif len(pairs):
            best = min(best, _exact_pairs(clusters, poses, pairs, mould, chunk), key=lambda b: b[0])
        open_ = ~done & (bound < min(best[0], exact_m))
        if not open_.any():
            if best[0] > exact_m and exact_m > 0.0 and (skipped.any() or relaxed.any()):
                # nothing nearer than exact_m: the figure is then a lower bound made of what the
                # exhaustive order looks at, so the skipped groups' clusters are looked at after
                # all, and those nearest the rim checked point by point, as without the shortcuts
                if skipped.any():
                    kk, cc = np.nonzero(skipped)
                    skipped[:] = False
                    look_at(kk, cc)
                must |= relaxed
                relaxed[:] = False
                pairs = np.argwhere(must & ~done)
                done |= must
                continue
            if best[0] > exact_m:  # nothing near: the smallest bound left, at its cluster's centre
                left = np.where(done, np.inf, bound)
                k, c = np.unravel_index(int(np.argmin(left)), bound.shape)
                if left[k, c] < best[0]:
                    centre = poses[k, :3, :3] @ clusters.centres[c] + poses[k, :3, 3]
                    return Clearance(float(bound[k, c]), int(k), centre)
            return Clearance(float(best[0]), int(best[1]), best[2])
        candidates = np.argwhere(open_)
        order = np.argsort(bound[open_], kind="stable")[:2048]  # the most promising first
        pairs = candidates[order]
        done[pairs[:, 0], pairs[:, 1]] = True


def _probe(clusters: BodyClusters, poses: np.ndarray, mould: MouldDistance) -> Clearance | None:
    """The deepest of the clusters' ``probes`` at ``poses`` if one lies behind the mould, else None."""
    idx = clusters.probes
    world = (np.einsum("kij,nj->kni", poses[:, :3, :3], clusters.points[idx]) + poses[:, None, :3, 3]).reshape(-1, 3)
    clear, _ = mould.far.clear(world, np.zeros(len(world)), 0.0)
    near = np.flatnonzero(~clear)
    if len(near) == 0:
        return None
    d = mould.query(world[near])[0]
    i = int(np.argmin(d))
    if d[i] >= 0.0:
        return None
    return Clearance(float(d[i]), int(near[i] // len(idx)), world[near[i]])


def _exact_pairs(
    clusters: BodyClusters, poses: np.ndarray, pairs: np.ndarray, mould: MouldDistance, chunk: int
) -> tuple[float, int, np.ndarray]:
    """(smallest signed distance, its pose index, its body point in base) over the samples of the
    (pose, cluster) ``pairs``."""
    near_k, near_c = pairs[:, 0], pairs[:, 1]
    counts = clusters.sizes[near_c]
    idx = _ranges(clusters.starts[near_c], counts)
    k_of = np.repeat(near_k, counts)
    world = np.einsum("nij,nj->ni", poses[k_of, :3, :3], clusters.points[idx]) + poses[k_of, :3, 3]
    exact = np.empty(len(world))
    for a in range(0, len(world), chunk):
        exact[a : a + chunk] = mould.query(world[a : a + chunk])[0]
    i = int(np.argmin(exact))
    return float(exact[i]), int(k_of[i]), world[i]


def _verdict_pairs(
    clusters: BodyClusters, poses: np.ndarray, pairs: np.ndarray, mould: MouldDistance, chunk: int
) -> tuple[float, int, np.ndarray]:
    """:func:`_exact_pairs` for the verdict only: the samples of each pair's cluster looked at only
    in the parts whose sphere reaches the mould (or reaches under its rim, ``under_rim``), deepest
    part first, ``min(VERDICT_SAMPLES, chunk)`` samples at a time, until one lies behind the mould:
    the verdict is the exhaustive one's (a sample behind the mould is in a part whose sphere
    reaches it), its figure that sample's depth (not necessarily the deepest); with none, every
    such part is looked at and the figure is a lower bound: the nearest sample, or a skipped
    part's sphere."""
    parts = clusters.parts
    near_k, near_c = pairs[:, 0], pairs[:, 1]
    n = parts.count[near_c]
    part = _ranges(parts.first[near_c], n)
    k_of = np.repeat(near_k, n)
    centres = np.einsum("nij,nj->ni", poses[k_of, :3, :3], parts.centres[part]) + poses[k_of, :3, 3]
    clear, lower = mould.far.clear(centres, parts.radii[part], 0.0)
    live = np.zeros(len(part), bool)
    if not clear.all():
        near = ~clear
        d_p, closest, faces, border = mould.query_border(centres[near])
        lower[near] = d_p - parts.radii[part][near]
        live[near] = (lower[near] <= 0.0) | mould.under_rim(centres[near], parts.radii[part][near], closest, faces, border)
    best = (np.inf, 0, np.zeros(3))
    if (~live).any():
        j = int(np.argmin(np.where(live, np.inf, lower)))
        best = (float(lower[j]), int(k_of[j]), centres[j])
    if live.any():
        # the deepest parts first, a batch of samples at a time: a motion that touches the mould
        # usually shows a sample behind it in the first batch, and the verdict needs no more
        order = np.flatnonzero(live)[np.argsort(lower[live], kind="stable")]
        lp, lk = part[order], k_of[order]
        counts = parts.sizes[lp]
        ends = np.cumsum(counts)
        a = 0
        while a < len(lp):
            b = max(int(np.searchsorted(ends, (ends[a - 1] if a else 0) + min(VERDICT_SAMPLES, chunk), side="right")), a + 1)
            idx = parts.order[_ranges(parts.starts[lp[a:b]], counts[a:b])]
            k_s = np.repeat(lk[a:b], counts[a:b])
            world = np.einsum("nij,nj->ni", poses[k_s, :3, :3], clusters.points[idx]) + poses[k_s, :3, 3]
            exact = mould.query(world)[0]
            i = int(np.argmin(exact))
            if exact[i] <= best[0]:
                best = (float(exact[i]), int(k_s[i]), world[i])
            if best[0] < 0.0:
                break
            a = b
    return best
