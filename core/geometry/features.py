"""Segmenting a mould into the features a draping tool is chosen for.

Outside (convex) and inside (concave) edges are bands where the surface bends tighter than
``edge_radius_max_m``: a sharp crease is one line of strongly bent mesh edges, a fillet a strip of
faces between lines of moderately bent ones. What the bands cut apart are areas, each classified
flat, single-curved or double-curved from quadric fits over ``fit_radius_m``. All lengths are
metric, so the same parameters hold at any mesh resolution.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from ..units import DEG
from .curvature import QuadricFits, ball_normals, bilateral_normals, edge_bends, quadric_fits, vertex_noise, vertex_normals
from .mesh import Mesh
from .polyline import ball_union, min_turn_radius, polyline_length, trace_polylines
from .topology import face_adjacency

EDGE_KINDS = ("outside", "inside")
AREA_KINDS = ("flat", "single_curved", "double_curved")


@dataclass(frozen=True)
class FeatureParams:
    """Thresholds of feature extraction (SI; ``*_deg`` in degrees, as a person types them)."""

    edge_radius_max_m: float = 0.05  # bends tighter than this are edges; gentler ones are curved areas
    min_dihedral_deg: float = 2.0  # a smaller bend between two faces is noise
    noise_factor: float = 5.0  # ... and so is one below this many times the median bend of the mesh
    min_step_m: float = 1e-6  # a bend lifting the surface by less than this out of the next face's plane is noise
    noise_step_factor: float = 0.5  # ... or by less than this share of the measured vertex noise
    min_edge_length_m: float = 0.03
    min_bend_deg: float = 20.0  # an edge must turn the surface by at least this
    min_area_m2: float = 0.002
    min_area_width_m: float = 0.012  # narrower strips between edge lines belong to the edge ...
    opposite_share: float = 0.3  # ... unless the lines beside them bend both ways, the lesser by this share of the greater
    flat_radius_m: float = 5.0  # a principal radius above this counts as straight
    fit_radius_m: float = 0.03  # neighbourhood of the area curvature fits (at least) ...
    fit_radius_max_m: float = 0.1  # ... growing with the area's width up to this
    max_fit_points: int = 20000  # vertices used for the area fits (a random subset beyond this)
    filter_iterations: int = 6
    filter_sigma_deg: float = 15.0
    sharp_width_faces: float = 0.25  # a band narrower than this many mean edge lengths is a sharp edge
    max_scale_m: float = 0.008  # lines are traced at most this coarse, whatever the triangles
    noise_normal_deg: float = 1.0  # normals of a noisy mesh are averaged until their noise is about this
    min_smooth_m: float = 0.001  # a ball smaller than this holds no other face: no averaging
    seed: int = 0


@dataclass
class EdgeFeature:
    """An outside or inside edge: centre line(s), length, bend, and fillet radius."""

    id: str
    kind: str  # outside | inside
    polylines: list[np.ndarray]
    length_m: float
    bend_angle_rad: float
    width_m: float  # width of the bent band (0 for a sharp edge)
    radius_m: float  # fillet radius; 0 when sharp (below what the mesh resolves)
    resolution_m: float  # the smallest fillet radius this mesh can show
    line_radius_m: float  # tightest radius of the edge's course
    faces: np.ndarray = field(repr=False)  # faces of the band (empty for a sharp edge)
    vertices: np.ndarray = field(repr=False)

    @property
    def sharp(self) -> bool:
        return self.radius_m == 0.0

    def as_dict(self) -> dict:
        return {
            "id": self.id,
            "kind": self.kind,
            "length_m": self.length_m,
            "bend_angle_deg": math.degrees(self.bend_angle_rad),
            "width_m": self.width_m,
            "radius_m": self.radius_m,
            "sharp": self.sharp,
            "resolution_m": self.resolution_m,
            "line_radius_m": None if math.isinf(self.line_radius_m) else self.line_radius_m,
            "polylines": [np.round(p, 5).tolist() for p in self.polylines],
        }


@dataclass
class AreaFeature:
    """A flat, single-curved or double-curved patch between edges."""

    id: str
    kind: str  # flat | single_curved | double_curved
    area_m2: float
    centroid: np.ndarray
    normal: np.ndarray  # of the best-fit plane, towards the ply
    axes: np.ndarray  # (2, 3) in-plane principal directions
    extent_m: tuple[float, float]  # developed length and width along the axes
    inscribed_width_m: float  # twice the largest distance inside it to its border
    max_curvature_per_m: float  # 95th percentile of the larger principal |curvature|
    min_curvature_per_m: float  # 95th percentile of the smaller one
    gaussian_integral: float  # ∫K dA [sr]
    quadrant_gaussian: tuple[float, float, float, float]  # ∫K dA over the four quadrants about the centroid
    height_range_m: float  # spread normal to the best-fit plane
    max_normal_tilt_rad: float  # 95th percentile of the angle of its normals to the plane normal
    fractions: dict[str, float]  # share of the area that is flat / single / double curved
    faces: np.ndarray = field(repr=False)

    @property
    def family(self) -> str:
        """The issue's two families: ``flat_or_single_curved`` or ``double_curved``."""
        return "double_curved" if self.kind == "double_curved" else "flat_or_single_curved"

    def as_dict(self) -> dict:
        d = {k: v for k, v in asdict(self).items() if k not in ("faces", "centroid", "normal", "axes")}
        d["centroid"] = np.round(self.centroid, 5).tolist()
        d["normal"] = np.round(self.normal, 5).tolist()
        d["axes"] = np.round(self.axes, 5).tolist()
        d["family"] = self.family
        d["min_radius_m"] = None if self.max_curvature_per_m <= 0 else 1.0 / self.max_curvature_per_m
        return d


