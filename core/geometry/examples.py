"""The example moulds, built from their construction so that each comes with its true features.

Run ``python -m drapecell.core.geometry.examples examples/moulds`` to (re)write them: one PLY
mesh (metres) and one ``<name>.truth.json`` per mould. The truth lists every edge (kind, fillet
radius, bend, length, polyline through the middle of the fillet) and every area (kind, size, a
point well inside it), which is what feature extraction is tested against.

Every mould is open: the sheet a ply is draped on, normals towards the ply.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .construct import (
    Corner,
    Segment,
    filleted_profile,
    grid_faces,
    jittered_grid,
    mesh_from_height,
    profile_at,
    row_spacing,
    sample_profile,
)
from .mesh import Mesh

DEFAULT_SPACING_M = 0.006


@dataclass
class Example:
    """A mould mesh and what it truly has."""

    name: str
    description: str
    mesh: Mesh
    edges: list[dict] = field(default_factory=list)
    areas: list[dict] = field(default_factory=list)

    def truth(self) -> dict:
        return {
            "mould": self.name,
            "description": self.description,
            "units": "m",
            "triangles": self.mesh.n_faces,
            "edges": self.edges,
            "areas": self.areas,
        }


# ---------------------------------------------------------------------------------------------
# helpers shared by the height-field moulds
# ---------------------------------------------------------------------------------------------


def _profile_lookup(segments: list[Segment]) -> tuple[np.ndarray, np.ndarray]:
    """A fine (d, z) table of a monotonic profile, joints included, for z(d) by interpolation."""
    pts, _ = sample_profile(segments, 1e-4)
    return pts[:, 0], pts[:, 1]


def _edge_truth(kind: str, corner: Corner, polyline: np.ndarray, closed: bool) -> dict:
    pts = np.vstack([polyline, polyline[:1]]) if closed else polyline
    length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    return {
        "kind": kind,
        "radius_m": corner.radius,
        "bend_angle_deg": math.degrees(abs(corner.turn)),
        "length_m": length,
        "closed": closed,
        "polyline": np.round(polyline, 6).tolist(),
    }


def _rounded_rect(A: float, B: float, R: float, spacing: float) -> np.ndarray:
    """Points counter-clockwise on a rectangle of half sizes A × B with corner radius R."""
    R = max(R, 0.0)
    pieces = []
    # corners' centres, counter-clockwise from +x+y
    centres = [(A - R, B - R), (-(A - R), B - R), (-(A - R), -(B - R)), (A - R, -(B - R))]
    for k, (cx, cy) in enumerate(centres):
        a0 = k * math.pi / 2
        if R > 0:
            n = max(2, math.ceil(R * math.pi / 2 / spacing))
            a = a0 + np.linspace(0, math.pi / 2, n + 1)[:-1]
            pieces.append(np.c_[cx + R * np.cos(a), cy + R * np.sin(a)])
        # straight side from this corner's end to the next corner's start
        nx, ny = centres[(k + 1) % 4]
        a1 = a0 + math.pi / 2
        p = np.array([cx + R * math.cos(a1), cy + R * math.sin(a1)])
        q = np.array([nx + R * math.cos(a1), ny + R * math.sin(a1)])
        n = max(1, math.ceil(np.linalg.norm(q - p) / spacing))
        t = np.arange(n)[:, None] / n
        pieces.append(p + t * (q - p))
    return np.vstack(pieces)


def _rounded_rect_distance(xy: np.ndarray, A: float, B: float, R: float) -> np.ndarray:
    """Signed plan distance to the rounded rectangle (positive outside)."""
    q = np.abs(xy) - np.array([A - R, B - R])
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(np.maximum(q[:, 0], q[:, 1]), 0.0)
    return outside + inside - R


def _segment_area_records(segments, corners, area_of: Callable[[Segment], float], point_of, kinds) -> list[dict]:
    """One area per line segment of a profile (the pieces between its corners)."""
    out = []
    lines = [s for s in segments if s.kind == "line"]
    for seg, kind in zip(lines, kinds):
        if kind is None:
            continue
        out.append({"kind": kind, "area_m2": area_of(seg), "point": np.round(point_of(seg), 6).tolist()})
    return out


def _rows_to_points(stations_d: np.ndarray, row: Callable[[float, float], np.ndarray], spacing: float) -> np.ndarray:
    spacings = row_spacing(stations_d, spacing)
    return np.vstack([row(d, h) for d, h in zip(stations_d, spacings)])


# ---------------------------------------------------------------------------------------------
# the moulds
# ---------------------------------------------------------------------------------------------


def omega_stringer(spacing: float = DEFAULT_SPACING_M, *, conforming: bool = True, seed: int = 0) -> Example:
    """A hat stringer mould 600 mm long: two flanges, walls at 65°, a 40 mm flat top; inside
    edges filleted R 12 mm, outside edges slightly rounded R 3 mm."""
    length, width, height, top, wall_deg = 0.6, 0.3, 0.04, 0.04, 65.0
    run = height / math.tan(math.radians(wall_deg))
    y = [-width / 2, -top / 2 - run, -top / 2, top / 2, top / 2 + run, width / 2]
    z = [0.0, 0.0, height, height, 0.0, 0.0]
    r_in, r_out = 0.012, 0.003
    segments, corners = filleted_profile(list(zip(y, z)), [r_in, r_out, r_out, r_in])
    d_tab, z_tab = _profile_lookup(segments)
    if conforming:
        # a structured grid: profile stations across, even steps along
        stations, _ = sample_profile(segments, spacing)
        xs = np.linspace(0.0, length, math.ceil(length / spacing) + 1)
        gx, gy = np.meshgrid(xs, stations[:, 0], indexing="ij")
        gz = np.broadcast_to(stations[:, 1], gx.shape)
        mesh = Mesh(np.c_[gx.ravel(), gy.ravel(), gz.ravel()], grid_faces(len(xs), len(stations)), "omega_stringer")
    else:
        xy = _unstructured_rect(np.array([0.0, -width / 2]), np.array([length, width / 2]), spacing, seed)
        mesh = mesh_from_height(xy, np.interp(xy[:, 1], d_tab, z_tab), "omega_stringer")
    ex = Example("omega_stringer", omega_stringer.__doc__.split("\n\n")[0].replace("\n    ", " "), mesh)
    for c in corners:
        dz = profile_at(segments, np.array([c.s]))[0]
        line = np.array([[0.0, dz[0], dz[1]], [length, dz[0], dz[1]]])
        ex.edges.append(_edge_truth("inside" if c.turn > 0 else "outside", c, line, closed=False))
    ex.areas = _segment_area_records(
        segments,
        corners,
        lambda s: s.length * length,
        lambda s: np.array([length / 2, *(np.array(s.p0) + np.array(s.p1)) / 2]),
        ["flat"] * 5,
    )
    return ex


def tray(spacing: float = DEFAULT_SPACING_M, *, conforming: bool = True, seed: int = 0) -> Example:
    """A tray (female) mould: a 500 × 300 mm floor with R 100 mm plan corners, walls at 60° and
    60 mm deep, an 80 mm flange; the floor-to-wall inside edge filleted R 15 mm, the wall-to-flange
    outside edge sharp."""
    a, b, rc = 0.25, 0.15, 0.1
    depth, wall_deg, flange = 0.06, 60.0, 0.08
    run = depth / math.tan(math.radians(wall_deg))
    r_fillet = 0.015
    d_floor = -0.04  # the profile starts on the floor; the rest of the floor is filled inward
    segments, corners = filleted_profile([(d_floor, 0.0), (0.0, 0.0), (run, depth), (run + flange, depth)], [r_fillet, 0.0])
    d_tab, z_tab = _profile_lookup(segments)
    d_out = run + flange

    def contour(d: float, h: float) -> np.ndarray:
        return _rounded_rect(a + d, b + d, rc + d, h)

    if conforming:
        stations, _ = sample_profile(segments, spacing)
        ring = _rows_to_points(stations[:, 0], contour, spacing)
        inner = []
        d = d_floor - spacing
        while b + d > spacing / 2:
            inner.append(_rounded_rect(a + d, b + d, rc + d, spacing))
            d -= spacing
        half = a - b
        n = max(1, math.ceil(2 * half / spacing))
        inner.append(np.c_[np.linspace(-half, half, n + 1), np.zeros(n + 1)])
        xy = np.vstack([ring, *inner])
    else:
        rng = np.random.default_rng(seed)
        lo = -np.array([a + d_out, b + d_out])
        pts = jittered_grid(lo, -lo, spacing, rng)
        dist = _rounded_rect_distance(pts, a, b, rc)
        border = contour(d_out, spacing)
        xy = np.vstack([pts[dist < d_out - 0.5 * spacing], border])
    dist = _rounded_rect_distance(xy, a, b, rc)
    mesh = mesh_from_height(xy, np.interp(dist, d_tab, z_tab), "tray")
    ex = Example("tray", tray.__doc__.split("\n\n")[0].replace("\n    ", " "), mesh)
    perimeter0 = 4 * (a - rc) + 4 * (b - rc) + 2 * math.pi * rc
    for c in corners:
        dz = profile_at(segments, np.array([c.s]))[0]
        loop = _rounded_rect(a + dz[0], b + dz[0], rc + dz[0], 0.004)
        line = np.c_[loop, np.full(len(loop), dz[1])]
        ex.edges.append(_edge_truth("inside" if c.turn > 0 else "outside", c, line, closed=True))
    lines = [s for s in segments if s.kind == "line"]
    floor_d = lines[0].p1[0]  # the floor ends where the fillet starts
    A, B, R = a + floor_d, b + floor_d, rc + floor_d
    ex.areas.append({"kind": "flat", "area_m2": 4 * A * B - (4 - math.pi) * R**2, "point": [0.0, 0.0, 0.0]})
    for seg, kind in zip(lines[1:], ["single_curved", "flat"]):
        d_mid = 0.5 * (seg.p0[0] + seg.p1[0])
        z_mid = 0.5 * (seg.p0[1] + seg.p1[1])
        ex.areas.append(
            {
                "kind": kind,
                "area_m2": seg.length * (perimeter0 + 2 * math.pi * d_mid),
                "point": [0.0, b + d_mid, z_mid],
            }
        )
    return ex


def dome(spacing: float = DEFAULT_SPACING_M, *, conforming: bool = True, seed: int = 0) -> Example:
    """A dome on a 700 × 700 mm plate: a spherical cap R 200 mm rising 150 mm, joined to the plate
    by an inside fillet R 20 mm."""
    R, cap, r_f, half = 0.2, 0.15, 0.02, 0.35
    z0 = cap - R  # sphere centre height
    # fillet centre (rc, r_f), tangent to the plate and externally to the sphere
    rc = math.sqrt((R + r_f) ** 2 - (r_f - z0) ** 2)
    phi_t = math.atan2(rc, r_f - z0)  # polar angle of the tangent point on the sphere
    t_sphere = (R * math.sin(phi_t), z0 + R * math.cos(phi_t))
    a_f0 = math.atan2(t_sphere[1] - r_f, t_sphere[0] - rc)
    segments = [
        Segment("arc", (0.0, cap), t_sphere, 0.0, R * phi_t, (0.0, z0), R, math.pi / 2, math.pi / 2 - phi_t),
    ]
    fillet_len = r_f * abs(-math.pi / 2 - a_f0)
    segments.append(Segment("arc", t_sphere, (rc, 0.0), R * phi_t, fillet_len, (rc, r_f), r_f, a_f0, -math.pi / 2))
    s_plate = R * phi_t + fillet_len
    segments.append(Segment("line", (rc, 0.0), (half * math.sqrt(2), 0.0), s_plate, half * math.sqrt(2) - rc))
    d_tab, z_tab = _profile_lookup(segments)
    turn = phi_t  # the fillet turns the surface from the sphere's slope back to the plate
    if conforming:
        stations, _ = sample_profile(segments[:2], spacing)
        r_st = stations[:, 0]
        hs = row_spacing(np.r_[r_st, rc + 0.8 * spacing], spacing)[:-1]
        rings = [np.zeros((1, 2))]
        for r, h in zip(r_st[1:], hs[1:]):
            n = max(6, math.ceil(2 * math.pi * r / h))
            a = np.arange(n) * 2 * math.pi / n
            rings.append(np.c_[r * np.cos(a), r * np.sin(a)])
        rng = np.random.default_rng(seed)
        grid = jittered_grid(np.array([-half, -half]), np.array([half, half]), spacing, rng)
        grid = grid[(np.linalg.norm(grid, axis=1) > rc + 0.8 * spacing) & (np.abs(grid).max(axis=1) < half - 0.4 * spacing)]
        xy = np.vstack([*rings, grid, _square(half, spacing)])
    else:
        rng = np.random.default_rng(seed)
        grid = jittered_grid(np.array([-half, -half]), np.array([half, half]), spacing, rng)
        grid = grid[np.abs(grid).max(axis=1) < half - 0.4 * spacing]
        xy = np.vstack([grid, _square(half, spacing)])
    mesh = mesh_from_height(xy, np.interp(np.linalg.norm(xy, axis=1), d_tab, z_tab), "dome")
    ex = Example("dome", dome.__doc__.split("\n\n")[0].replace("\n    ", " "), mesh)
    s_mid = R * phi_t + fillet_len / 2
    dz = profile_at(segments, np.array([s_mid]))[0]
    a = np.linspace(0, 2 * math.pi, 360, endpoint=False)
    circle = np.c_[dz[0] * np.cos(a), dz[0] * np.sin(a), np.full_like(a, dz[1])]
    ex.edges.append(_edge_truth("inside", Corner(s_mid, r_f, turn), circle, closed=True))
    cap_height = cap - t_sphere[1]
    ex.areas.append({"kind": "double_curved", "area_m2": 2 * math.pi * R * cap_height, "point": [0.0, 0.0, cap]})
    ex.areas.append({"kind": "flat", "area_m2": (2 * half) ** 2 - math.pi * rc**2, "point": [half - 0.05, half - 0.05, 0.0]})
    return ex


def edge_panel(spacing: float = DEFAULT_SPACING_M, *, conforming: bool = True, seed: int = 0) -> Example:
    """A 1200 × 350 mm edge panel, gently double curved (radii 2.5 m along, 0.8 m across), like
    FlexDraper's proof-of-concept part."""
    lx, ly, r1, r2 = 1.2, 0.35, 2.5, 0.8

    def height(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return -(x**2) / (2 * r1) - y**2 / (2 * r2)

    if conforming:
        nx, ny = math.ceil(lx / spacing) + 1, math.ceil(ly / spacing) + 1
        gx, gy = np.meshgrid(np.linspace(-lx / 2, lx / 2, nx), np.linspace(-ly / 2, ly / 2, ny), indexing="ij")
        mesh = Mesh(np.c_[gx.ravel(), gy.ravel(), height(gx, gy).ravel()], grid_faces(nx, ny), "edge_panel")
    else:
        xy = _unstructured_rect(np.array([-lx / 2, -ly / 2]), np.array([lx / 2, ly / 2]), spacing, seed)
        mesh = mesh_from_height(xy, height(xy[:, 0], xy[:, 1]), "edge_panel")
    ex = Example("edge_panel", edge_panel.__doc__.split("\n\n")[0].replace("\n    ", " "), mesh)
    # area by integrating sqrt(1 + zx² + zy²) on a fine grid (midpoint rule)
    n = 2000
    x = (np.arange(n) + 0.5) / n * lx - lx / 2
    y = (np.arange(n) + 0.5) / n * ly - ly / 2
    gx, gy = np.meshgrid(x, y, indexing="ij")
    area = float(np.sqrt(1 + (gx / r1) ** 2 + (gy / r2) ** 2).sum() * (lx / n) * (ly / n))
    ex.areas.append({"kind": "double_curved", "area_m2": area, "point": [0.0, 0.0, 0.0]})
    return ex


def propeller_blade(spacing: float = DEFAULT_SPACING_M, *, conforming: bool = True, seed: int = 0) -> Example:
    """A propeller-blade-like sheet: span 100–600 mm, chord 250 mm, twisted from 60° at the root to
    0° at the tip, with a camber of curvature 1 /m across the chord."""
    s0, s1, chord, kappa = 0.1, 0.6, 0.25, 1.0

    def point(s: np.ndarray, c: np.ndarray) -> np.ndarray:
        phi = np.radians(60.0) * (s1 - s) / (s1 - s0)
        f = kappa * ((chord / 2) ** 2 - c**2) / 2
        return np.stack([s, c * np.cos(phi) - f * np.sin(phi), c * np.sin(phi) + f * np.cos(phi)], axis=-1)

    def sheet(ns: int, nc: int) -> Mesh:
        gs, gc = np.meshgrid(np.linspace(s0, s1, ns), np.linspace(-chord / 2, chord / 2, nc), indexing="ij")
        return Mesh(point(gs, gc).reshape(-1, 3), grid_faces(ns, nc), "propeller_blade")

    ns, nc = math.ceil((s1 - s0) / spacing) + 1, math.ceil(chord / spacing) + 1
    if conforming:
        mesh = sheet(ns, nc)
    else:
        uv = _unstructured_rect(np.array([s0, -chord / 2]), np.array([s1, chord / 2]), spacing, seed)
        from .construct import triangulate_plan

        mesh = Mesh(point(uv[:, 0], uv[:, 1]), triangulate_plan(uv), "propeller_blade")
    ex = Example("propeller_blade", propeller_blade.__doc__.split("\n\n")[0].replace("\n    ", " "), mesh)
    ex.areas.append({"kind": "double_curved", "area_m2": sheet(1001, 501).area(), "point": point(np.array(0.35), np.array(0.0)).tolist()})
    return ex


def _square(half: float, spacing: float) -> np.ndarray:
    return _rounded_rect(half, half, 0.0, spacing)


def _unstructured_rect(lo: np.ndarray, hi: np.ndarray, spacing: float, seed: int) -> np.ndarray:
    """Jittered plan points filling a rectangle, with its border sampled so the hull is exact."""
    rng = np.random.default_rng(seed)
    pts = jittered_grid(lo, hi, spacing, rng)
    margin = 0.4 * spacing
    pts = pts[((pts > lo + margin) & (pts < hi - margin)).all(axis=1)]
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    border = _rounded_rect(half[0], half[1], 0.0, spacing) + centre
    return np.vstack([pts, border])


MOULDS: dict[str, Callable[..., Example]] = {
    "omega_stringer": omega_stringer,
    "tray": tray,
    "dome": dome,
    "edge_panel": edge_panel,
    "propeller_blade": propeller_blade,
}


def add_noise(mesh: Mesh, sigma_m: float, seed: int) -> Mesh:
    """The same mesh with Gaussian vertex noise of ``sigma_m`` per coordinate (a scanned mould)."""
    rng = np.random.default_rng(seed)
    return Mesh(mesh.vertices + rng.normal(0.0, sigma_m, mesh.vertices.shape), mesh.faces.copy(), mesh.name)


def write_examples(out_dir: Path, spacing: float = DEFAULT_SPACING_M) -> list[Path]:
    """Write every example mould as ``<name>.ply`` with ``<name>.truth.json`` beside it."""
    from .mesh import save_mesh

    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, build in MOULDS.items():
        ex = build(spacing)
        path = out_dir / f"{name}.ply"
        save_mesh(ex.mesh, path)
        truth = ex.truth()
        truth["spacing_m"] = spacing
        (out_dir / f"{name}.truth.json").write_text(json.dumps(truth, indent=1) + "\n")
        written.append(path)
    return written


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out_dir", type=Path)
    parser.add_argument("--spacing-mm", type=float, default=DEFAULT_SPACING_M * 1000, help="mesh spacing [mm]")
    args = parser.parse_args(argv)
    for path in write_examples(args.out_dir, args.spacing_mm / 1000):
        print(path)


if __name__ == "__main__":
    main()