@dataclass
class Features:
    """Everything found on one mesh; ``face_label`` is the feature index of each face (edges
    first, then areas; -1 for faces in no feature)."""

    mesh_name: str
    n_faces: int
    edges: list[EdgeFeature]
    areas: list[AreaFeature]
    face_label: np.ndarray = field(repr=False)
    mean_edge_length_m: float = 0.0
    notes: list[str] = field(default_factory=list)

    def all(self) -> list[EdgeFeature | AreaFeature]:
        return [*self.edges, *self.areas]

    def as_dict(self) -> dict:
        return {
            "mesh": self.mesh_name,
            "triangles": self.n_faces,
            "mean_edge_length_m": self.mean_edge_length_m,
            "edges": [e.as_dict() for e in self.edges],
            "areas": [a.as_dict() for a in self.areas],
            "notes": self.notes,
        }


def extract_features(mesh: Mesh, params: FeatureParams = FeatureParams()) -> Features:
    """Segment ``mesh`` (metres, normals towards the ply) into edges and areas."""
    topo = mesh.topology()
    normals, face_area = mesh.face_normals()
    nf = mesh.n_faces
    # vertex noise (a scan, a noisy decimation) tilts small faces by several degrees, as much as a
    # coarse fillet turns between two of them: the normals are then read as the mean over a ball
    # wide enough that the noise left on them is below noise_normal_deg (≈ σ / radius)
    sigma = vertex_noise(mesh, normals, face_area)
    smooth_m = min(sigma / math.tan(params.noise_normal_deg * DEG), params.max_scale_m)
    smoothed = smooth_m >= params.min_smooth_m
    plain = normals
    if smoothed:
        normals = ball_normals(mesh.vertices[mesh.faces].mean(axis=1), normals, face_area, smooth_m)
    filtered = bilateral_normals(topo, normals, face_area, params.filter_iterations, params.filter_sigma_deg * DEG)
    # the unfiltered curvature too: the filter flattens fillets, so their radius is read from it
    bends, raw_curvature = edge_bends(mesh, topo, filtered, normals)
    # the ball rounds a crease over its radius on either side, so that no single line of mesh edges
    # carries most of its turn any more: whether one does is read on the face normals as the mesh
    # has them, bilateral-filtered alone (the filter keeps a crease and drops the noise on it)
    crease_angle = None
    if smoothed:
        crease = bilateral_normals(topo, plain, face_area, params.filter_iterations, params.filter_sigma_deg * DEG)
        crease_angle = edge_bends(mesh, topo, crease)[0].angle
    edge_len = np.linalg.norm(mesh.vertices[topo.edges[:, 1]] - mesh.vertices[topo.edges[:, 0]], axis=1)
    # the length scale lines are traced and bands judged at: the mesh's edge length, but never
    # coarser than the analysis size (a CAD export's slivers span whole faces)
    h = min(float(edge_len.mean()), params.max_scale_m)
    abs_angle = np.abs(bends.angle)
    # the noise level is the typical bend over the surface that is not an edge (weighted by area, not
    # counted per mesh edge): a mesher puts many small triangles on fillets, and a median over all
    # edges would take their real bends for noise
    calm = np.abs(bends.curvature) < 1.0 / params.edge_radius_max_m
    noise = _weighted_median(abs_angle[calm], (bends.length * bends.across)[calm]) if calm.any() else 0.0
    # the floor is a bend over the scale length: a fine export turns a fillet by a fraction of a degree
    # per facet, and a floor per mesh edge would read a finely tessellated fillet as flat
    floor = params.min_dihedral_deg * DEG * np.minimum(1.0, bends.across / params.max_scale_m)
    min_edge_angle = np.maximum(floor, params.noise_factor * noise)
    # and a bend must lift the surface out of its neighbour's plane by a micrometre at least: a
    # sliver a fraction of a millimetre across turns its normal by any wobble of its vertices, so an
    # angle threshold alone reads a decimated plane's slivers as bent. On a noisy mesh, a face longer
    # than the ball the normals were averaged over keeps most of its own normal's noise (the ball
    # holds little besides itself: a sliver 2 mm wide and the part's length under 0.15 mm of noise
    # turns by degrees), so across such a face a bend must lift the surface by a share of the noise
    long_face = np.zeros(nf, dtype=bool)
    if smoothed:
        tri = mesh.vertices[mesh.faces]
        long_face = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1) > 2.0 * smooth_m
    strong = (
        (np.abs(bends.curvature) >= 1.0 / params.edge_radius_max_m)
        & (abs_angle >= min_edge_angle)
        & (abs_angle * bends.across >= params.min_step_m)
        & ((abs_angle * bends.across >= params.noise_step_factor * sigma) | ~long_face[bends.faces].any(axis=1))
    )
    is_feature_edge = np.zeros(len(topo.edges), dtype=bool)
    is_feature_edge[bends.index[strong]] = True

    # pieces of surface joined across edges that do not bend
    adjacency = face_adjacency(topo, nf, keep=~is_feature_edge)
    n_comp, comp = connected_components(adjacency, directed=False)
    comp_area = np.bincount(comp, weights=face_area, minlength=n_comp)
    border = _component_border_length(topo, comp, edge_len)
    width = 2.0 * comp_area / np.maximum(border, 1e-12)
    is_area_comp = (comp_area >= params.min_area_m2) & (width >= params.min_area_width_m)
    # a strip narrower than an area joins the bends beside it into one edge only when they turn the
    # same way (two creases of a chamfer); between an inside and an outside bend (a short drafted
    # wall, a joggle's web) it is an area, or the two would be grouped and cancel each other
    between = _opposite_bends_beside(topo, comp, n_comp, bends, strong, params.opposite_share)
    is_area_comp |= (comp_area >= params.min_area_m2) & ~is_area_comp & between
    band_face = ~is_area_comp[comp]

    # outside and inside bands are grouped apart: joined through a piece of surface too small to be
    # an area (a wall's corner that seams cut out of it), the two would cancel each other. A band
    # face goes with the sense its bent sides turn; one with no bent side joins neither
    turn = np.zeros(len(topo.edges))
    turn[bends.index[strong]] = (bends.angle * bends.length)[strong]
    face_turn = turn[topo.face_edges].sum(axis=1)
    edges: list[EdgeFeature] = []
    claimed = np.zeros(nf, dtype=bool)
    for sense in (1.0, -1.0):
        found, took = _edges(
            mesh,
            topo,
            bends,
            raw_curvature,
            strong & (bends.angle * sense > 0),
            band_face & (face_turn * sense > 0),
            face_area,
            h,
            params,
            normals,
            crease_angle,
        )
        edges += found
        claimed |= took
    # numbered as one grouping of both senses would number them (by their lowest vertex), so that
    # a mould whose bands never met keeps its edges' ids
    edges.sort(key=lambda e: int(e.vertices.min()))
    for i, e in enumerate(edges):
        e.id = f"edge-{i}"
    # a crease's faces are those its line runs through: a face with a side on the line has its
    # centroid a third of its height off it, one the line crosses closer
    _refit_bands(mesh, edges, band_face, claimed, h / 6.0 if smoothed else None)
    face_label = np.full(nf, -1, dtype=np.int64)
    for i, e in enumerate(edges):
        face_label[e.faces] = i
    area_comps = np.flatnonzero(is_area_comp)
    comp_to_area = np.full(n_comp, -1, dtype=np.int64)
    comp_to_area[area_comps] = np.arange(len(area_comps))
    area_of_face = comp_to_area[comp]
    area_of_face[claimed] = -1
    # faces of rejected bands (noise specks, short bends) and released by refits go back to the areas
    loose = (area_of_face < 0) & ~claimed
    area_of_face = _absorb(topo, area_of_face, loose)
    vnormals = vertex_normals(mesh, filtered, face_area)
    areas = _areas(mesh, topo, area_of_face, len(area_comps), filtered, face_area, vnormals, params, h)
    keep = [i for i, a in enumerate(areas) if a is not None]
    areas = [areas[i] for i in keep]
    for j, a in enumerate(areas):
        a.id = f"area-{j}"
        face_label[a.faces] = len(edges) + j
    notes = list(mesh.notes)
    if mesh.cad is not None:
        notes += _apply_cad(mesh, topo, face_area, edges, areas)
    if smooth_m >= params.min_smooth_m:
        notes.append(
            f"vertex scatter read {sigma * 1000:.2f} mm (about 0.6 of the noise σ): normals averaged over {smooth_m * 1000:.1f} mm"
        )
    notes.append(
        f"bends below {math.degrees(params.noise_factor * noise):.1f} deg between faces, or {params.min_dihedral_deg:.1f} deg "
        f"per {params.max_scale_m * 1000:.0f} mm across, read as noise"
    )
    return Features(mesh.name, nf, edges, areas, face_label, h, notes)


def _opposite_bends_beside(topo, comp: np.ndarray, n_comp: int, bends, strong: np.ndarray, share: float) -> np.ndarray:
    """Per component: whether the bent edges on its border turn both ways, the lesser sense
    carrying at least ``share`` of the turn × length the greater does."""
    fa, fb = bends.faces[strong, 0], bends.faces[strong, 1]
    turn = bends.angle[strong] * bends.length[strong]
    pos, neg = np.zeros(n_comp), np.zeros(n_comp)
    for side in (fa, fb):
        c = comp[side]
        np.add.at(pos, c, np.maximum(turn, 0.0))
        np.add.at(neg, c, np.maximum(-turn, 0.0))
    return np.minimum(pos, neg) >= share * np.maximum(np.maximum(pos, neg), 1e-300)


def _component_border_length(topo, comp: np.ndarray, edge_len: np.ndarray) -> np.ndarray:
    """Length of each component's border: mesh boundary edges and edges to other components."""
    fa, fb = topo.edge_faces[:, 0], topo.edge_faces[:, 1]
    ca = comp[fa]
    cb = np.where(fb >= 0, comp[np.maximum(fb, 0)], -1)
    cut = ca != cb
    n = int(comp.max()) + 1
    out = np.bincount(ca[cut], weights=edge_len[cut], minlength=n)
    inner = cut & (cb >= 0)
    out += np.bincount(cb[inner], weights=edge_len[inner], minlength=n)
    return out


def _edges(mesh, topo, bends, raw_curvature, strong, band_face, face_area, h, params, raw_normals, crease_angle=None):
    """Group strongly bent mesh edges and band faces into outside and inside edge features.

    Bands are grouped regardless of sign and take the sign of their net bend: in a narrow
    noisy fillet single faces can bend the wrong way, and the net sum cancels them (an outside
    and an inside fillet with no area at all between them would merge; areas separate real ones).
    """
    nv, nf = len(mesh.vertices), mesh.n_faces
    ev = topo.edges[bends.index[strong]]
    bf = np.flatnonzero(band_face)
    fv = mesh.faces[bf]
    rows = np.r_[ev[:, 0], fv[:, 0], fv[:, 1], fv[:, 2]]
    cols = np.r_[ev[:, 1], fv[:, 1], fv[:, 2], fv[:, 0]]
    edges: list[EdgeFeature] = []
    claimed = np.zeros(nf, dtype=bool)
    if len(rows) == 0:
        return edges, claimed
    g = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(nv, nv))
    _, lab = connected_components(g, directed=False)
    touched = np.zeros(nv, dtype=bool)
    touched[rows] = touched[cols] = True
    e_lab = lab[ev[:, 0]]
    f_lab = lab[fv[:, 0]]
    signed = bends.angle[strong] * bends.length[strong]
    net = np.bincount(e_lab, weights=signed, minlength=nv)
    # the total turn across a band is the sum of every bend on and beside it, with the normals as the
    # mesh has them: whatever the triangles, Σ dihedral × edge length over a fillet is its turn × its
    # length (the discrete mean-curvature integral); filtered normals wobble and would add up more
    band_of_face = np.full(nf, -1, dtype=np.int64)
    band_of_face[bf] = lab[fv[:, 0]]
    ba, bb = band_of_face[bends.faces[:, 0]], band_of_face[bends.faces[:, 1]]
    # and two rings of faces beside it: a face that straddles a tangent line can fall to the area
    # while it still carries part of the turn
    for _ in range(2):
        grow_a = (ba < 0) & (bb >= 0)
        grow_b = (bb < 0) & (ba >= 0)
        ring = band_of_face.copy()
        ring[bends.faces[grow_a, 0]] = bb[grow_a]
        ring[bends.faces[grow_b, 1]] = ba[grow_b]
        band_of_face = ring
        ba, bb = band_of_face[bends.faces[:, 0]], band_of_face[bends.faces[:, 1]]
    raw_angle = raw_curvature * bends.across
    on_band = np.maximum(ba, bb)
    both = (ba >= 0) & (bb >= 0) & (ba != bb)
    sel = (on_band >= 0) & ~both
    net_all = np.bincount(on_band[sel], weights=(raw_angle * bends.length)[sel], minlength=nv).astype(float)
    strong_lab = np.full(len(bends.index), -1, dtype=np.int64)
    strong_lab[strong] = e_lab
    # strong edges between two area faces (a sharp crease) count with the band they form
    lone = strong & (ba < 0) & (bb < 0)
    net_all += np.bincount(strong_lab[lone], weights=(raw_angle * bends.length)[lone], minlength=nv)
    peak = np.zeros(nv)
    np.maximum.at(peak, strong_lab[strong], np.abs(bends.angle[strong]))
    # the strong edges of each band, grouped: where the line of a crease is looked for
    by_lab = np.flatnonzero(strong)[np.argsort(strong_lab[strong], kind="stable")]
    lab_start = np.searchsorted(strong_lab[by_lab], np.arange(nv + 1))
    # the surface as points a scale length apart at most (large faces sampled, small ones by their
    # centroid), each with its face's normal and a share of its area: what the side bends average
    sample_pts, sample_face, sample_w = _surface_samples(mesh, face_area, max(2.0 * h, 0.004), params.seed)
    tree = cKDTree(sample_pts)
    centroids = (sample_pts, sample_face, sample_w)
    # raw bends inside each band: the radius is read from these
    raw_k = np.abs(raw_curvature)
    raw_sel = raw_k >= 1.0 / params.edge_radius_max_m
    rv = topo.edges[bends.index[raw_sel]]
    raw_in = touched[rv[:, 0]] & touched[rv[:, 1]] & (lab[rv[:, 0]] == lab[rv[:, 1]])
    raw_lab = lab[rv[raw_in, 0]]
    raw_kappa = raw_k[raw_sel][raw_in]
    # each band's vertices, faces and raw curvatures, grouped once (in index order within a band)
    # rather than looked up by a pass over the whole mesh per band: a CAD export has thousands of
    # bands, most of them single bent sliver edges
    tv = np.flatnonzero(touched)
    tv = tv[np.argsort(lab[tv], kind="stable")]
    by_face = np.argsort(f_lab, kind="stable")
    by_raw = np.argsort(raw_lab, kind="stable")
    bands = np.unique(lab[tv])
    v_start = np.searchsorted(lab[tv], np.r_[bands, nv])
    f_start = np.searchsorted(f_lab[by_face], np.r_[bands, nv])
    r_start = np.searchsorted(raw_lab[by_raw], np.r_[bands, nv])
    step = max(2.0 * h, 0.004)
    # A band whose vertices span less than half a step (the bounding box's diagonal D) is a speck:
    # every line point is a mean of band points or within D past one, a walk's second step would
    # have to advance half a step from its start (each advances a quarter along the one before),
    # and the first line's ball union covers every point, so tracing gives at most one line, at
    # most 4 D long; under the shortest edge it is dropped below anyway, so it is not traced (a CAD
    # export has thousands of these, single bent sliver edges; the result is the same)
    corner = mesh.vertices[tv]
    span = np.linalg.norm(np.maximum.reduceat(corner, v_start[:-1], axis=0) - np.minimum.reduceat(corner, v_start[:-1], axis=0), axis=1)
    speck = (span < 0.5 * step) & (4.0 * span < params.min_edge_length_m)
    for i, c in enumerate(bands):
        if speck[i]:
            continue
        verts = tv[v_start[i] : v_start[i + 1]]
        faces = bf[by_face[f_start[i] : f_start[i + 1]]]
        band_area = float(face_area[faces].sum())
        pts = mesh.vertices[verts]
        tri = mesh.vertices[mesh.faces[faces]]
        longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
        big = faces[longest > step]
        if len(big):
            # faces larger than the scale (a CAD strip the length of the part) lend sample points
            pts = np.vstack([pts, _sample_faces(mesh, big, 0.5 * h, params.seed)])
        radius = max(3.0 * h, step)
        mine = raw_kappa[by_raw[r_start[i] : r_start[i + 1]]]
        if len(mine) and len(pts) > 2:
            # a wide fillet traced at the mesh's scale gives a line along each side: trace it at
            # its own width (area over extent for a straight band, radius × a quarter turn at most)
            c0 = pts - pts.mean(axis=0)
            extent = float(np.ptp(c0 @ np.linalg.svd(c0, full_matrices=False)[2][0]))
            guess = min(band_area / max(extent, 1e-9), 0.5 * math.pi / float(np.median(mine)))
            wide = max(radius, 0.6 * guess + h)
        else:
            wide = radius
        lines = trace_polylines(pts, step, radius)
        if wide > radius:
            # traced at the mesh's scale a wide fillet can zig-zag from side to side; traced at its
            # width it can break up where the band narrows: the wider walk is kept unless it broke
            other = trace_polylines(pts, step, wide)
            if other and len(other) <= len(lines):
                lines, radius = other, wide
        length = sum(polyline_length(p) for p in lines)
        if length > 0 and band_area / length > 1.2 * radius:
            wider = trace_polylines(pts, step, 0.6 * band_area / length + h)
            wider_length = sum(polyline_length(p) for p in wider)
            # a wider walk that breaks up where the narrow one ran through is not kept
            if len(wider) <= len(lines) and wider_length >= 0.9 * length:
                lines, length = wider, wider_length
        if length < params.min_edge_length_m:
            continue
        total = float(net_all[c]) if len(faces) else float(net[c])
        if total * float(net[c]) <= 0:
            total = float(net[c])
        bend = abs(total) / length
        fitted = _circle_radius(pts, lines, h, bend) if len(mine) else 0.0
        # the strips read beside the band start past the fillet's tangent lines
        half = max(0.5 * band_area / length, 0.5 * fitted * bend)
        side = _side_bend(tree, centroids, raw_normals, lines, half, h)
        if side is not None:
            # the surface on either side, averaged over a strip beside the band, turns by this: it
            # holds under noise, where sums of single bends do not
            bend, total = abs(side), side * length
        if bend < params.min_bend_deg * DEG:
            continue
        width = band_area / length
        # one line of mesh edges carrying most of the turn is a crease, however wide the faces beside
        # it (read on the filtered normals, which keep creases and drop noise; but the filter also
        # sharpens a coarse noisy fillet into a staircase of creases, so where the band's points lie
        # on a circle whose arc spans more than two scale lengths it is a fillet whatever its steps)
        # (a circle whose chord is much wider than the band is a misfit, and says nothing)
        fits_band = 4.0 * fitted * math.sin(bend / 4.0) <= 1.5 * width + 2.0 * h
        long_arc = fits_band and fitted * bend > 2.0 * h
        if crease_angle is None:
            one_line = float(peak[c]) > 0.75 * bend
        else:
            # normals averaged over a ball spread a crease's turn over the ball's width, so its line
            # is looked for on the normals as the mesh has them: mesh edges each turning by about
            # the whole bend (a dihedral well beyond it is a sliver folded by noise, not the
            # surface's turn) along most of the edge's length
            mine_e = by_lab[lab_start[c] : lab_start[c + 1]]
            ca = np.abs(crease_angle[mine_e])
            on_line = (ca >= 0.75 * bend) & (ca <= 1.25 * bend)
            one_line = float(bends.length[mine_e][on_line].sum()) >= 0.5 * length
        sharp = width < params.sharp_width_faces * h or (one_line and not long_arc)
        if not sharp and len(mine) == 0:
            sharp = True
        radius_m = 0.0
        if not sharp:
            # the band's points lie on the fillet whatever the triangles: circles fitted across the
            # line give its radius; where they cannot (too few points across), the bends between
            # faces (1 / radius inside a fillet) and the band's width are read, the larger taken
            # (both err low); chord = 4 r sin(bend / 4) from tangent line to tangent line
            chord = 4.0 * math.sin(bend / 4.0)
            radius_m = fitted if fitted > 0 else max(float(1.0 / np.median(mine)), width / chord)
            width = radius_m * chord
        edges.append(
            EdgeFeature(
                id=f"edge-{len(edges)}",
                kind="outside" if total > 0 else "inside",
                polylines=lines,
                length_m=float(length),
                bend_angle_rad=float(bend),
                width_m=0.0 if sharp else float(width),
                radius_m=radius_m,
                resolution_m=float(h / bend),
                line_radius_m=min((min_turn_radius(p, 0.04) for p in lines), default=float("inf")),
                faces=faces,
                vertices=verts,
            )
        )
        claimed[faces] = True
    return edges, claimed


def _refit_bands(
    mesh: Mesh, edges: list[EdgeFeature], band_face: np.ndarray, claimed: np.ndarray, sharp_half_m: float | None = None
) -> None:
    """Make each fillet band the faces within half its width of its centre line.

    The bent-edge band found first is narrowed or widened by the normal filter and by faces that
    straddle a tangent line; radius and bend are robust, and they fix where the tangent lines are.
    Faces the refit releases go back to the areas, faces it takes leave them. With
    ``sharp_half_m`` [m] a sharp edge's band becomes the faces within that of its line (normals
    averaged over a ball spread a crease's turn over the ball's width, and its band with it).
    """
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    tree = cKDTree(centroids)
    for e in edges:
        if e.sharp and sharp_half_m is None:
            continue
        half = sharp_half_m if e.sharp else 0.5 * e.width_m
        pts = np.vstack([_resample(p, max(half / 4, 1e-4)) for p in e.polylines])
        faces = ball_union(tree, pts, half)
        released = e.faces[~np.isin(e.faces, faces)]
        band_face[released] = False
        claimed[released] = False
        band_face[faces] = True
        claimed[faces] = True
        e.faces = faces


def _resample(line: np.ndarray, spacing: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    if s[-1] <= 0:
        return line[:1]
    q = np.linspace(0.0, s[-1], max(2, int(math.ceil(s[-1] / spacing)) + 1))
    return np.stack([np.interp(q, s, line[:, k]) for k in range(3)], axis=1)


def _absorb(topo, area_of_face: np.ndarray, loose: np.ndarray) -> np.ndarray:
    """Give faces of rejected bands to a neighbouring area, growing across edges until none is left."""
    out = area_of_face.copy()
    out[loose] = -1
    todo = loose.copy()
    inner = topo.interior
    fa, fb = topo.edge_faces[inner, 0], topo.edge_faces[inner, 1]
    for _ in range(200):
        if not todo.any():
            break
        give = (out[fa] >= 0) & todo[fb]
        take = (out[fb] >= 0) & todo[fa]
        if not (give.any() or take.any()):
            break
        out[fb[give]] = out[fa[give]]
        out[fa[take]] = out[fb[take]]
        todo = todo & (out < 0)
    return out


def _areas(mesh, topo, area_of_face, n_areas, normals, face_area, vnormals, params, h) -> list[AreaFeature | None]:
    """Geometry and kind of each area.

    Read from the vertices, and from points spread over every face longer than the scale ``h``
    [m]: a CAD export's plane is a fan of slivers with no vertex inside it, a decimated plane a few
    large triangles, and neither has vertices enough to fit curvature to or to measure a width on.
    """
    if n_areas == 0:
        return []
    nv = len(mesh.vertices)
    f = mesh.faces
    spacing = float(np.clip(h, 0.002, 0.006))
    tri = mesh.vertices[f]
    big = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1) > spacing
    # vertex ownership: a vertex belongs to an area when all its faces do (its interior); it
    # stands for a third of its small faces, the points spread over big faces for those
    vert_area = np.zeros(nv)
    small_area = np.where(big, 0.0, face_area)
    for j in range(3):
        vert_area += np.bincount(f[:, j], weights=small_area / 3.0, minlength=nv)
    owner = np.full(nv, -1, dtype=np.int64)
    lab3 = np.repeat(area_of_face, 3)
    vmin = np.full(nv, np.iinfo(np.int64).max)
    vmax = np.full(nv, -2, dtype=np.int64)
    np.minimum.at(vmin, f.ravel(), lab3)
    np.maximum.at(vmax, f.ravel(), lab3)
    interior_v = (vmin == vmax) & (vmin >= 0)
    owner[interior_v] = vmin[interior_v]
    big_idx = np.flatnonzero(big & (area_of_face >= 0))
    if len(big_idx):
        s_pts, s_own = _sample_faces(mesh, big_idx, spacing, params.seed, with_owner=True)
        s_face = big_idx[s_own]
        s_w = face_area[s_face] / np.bincount(s_own, minlength=len(big_idx))[s_own]
    else:
        s_pts, s_face, s_w = np.zeros((0, 3)), np.zeros(0, dtype=np.int64), np.zeros(0)
    s_area = area_of_face[s_face]
    # one fit per sample point, fitted to the area's own points only
    rng = np.random.default_rng(params.seed)
    fit_idx = np.flatnonzero(owner >= 0)
    if len(fit_idx) > params.max_fit_points:
        fit_idx = np.sort(rng.choice(fit_idx, params.max_fit_points, replace=False))
    s_fit = np.arange(len(s_pts))
    if len(s_fit) > params.max_fit_points:
        s_fit = np.sort(rng.choice(s_fit, params.max_fit_points, replace=False))
    out: list[AreaFeature | None] = []
    edge_graph = _vertex_graph(mesh, topo)
    for a in range(n_areas):
        faces = np.flatnonzero(area_of_face == a)
        area = float(face_area[faces].sum())
        if area < params.min_area_m2:
            out.append(None)
            continue
        verts = np.unique(f[faces])
        mine = np.flatnonzero(s_area == a)
        pts_all = np.vstack([mesh.vertices[verts], s_pts[mine]])
        w_all = np.r_[vert_area[verts], s_w[mine]]
        centroid = (pts_all * w_all[:, None]).sum(axis=0) / w_all.sum()
        mean_n = (normals[faces] * face_area[faces, None]).sum(axis=0)
        mean_n /= np.linalg.norm(mean_n)
        rel = pts_all - centroid
        cov = (rel * w_all[:, None]).T @ rel
        evals, evecs = np.linalg.eigh(cov)
        plane_n = evecs[:, 0] * (1.0 if evecs[:, 0] @ mean_n >= 0 else -1.0)
        ax1 = evecs[:, 2]
        ax2 = np.cross(plane_n, ax1)
        u, v, wz = rel @ ax1, rel @ ax2, rel @ plane_n
        proj_area = float((face_area[faces] * np.abs(normals[faces] @ plane_n)).sum())
        stretch = math.sqrt(area / max(proj_area, 1e-12))
        extent = (float(np.ptp(u)) * stretch, float(np.ptp(v)) * stretch)
        tilt = np.arccos(np.clip(normals[faces] @ plane_n, -1.0, 1.0))
        # samples on a grid of half the fit radius, each fitted to nearby points of this area
        own = fit_idx[owner[fit_idx] == a]
        s_own = s_fit[s_area[s_fit] == a]
        fit_pts = np.vstack([mesh.vertices[own], s_pts[s_own]])
        fit_nrm = np.vstack([vnormals[own], normals[s_face[s_own]]])
        if len(fit_pts) < 12:
            fit_pts, fit_nrm = mesh.vertices[verts], vnormals[verts]
        inscribed = _inscribed_width(edge_graph, verts, faces, mesh, topo, area_of_face, a)
        if len(mine):
            # across big faces the vertex graph has no path inside the area: the straight distance
            # from the points spread over them to its border (never more than along the surface)
            inscribed = max(inscribed, _straight_width(mesh, topo, area_of_face, a, s_pts[mine], spacing))
        fit_radius = float(np.clip(0.3 * inscribed, params.fit_radius_m, params.fit_radius_max_m))
        fits = _area_fits(fit_pts, fit_nrm, fit_radius)
        tree = cKDTree(fits.points)
        _, nearest = tree.query(pts_all)
        sw = np.bincount(nearest, weights=w_all, minlength=len(fits.points))
        sw[~fits.ok] = 0.0
        total = max(float(sw.sum()), 1e-300)
        # a curvature counts only when it is above the straight threshold and clear of fit noise
        k0 = np.maximum(1.0 / params.flat_radius_m, 3.0 * fits.k_error)
        flat = fits.max_abs < k0
        double = fits.min_abs >= k0
        single = ~flat & ~double
        fractions = {
            "flat": float(sw[flat].sum() / total),
            "single_curved": float(sw[single].sum() / total),
            "double_curved": float(sw[double].sum() / total),
        }
        if fractions["double_curved"] >= 0.5:
            kind = "double_curved"
        elif fractions["flat"] >= fractions["single_curved"]:
            kind = "flat"
        else:
            kind = "single_curved"
        K = fits.gaussian
        su = (fits.points - centroid) @ ax1
        sv = (fits.points - centroid) @ ax2
        quad = tuple(
            float((K * sw)[m].sum() * area / total)
            for m in ((su >= 0) & (sv >= 0), (su < 0) & (sv >= 0), (su < 0) & (sv < 0), (su >= 0) & (sv < 0))
        )
        out.append(
            AreaFeature(
                id="",
                kind=kind,
                area_m2=area,
                centroid=centroid,
                normal=plane_n,
                axes=np.stack([ax1, ax2]),
                extent_m=extent,
                inscribed_width_m=inscribed,
                max_curvature_per_m=_weighted_quantile(fits.max_abs, sw, 0.95),
                min_curvature_per_m=_weighted_quantile(fits.min_abs, sw, 0.95),
                gaussian_integral=float((K * sw).sum() * area / total),
                quadrant_gaussian=quad,
                height_range_m=float(np.ptp(wz)),
                max_normal_tilt_rad=_weighted_quantile(tilt, face_area[faces], 0.95),
                fractions=fractions,
                faces=faces,
            )
        )
    return out


def _area_fits(points: np.ndarray, normals: np.ndarray, fit_radius: float) -> QuadricFits:
    cell = fit_radius / 2
    keys = np.floor(points / cell).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    centres = points[np.sort(first)]
    cnorm = normals[np.sort(first)]
    return quadric_fits(centres, cnorm, points, fit_radius)


def _apply_cad(mesh: Mesh, topo, face_area: np.ndarray, edges: list[EdgeFeature], areas: list[AreaFeature]) -> list[str]:
    """Replace what the triangles measured by what the B-rep says: a fillet lying on round CAD
    faces takes their radius, a bend between planes the angle of their normals, an area the exact
    area of the CAD faces it mostly covers."""
    cad = mesh.cad
    owner = cad.face_of_triangle
    n_cad = len(cad.kind)
    per_face = np.bincount(owner, weights=face_area, minlength=n_cad)
    exact = 0
    for e in edges:
        if not len(e.faces):
            continue
        w = np.bincount(owner[e.faces], weights=face_area[e.faces], minlength=n_cad)
        rounds = np.array([k == "round" for k in cad.kind]) & (cad.radius_m > 0)
        if not e.sharp and w[rounds].sum() >= 0.5 * w.sum():
            e.radius_m = float((w[rounds] * cad.radius_m[rounds]).sum() / w[rounds].sum())
            e.width_m = e.radius_m * 4.0 * math.sin(e.bend_angle_rad / 4.0)
            exact += 1
        # planes beside the band: faces sharing a vertex with it
        touch = np.zeros(len(mesh.vertices), dtype=bool)
        touch[mesh.faces[e.faces].ravel()] = True
        near = np.flatnonzero(touch[mesh.faces].any(axis=1))
        cw = np.bincount(owner[near], weights=face_area[near], minlength=n_cad)
        planes = [k for k in np.argsort(-cw) if cw[k] > 0 and cad.kind[k] == "plane"]
        if len(planes) >= 2:
            a = planes[0]
            angles = [math.acos(float(np.clip(cad.normal[a] @ cad.normal[b], -1, 1))) for b in planes[1:]]
            angles = [x for x in angles if x > math.radians(5.0)]
            if angles:
                e.bend_angle_rad = float(np.median(angles))
                if not e.sharp:
                    e.width_m = e.radius_m * 4.0 * math.sin(e.bend_angle_rad / 4.0)
    for a in areas:
        w = np.bincount(owner[a.faces], weights=face_area[a.faces], minlength=n_cad)
        # an area is the CAD faces it mostly holds (slivers of a neighbouring fillet a refit gave
        # it do not add that fillet's area)
        share = w / np.maximum(per_face, 1e-300)
        exact_area = float(cad.area_m2[share >= 0.5].sum())
        if exact_area > 0:
            a.area_m2 = exact_area
    return [f"from the B-rep: {exact} fillet radii, bends between planes and areas taken exactly"]


def _stations(lines: list[np.ndarray]):
    """(point, unit tangent) at stations along ``lines``, 20 mm apart or closer (at most about 24
    in all: two dozen are plenty for a median)."""
    spacing = max(0.02, sum(polyline_length(p) for p in lines) / 24.0)
    for line in lines:
        st = _resample(line, spacing)
        if len(st) < 2:
            continue
        for c, t in zip(st, np.gradient(st, axis=0)):
            nt = np.linalg.norm(t)
            if nt > 0:
                yield c, t / nt


def _side_bend(tree, samples, normals, lines, half_width, h) -> float | None:
    """Signed turn [rad] (convex positive) between the surface on the two sides of ``lines``: at
    stations along them, the area-weighted mean normal of the surface 2 to 12 mm beyond the band
    on each side; the median over stations (None where no station sees both sides)."""
    # a strip no wider than an area must be (12 mm): wider would reach the next edge
    g = min(h, 0.004)
    inner, outer = half_width + 0.5 * g, half_width + 3.0 * g
    out = []
    for c, t in _stations(lines):
        idx = np.asarray(tree.query_ball_point(c, outer), dtype=np.int64)
        if len(idx) < 4:
            continue
        rel = samples[0][idx] - c
        along = rel @ t
        lateral = rel - along[:, None] * t
        dist = np.linalg.norm(lateral, axis=1)
        sel = (np.abs(along) < max(2.0 * h, 0.004)) & (dist >= inner) & (dist <= outer)
        if sel.sum() < 2:
            continue
        w = samples[2][idx[sel]]
        n = normals[samples[1][idx[sel]]]
        navg = (n * w[:, None]).sum(axis=0)
        side_dir = np.cross(t, navg)
        if np.linalg.norm(side_dir) < 1e-12:
            continue
        side = lateral[sel] @ side_dir > 0
        if side.all() or not side.any():
            continue
        na = (n[side] * w[side, None]).sum(axis=0)
        nb = (n[~side] * w[~side, None]).sum(axis=0)
        pa = (lateral[sel][side] * w[side, None]).sum(axis=0) / w[side].sum()
        pb = (lateral[sel][~side] * w[~side, None]).sum(axis=0) / w[~side].sum()
        na, nb = na / np.linalg.norm(na), nb / np.linalg.norm(nb)
        ang = math.atan2(float(np.linalg.norm(np.cross(na, nb))), float(na @ nb))
        out.append(ang if float((nb - na) @ (pb - pa)) >= 0 else -ang)
    if not out:
        return None
    return float(np.median(out))


def _circle_radius(points: np.ndarray, lines: list[np.ndarray], h: float, bend: float) -> float:
    """Median radius of circles fitted to ``points`` in planes across ``lines`` (0 when no station
    has enough points spread round an arc), at stations 20 mm apart (at most about 24 of them)."""
    tree = cKDTree(points)
    radii = []
    for c, t in _stations(lines):
        idx = np.asarray(tree.query_ball_point(c, 0.1), dtype=np.int64)
        if len(idx) < 6:
            continue
        rel = points[idx] - c
        slab = np.abs(rel @ t) < max(2.0 * h, 0.004)
        rel = rel[slab]
        if len(rel) < 6:
            continue
        u = np.cross(t, [1.0, 0, 0] if abs(t[0]) < 0.9 else [0, 1.0, 0])
        u /= np.linalg.norm(u)
        w = np.cross(t, u)
        xy = np.c_[rel @ u, rel @ w]
        keep = np.ones(len(xy), dtype=bool)
        r = 0.0
        for _ in range(3):
            if keep.sum() < 6:
                r = 0.0
                break
            A = np.c_[xy[keep], np.ones(int(keep.sum()))]
            b = -(xy[keep] ** 2).sum(axis=1)
            sol, *_ = np.linalg.lstsq(A, b, rcond=None)
            centre = -0.5 * sol[:2]
            r2 = centre @ centre - sol[2]
            if r2 <= 0:
                r = 0.0
                break
            r = math.sqrt(r2)
            res = np.abs(np.linalg.norm(xy - centre, axis=1) - r)
            keep = res <= max(3.0 * float(np.median(res[keep])), 2e-4)
        if r <= 0:
            continue
        ang = np.arctan2(*(xy[keep] - centre).T[::-1])
        span = float(np.ptp(np.unwrap(np.sort(ang))))
        if span >= 0.6 * bend:
            radii.append(r)
    return float(np.median(radii)) if radii else 0.0


def _surface_samples(mesh: Mesh, face_area: np.ndarray, spacing: float, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points on the surface no farther apart than ``spacing`` along any face: the centroid of each
    face whose sides are all shorter, points spread over the others; with face index and area share."""
    tri = mesh.vertices[mesh.faces]
    longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    small = np.flatnonzero(longest <= spacing)
    big = np.flatnonzero(longest > spacing)
    pts, face, w = [tri[small].mean(axis=1)], [small], [face_area[small]]
    if len(big):
        p, owner = _sample_faces(mesh, big, spacing, seed, with_owner=True)
        counts = np.bincount(owner, minlength=len(big))
        pts.append(p)
        face.append(big[owner])
        w.append(face_area[big][owner] / counts[owner])
    return np.vstack(pts), np.concatenate(face), np.concatenate(w)


def _sample_faces(mesh: Mesh, faces: np.ndarray, spacing: float, seed: int, with_owner: bool = False):
    """Points spread over ``faces``: about one per ``spacing``², and at least one per ``spacing`` of
    each face's longest side; seeded."""
    rng = np.random.default_rng(seed)
    tri = mesh.vertices[mesh.faces[faces]]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    # a sliver gets points all along it, not only as many as its area asks for
    n = np.maximum(np.ceil(longest / spacing), np.ceil(area / (spacing * spacing))).astype(np.int64)
    n = np.minimum(n, 2000)
    owner = np.repeat(np.arange(len(faces)), n)
    r1, r2 = rng.random(len(owner)), rng.random(len(owner))
    flip = r1 + r2 > 1
    r1[flip], r2[flip] = 1 - r1[flip], 1 - r2[flip]
    t = tri[owner]
    pts = t[:, 0] + r1[:, None] * (t[:, 1] - t[:, 0]) + r2[:, None] * (t[:, 2] - t[:, 0])
    return (pts, owner) if with_owner else pts


def _weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    return _weighted_quantile(x, w, 0.5)


def _weighted_quantile(x: np.ndarray, w: np.ndarray, q: float) -> float:
    if len(x) == 0 or w.sum() <= 0:
        return 0.0
    order = np.argsort(x)
    cw = np.cumsum(w[order])
    return float(x[order][np.searchsorted(cw, q * cw[-1])])


def _vertex_graph(mesh, topo) -> sp.csr_matrix:
    e = topo.edges
    length = np.linalg.norm(mesh.vertices[e[:, 1]] - mesh.vertices[e[:, 0]], axis=1)
    n = len(mesh.vertices)
    return sp.csr_matrix((np.r_[length, length], (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n))


def _inscribed_width(graph, verts, faces, mesh, topo, area_of_face, a) -> float:
    """Twice the largest distance, along the mesh inside the area, from any point to its border."""
    fa, fb = topo.edge_faces[:, 0], topo.edge_faces[:, 1]
    in_a = area_of_face[fa] == a
    in_b = np.where(fb >= 0, area_of_face[np.maximum(fb, 0)] == a, False)
    border_edges = in_a != in_b
    border_v = np.unique(topo.edges[border_edges])
    local = np.full(len(mesh.vertices), -1, dtype=np.int64)
    local[verts] = np.arange(len(verts))
    sub = graph[verts][:, verts]
    src = local[border_v]
    src = src[src >= 0]
    if len(src) == 0:
        return float("inf")
    dist = dijkstra(sub, directed=False, indices=src, min_only=True)
    finite = dist[np.isfinite(dist)]
    return float(2.0 * finite.max()) if len(finite) else 0.0


def _straight_width(mesh, topo, area_of_face, a, points: np.ndarray, spacing: float) -> float:
    """Twice the largest straight distance from ``points`` to the border of area ``a`` (its mesh
    boundary and its edges to other labels), the border sampled ``spacing`` [m] apart."""
    fa, fb = topo.edge_faces[:, 0], topo.edge_faces[:, 1]
    in_a = area_of_face[fa] == a
    in_b = np.where(fb >= 0, area_of_face[np.maximum(fb, 0)] == a, False)
    border = topo.edges[in_a != in_b]
    if not len(border) or not len(points):
        return 0.0
    p, q = mesh.vertices[border[:, 0]], mesh.vertices[border[:, 1]]
    n = np.maximum(1, np.ceil(np.linalg.norm(q - p, axis=1) / spacing)).astype(np.int64)
    seg = np.repeat(np.arange(len(border)), n + 1)
    start = np.repeat(np.cumsum(n + 1) - (n + 1), n + 1)
    t = (np.arange(len(seg)) - start) / n[seg]
    pts = p[seg] + t[:, None] * (q[seg] - p[seg])
    d, _ = cKDTree(pts).query(points)
    return float(2.0 * d.max())
