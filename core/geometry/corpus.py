"""A corpus of parametric moulds with their true features, in the tessellations CAD exports have.

Feature extraction must give the same features whatever mesh a mould arrives as. This corpus is
how that is measured: every mould is built once as a B-rep (OpenCASCADE, through gmsh) from
parameters drawn from a seed, and its true features (edge kind, fillet radius, bend, length,
centre line; area kind, size) are computed from the same parameters, not from any mesh. Each
mould is then written

- ``uniform``: near-uniform triangles at the analysis size (fillets refined by curvature),
- ``cad``: as CAD systems write STL — every face tessellated on its own by angular deflection
  only (planar faces from their boundary alone: long slivers and fans, no interior vertices;
  fillets as strips of facets), seam vertices duplicated, T-junctions along seams,
- ``decimated``: a fine mesh decimated to a quarter by quadric error and given scan-like noise,
- ``step``: the B-rep itself, as STEP.

Families: hat, omega, Z, C, L (inside and outside), joggle step (open straight edges); drafted
trays (pockets) and bosses (closed edge loops); spherical shells (double-curved). Lengths in
metres throughout.

``python -m drapecell.core.geometry.corpus OUT`` writes the whole corpus (about 230 files).
"""

from __future__ import annotations

import argparse
import ctypes
import json
import math
import signal
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .construct import Segment, filleted_profile, profile_at
from .mesh import Mesh
from .topology import orient_faces

STYLES = ("uniform", "cad", "decimated")
ANALYSIS_SIZE_M = 0.006  # the near-uniform edge length; also what STEP import meshes at
CAD_DEFLECTION_RAD = 0.2  # the angular deflection of a CAD "fine" STL export
NOISE_SIGMA_M = 1.5e-4
MIN_FLAT_M = 0.025


@dataclass
class CorpusMould:
    """One mould: how to build its B-rep, and its truth."""

    name: str
    family: str
    description: str
    params: dict
    edges: list[dict] = field(default_factory=list)
    areas: list[dict] = field(default_factory=list)

    def truth(self) -> dict:
        return {
            "mould": self.name,
            "family": self.family,
            "description": self.description,
            "units": "m",
            "params": self.params,
            "edges": self.edges,
            "areas": self.areas,
        }


# ---------------------------------------------------------------------------------------------
# gmsh session
# ---------------------------------------------------------------------------------------------


SIGACTION_BYTES = 512  # room for the C library's struct sigaction (152 bytes on x86-64 Linux)


def _signal_dispositions() -> dict[int, bytes]:
    """The operating system's disposition of every signal (the C library's ``struct sigaction``,
    kept as raw bytes), so it can be set back exactly, from any thread."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        sigaction = libc.sigaction
    except (OSError, AttributeError):  # no C library to ask (not a POSIX system)
        return {}
    saved = {}
    for number in signal.valid_signals():
        buffer = ctypes.create_string_buffer(SIGACTION_BYTES)
        if sigaction(int(number), None, buffer) == 0:
            saved[int(number)] = buffer.raw
    return saved


def _set_signal_dispositions(saved: dict[int, bytes]) -> None:
    """Put back what :func:`_signal_dispositions` saw.

    gmsh's library sets SIGINT, SIGTERM and SIGPIPE to their defaults when it initialises, behind
    Python's back (Python still reports its own handlers): after a CAD mould was read, a SIGTERM
    killed the runtime without its shutdown (drivers left running, the arm not stopped) and a write
    to a closed pipe killed the process instead of raising BrokenPipeError.
    """
    if not saved:
        return
    sigaction = ctypes.CDLL(None, use_errno=True).sigaction
    for number, raw in saved.items():
        sigaction(number, ctypes.create_string_buffer(raw, SIGACTION_BYTES), None)


@contextmanager
def gmsh_session():
    """gmsh is one global state per process: initialise, quiet, and always finalise — and leave
    the process's signal handling as it was (see :func:`_set_signal_dispositions`)."""
    import gmsh

    dispositions = _signal_dispositions()
    gmsh.initialize(readConfigFiles=False, interruptible=False)
    _set_signal_dispositions(dispositions)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.Verbosity", 0)
        yield gmsh
    finally:
        gmsh.finalize()
        _set_signal_dispositions(dispositions)


# ---------------------------------------------------------------------------------------------
# the families
# ---------------------------------------------------------------------------------------------


def _profile_mould(
    name: str, family: str, corners: list[tuple[float, float]], radii: list[float], length: float, description: str
) -> CorpusMould:
    """A profile in the (x, z) plane extruded along +y; traversed so that the drape side's normal is
    the profile tangent turned +90° (up on a floor run in +x)."""
    segments, built = filleted_profile(corners, radii)
    m = CorpusMould(name, family, description, {"kind": "profile", "corners": corners, "radii": radii, "length": length})
    for c in built:
        d, z = profile_at(segments, np.array([c.s]))[0]
        line = np.array([[d, 0.0, z], [d, length, z]])
        m.edges.append(_edge(("inside" if c.turn > 0 else "outside"), c.radius, abs(c.turn), length, line, False, math.inf))
    for seg in segments:
        if seg.kind != "line":
            continue
        mid = 0.5 * (np.array(seg.p0) + np.array(seg.p1))
        m.areas.append(
            _area(
                "flat",
                seg.length * length,
                [float(mid[0]), 0.5 * length, float(mid[1])],
                inscribed=min(seg.length, length),
                extent=(length, seg.length),
            )
        )
    return m


def _edge(kind, radius, bend, length, polyline, closed, line_radius) -> dict:
    return {
        "kind": kind,
        "radius_m": float(radius),
        "bend_angle_deg": math.degrees(bend),
        "length_m": float(length),
        "closed": closed,
        "line_radius_m": None if math.isinf(line_radius) else float(line_radius),
        "polyline": np.round(np.asarray(polyline, dtype=float), 6).tolist(),
    }


def _area(kind, area, point, *, inscribed, extent, max_curvature=0.0, gaussian=0.0, height=0.0, tilt_deg=0.0) -> dict:
    return {
        "kind": kind,
        "area_m2": float(area),
        "point": [float(x) for x in point],
        "inscribed_width_m": float(inscribed),
        "extent_m": [float(max(extent)), float(min(extent))],
        "max_curvature_per_m": float(max_curvature),
        "gaussian_integral": float(gaussian),
        "height_range_m": float(height),
        "max_normal_tilt_deg": float(tilt_deg),
    }


def _wall(height: float, angle_deg: float) -> float:
    """Plan run of a wall of ``height`` at ``angle_deg`` from the floor."""
    return height / math.tan(math.radians(angle_deg))


def _profiles(rng: np.random.Generator) -> list[CorpusMould]:
    radii = [0.002, 0.004, 0.006, 0.01, 0.015, 0.02, 0.025, 0.03]
    out: list[CorpusMould] = []

    def r() -> float:
        return float(rng.choice(radii))

    def fit(c: list, rr: list[float]) -> list[float]:
        """Radii redrawn until every flat between fillets is at least MIN_FLAT_M wide (a narrower
        strip is part of its edges, not an area of its own)."""
        pts = [np.asarray(x, dtype=float) for x in c]
        seg = [float(np.linalg.norm(pts[i + 1] - pts[i])) for i in range(len(pts) - 1)]
        half = []
        for i in range(1, len(pts) - 1):
            u, w = pts[i - 1] - pts[i], pts[i + 1] - pts[i]
            half.append(0.5 * math.acos(float(np.clip(u @ w / (np.linalg.norm(u) * np.linalg.norm(w)), -1, 1))))
        for _ in range(200):
            tan_len = [0.0, *[ri / math.tan(hh) for ri, hh in zip(rr, half)], 0.0]
            if all(seg[j] - tan_len[j] - tan_len[j + 1] >= MIN_FLAT_M for j in range(len(seg))):
                return rr
            rr = [r() for _ in rr]
        raise ValueError(f"no fillet radii fit the profile {c}")

    def u(lo: float, hi: float) -> float:
        return float(rng.uniform(lo, hi))

    for i in range(6):
        f, h, top, ang, L = u(0.04, 0.07), u(0.03, 0.07), u(0.04, 0.08), [90.0, 80.0, 70.0, 60.0, 75.0, 85.0][i], u(0.2, 0.45)
        run = _wall(h, ang)
        c = [(0, 0), (f, 0), (f + run, h), (f + run + top, h), (f + 2 * run + top, 0), (2 * f + 2 * run + top, 0)]
        out.append(
            _profile_mould(
                f"hat_{i}", "hat", c, fit(c, [r(), r(), r(), r()]), L, f"hat section, walls at {ang:.0f} deg, {h * 1000:.0f} mm high"
            )
        )
    for i in range(6):
        f, h, bot, ang, L = u(0.04, 0.07), u(0.03, 0.06), u(0.04, 0.08), [60.0, 45.0, 70.0, 50.0, 65.0, 55.0][i], u(0.2, 0.45)
        run = _wall(h, ang)
        c = [(0, 0), (f, 0), (f + run, -h), (f + run + bot, -h), (f + 2 * run + bot, 0), (2 * f + 2 * run + bot, 0)]
        out.append(
            _profile_mould(
                f"omega_{i}",
                "omega",
                c,
                fit(c, [r(), r(), r(), r()]),
                L,
                f"omega (sunk channel), walls at {ang:.0f} deg, {h * 1000:.0f} mm deep",
            )
        )
    for i in range(6):
        a, h, ang, L = u(0.05, 0.1), u(0.03, 0.08), [90.0, 75.0, 60.0, 45.0, 80.0, 70.0][i], u(0.2, 0.45)
        run = _wall(h, ang)
        c = [(0, 0), (a, 0), (a + run, h), (2 * a + run, h)]
        out.append(_profile_mould(f"z_{i}", "z", c, fit(c, [r(), r()]), L, f"Z section, web at {ang:.0f} deg"))
    for i in range(6):
        w, h, lip, L = u(0.06, 0.12), u(0.04, 0.07), u(0.03, 0.05), u(0.2, 0.45)
        lean = [0.0, 0.0, 5.0, 10.0, 0.0, 15.0][i]
        run = h * math.tan(math.radians(lean))
        c = [(-lip - run, h), (-run, h), (0, 0), (w, 0), (w + run, h), (w + run + lip, h)]
        out.append(
            _profile_mould(f"c_{i}", "c", c, fit(c, [r(), r(), r(), r()]), L, f"C channel with lips, walls {lean:.0f} deg off vertical")
        )
    for i in range(6):
        a, h, ang, L = u(0.05, 0.1), u(0.04, 0.08), [90.0, 80.0, 60.0, 90.0, 70.0, 100.0][i], u(0.2, 0.45)
        if i % 2 == 0:  # leg rising: inside edge
            c = [(0, 0), (a, 0), (a + h * math.cos(math.radians(ang)), h * math.sin(math.radians(ang)))]
        else:  # leg falling: outside edge
            c = [(0, 0), (a, 0), (a + h * math.cos(math.radians(ang)), -h * math.sin(math.radians(ang)))]
        out.append(
            _profile_mould(f"l_{i}", "l", c, fit(c, [r()]), L, f"L section, {'inside' if i % 2 == 0 else 'outside'} edge at {ang:.0f} deg")
        )
    for i in range(6):
        a, h, ang, L = u(0.06, 0.1), u(0.015, 0.03), [30.0, 45.0, 40.0, 35.0, 50.0, 25.0][i], u(0.2, 0.45)
        run = _wall(h, ang)
        rr = float(rng.choice([0.01, 0.015, 0.02, 0.025, 0.03]))
        c = [(0, 0), (a, 0), (a + run, h), (2 * a + run, h)]
        out.append(_profile_mould(f"step_{i}", "step", c, fit(c, [rr, rr]), L, f"joggle step {h * 1000:.0f} mm at {ang:.0f} deg"))
    return out


def _rr_length(a: float, b: float, rc: float) -> float:
    """Perimeter of an a × b rectangle with plan corners of radius rc (rc ≥ 0)."""
    return 2 * (a - 2 * rc) + 2 * (b - 2 * rc) + 2 * math.pi * rc


def _rr_area(a: float, b: float, rc: float) -> float:
    return a * b - (4 - math.pi) * rc * rc


def _rr_points(a: float, b: float, rc: float, z: float, spacing: float = 0.003) -> np.ndarray:
    """Points round an a × b rounded rectangle centred on the origin, counter-clockwise."""
    ha, hb = a / 2 - rc, b / 2 - rc
    pts = []
    for cx, cy, a0 in ((ha, hb, 0.0), (-ha, hb, 0.5 * math.pi), (-ha, -hb, math.pi), (ha, -hb, 1.5 * math.pi)):
        n = max(2, math.ceil(0.5 * math.pi * max(rc, 1e-9) / spacing))
        t = a0 + np.linspace(0, 0.5 * math.pi, n + 1)
        pts.append(np.c_[cx + rc * np.cos(t), cy + rc * np.sin(t)])
    xy = np.vstack(pts)
    return np.c_[xy, np.full(len(xy), z)]


def _pocket_mould(name: str, family: str, a, b, rc, depth, draft_deg, r_foot, r_rim, margin, boss: bool) -> CorpusMould:
    """A drafted rounded-rectangle pocket in a plate (``boss`` false) or boss on it (true).

    In (d, z), d the plan offset from the pocket's floor outline (boss: from its top outline,
    inward negative): pocket floor -> wall -> plate; boss plate -> wall -> top."""
    run = depth * math.tan(math.radians(draft_deg))
    if not boss:
        corners = [(-0.5 * min(a, b), -depth), (0.0, -depth), (run, 0.0), (run + margin, 0.0)]
    else:
        corners = [(run + margin, 0.0), (run, 0.0), (0.0, depth), (-0.5 * min(a, b), depth)]
        corners = [(-d, z) for d, z in corners]  # traversed outward-in as -d so that the tangent turns stay signed
    segments, built = filleted_profile(corners, [r_foot, r_rim])
    m = CorpusMould(
        name,
        family,
        f"{'boss' if boss else 'pocket'} {a * 1000:.0f} x {b * 1000:.0f} mm, {depth * 1000:.0f} mm, draft {draft_deg:.0f} deg",
        {
            "kind": "boss" if boss else "pocket",
            "a": a,
            "b": b,
            "rc": rc,
            "depth": depth,
            "draft_deg": draft_deg,
            "r_foot": r_foot,
            "r_rim": r_rim,
            "margin": margin,
        },
    )
    sgn = -1.0 if boss else 1.0
    for c in built:
        dd, z = profile_at(segments, np.array([c.s]))[0]
        d = sgn * dd
        z_abs = z
        kind = "inside" if c.turn > 0 else "outside"
        loop = _rr_points(a + 2 * d, b + 2 * d, max(rc + d, 0.0), z_abs)
        m.edges.append(
            _edge(kind, c.radius, abs(c.turn), _rr_length(a + 2 * d, b + 2 * d, max(rc + d, 0.0)), loop, True, max(rc + d, 1e-6))
        )
    lines = [s for s in segments if s.kind == "line"]
    # pocket: floor, wall, plate; boss: plate, wall, top (in d)
    d_in = [sgn * x for x in (lines[0].p1[0], lines[1].p0[0], lines[1].p1[0], lines[2].p0[0])]
    plate_a, plate_b = a + 2 * (run + margin), b + 2 * (run + margin)
    wall = lines[1]
    d_mid = sgn * 0.5 * (wall.p0[0] + wall.p1[0])
    z_mid = 0.5 * (wall.p0[1] + wall.p1[1])
    wall_area = wall.length * _rr_length(a + 2 * d_mid, b + 2 * d_mid, max(rc + d_mid, 0.0))
    inner_d = d_in[0] if not boss else d_in[3]
    outer_d = d_in[3] if not boss else d_in[0]
    inner_a, inner_b = a + 2 * inner_d, b + 2 * inner_d
    inner_area = _rr_area(inner_a, inner_b, max(rc + inner_d, 0.0))
    outer_area = plate_a * plate_b - _rr_area(a + 2 * outer_d, b + 2 * outer_d, max(rc + outer_d, 0.0))
    z_in = -depth if not boss else depth
    ring = 0.5 * min(plate_a - (a + 2 * outer_d), plate_b - (b + 2 * outer_d))
    m.areas.append(_area("flat", inner_area, [0.0, 0.0, z_in], inscribed=min(inner_a, inner_b), extent=(inner_a, inner_b)))
    m.areas.append(
        _area(
            "single_curved" if rc + d_mid < 0.2 else "flat",
            wall_area,
            [0.0, b / 2 + d_mid, z_mid],
            inscribed=wall.length,
            extent=(0.5 * wall_area / wall.length, wall.length),
            max_curvature=math.cos(math.radians(draft_deg)) / max(rc + d_mid, 1e-6),
            height=depth,
            tilt_deg=90.0 - draft_deg,
        )
    )
    m.areas.append(
        _area("flat", outer_area, [0.0, 0.5 * (b / 2 + outer_d + plate_b / 2), 0.0], inscribed=2 * ring, extent=(plate_a, plate_b))
    )
    return m


def _pockets(rng: np.random.Generator) -> list[CorpusMould]:
    out = []
    for i in range(10):
        boss = i >= 6
        a, b = float(rng.uniform(0.2, 0.35)), float(rng.uniform(0.14, 0.2))
        # plan corners wider than the tightest bend an edge may have (50 mm), so that a wall's corner
        # is a curved area, not an edge
        rc = min(float(rng.choice([0.06, 0.08, 0.1])), 0.45 * b)
        depth = float(rng.uniform(0.03, 0.06))
        draft = float(rng.choice([3.0, 10.0, 20.0, 30.0]))
        r_foot = float(rng.choice([0.004, 0.008, 0.012, 0.02]))
        r_rim = float(rng.choice([0.003, 0.006, 0.01, 0.015]))
        margin = float(rng.uniform(0.05, 0.08))
        fam = "boss" if boss else "tray"
        out.append(_pocket_mould(f"{fam}_{i}", fam, a, b, rc, depth, draft, r_foot, r_rim, margin, boss))
    return out


def _shells(rng: np.random.Generator) -> list[CorpusMould]:
    out = []
    for i in range(4):
        R = float(rng.uniform(0.3, 0.8))
        a = float(rng.uniform(0.12, 0.2))
        hc = R - math.sqrt(R * R - a * a)
        m = CorpusMould(
            f"shell_{i}",
            "shell",
            f"spherical shell R {R * 1000:.0f} mm over a {2 * a * 1000:.0f} mm disc",
            {"kind": "shell", "R": R, "a": a},
        )
        area = 2 * math.pi * R * hc
        tilt = math.degrees(math.asin(math.sqrt(0.95) * a / R))
        m.areas.append(
            _area(
                "double_curved",
                area,
                [0.0, 0.0, hc],
                inscribed=2 * a,
                extent=(2 * a, 2 * a),
                max_curvature=1 / R,
                gaussian=area / R**2,
                height=hc,
                tilt_deg=tilt,
            )
        )
        m.areas[-1]["quadrant_gaussian"] = [area / R**2 / 4] * 4
        out.append(m)
    return out


def corpus(seed: int = 0) -> list[CorpusMould]:
    """The corpus drawn from ``seed``: 36 profiles, 10 trays and bosses, 4 shells."""
    rng = np.random.default_rng(seed)
    return [*_profiles(rng), *_pockets(rng), *_shells(rng)]


# ---------------------------------------------------------------------------------------------
# B-reps
# ---------------------------------------------------------------------------------------------


def build_brep(m: CorpusMould, gmsh, unit_m: float = 1.0) -> None:
    """Build the mould's drape surface as OpenCASCADE faces in the current gmsh model, in units of
    ``unit_m`` metres (1e-3 to write millimetres, as CAD systems do)."""
    occ = gmsh.model.occ
    k = 1.0 / unit_m
    p = {key: (v * k if isinstance(v, float) and key not in ("draft_deg",) else v) for key, v in m.params.items()}
    if p["kind"] == "profile":
        corners = [(x * k, z * k) for x, z in m.params["corners"]]
        segments, _ = filleted_profile(corners, [r * k for r in m.params["radii"]])
        # drawn at y = length and extruded back: the kernel's face normals are then the drape side's
        curves = _profile_curves(occ, segments, p["length"])
        occ.extrude([(1, c) for c in curves], 0, -p["length"], 0)
    elif p["kind"] in ("pocket", "boss"):
        _pocket_brep(occ, p, gmsh, k)
    elif p["kind"] == "shell":
        R, a = p["R"], p["a"]
        hc = R - math.sqrt(R * R - a * a)
        occ.addSphere(0, 0, hc - R, R, angle1=math.asin((R - hc) / R), angle2=0.5 * math.pi)
        occ.synchronize()
        vols = gmsh.model.getEntities(3)
        faces = [t for _, t in gmsh.model.getEntities(2)]
        keep = [t for t in faces if gmsh.model.getType(2, t) == "Sphere"]
        occ.remove(vols)
        occ.remove([(2, t) for t in faces if t not in keep], recursive=True)
    occ.synchronize()


def _profile_curves(occ, segments: list[Segment], y: float) -> list[int]:
    pts: dict[tuple, int] = {}

    def point(x: float, z: float) -> int:
        key = (round(x, 9), round(z, 9))
        if key not in pts:
            pts[key] = occ.addPoint(x, y, z)
        return pts[key]

    curves = []
    for seg in segments:
        if seg.kind == "line":
            curves.append(occ.addLine(point(*seg.p0), point(*seg.p1)))
        else:
            centre = occ.addPoint(seg.centre[0], y, seg.centre[1])
            curves.append(occ.addCircleArc(point(*seg.p0), centre, point(*seg.p1)))
    return curves


def _pocket_brep(occ, p: dict, gmsh, k: float) -> None:
    a, b, rc, depth, draft = p["a"], p["b"], p["rc"], p["depth"], p["draft_deg"]
    run = depth * math.tan(math.radians(draft))
    margin = p["margin"]
    A, B = a + 2 * (run + margin), b + 2 * (run + margin)
    thick = depth + 0.02 * k
    if p["kind"] == "pocket":
        block = occ.addBox(-A / 2, -B / 2, -thick, A, B, thick)
        lo = occ.addRectangle(-a / 2, -b / 2, -depth, a, b, roundedRadius=rc)
        # the frustum continued above the plate so that the cut is clean; its draft stays the same
        hi_z = 0.02 * k
        ext = run + hi_z * math.tan(math.radians(draft))
        hi = occ.addRectangle(-a / 2 - ext, -b / 2 - ext, hi_z, a + 2 * ext, b + 2 * ext, roundedRadius=rc + ext)
        frustum = occ.addThruSections([_wire(occ, lo), _wire(occ, hi)], makeSolid=True, makeRuled=True)
        res, _ = occ.cut([(3, block)], frustum)
        occ.remove([(2, lo), (2, hi)], recursive=True)
    else:
        block = occ.addBox(-A / 2, -B / 2, -0.02 * k, A, B, 0.02 * k)
        ext = run + 0.01 * k * math.tan(math.radians(draft))
        lo = occ.addRectangle(-a / 2 - ext, -b / 2 - ext, -0.01 * k, a + 2 * ext, b + 2 * ext, roundedRadius=rc + ext)
        hi = occ.addRectangle(-a / 2, -b / 2, depth, a, b, roundedRadius=rc)
        frustum = occ.addThruSections([_wire(occ, lo), _wire(occ, hi)], makeSolid=True, makeRuled=True)
        res, _ = occ.fuse([(3, block)], frustum)
        occ.remove([(2, lo), (2, hi)], recursive=True)
    occ.synchronize()
    vol = [t for d, t in res if d == 3][0]
    # the fillets: the foot (where the wall meets floor or plate) and the rim
    curves = [
        t
        for _, t in gmsh.model.getBoundary(
            [(2, f) for _, f in gmsh.model.getBoundary([(3, vol)], oriented=False)], combined=False, oriented=False
        )
    ]
    curves = sorted(set(abs(c) for c in curves))
    foot_z = -depth if p["kind"] == "pocket" else 0.0
    rim_z = 0.0 if p["kind"] == "pocket" else depth
    inner = 0.5 * min(A, B) - 1e-4 * k

    def on(z0: float) -> list[int]:
        out = []
        for c in curves:
            x0, y0, z0_, x1, y1, z1 = gmsh.model.getBoundingBox(1, c)
            if (
                abs(z0_ - z0) < 1e-6 * k
                and abs(z1 - z0) < 1e-6 * k
                and max(abs(x0), abs(x1)) < A / 2 - 1e-4 * k
                and max(abs(y0), abs(y1)) < inner
            ):
                out.append(c)
        return out

    vols = occ.fillet([vol], on(foot_z), [p["r_foot"]], removeVolume=True)
    occ.synchronize()
    vol = vols[0][1]
    curves = sorted(
        set(
            abs(c)
            for _, c in gmsh.model.getBoundary(
                [(2, f) for _, f in gmsh.model.getBoundary([(3, vol)], oriented=False)], combined=False, oriented=False
            )
        )
    )
    rim = []
    for c in curves:
        x0, y0, z0_, x1, y1, z1 = gmsh.model.getBoundingBox(1, c)
        if (
            abs(z0_ - rim_z) < 1e-6 * k
            and abs(z1 - rim_z) < 1e-6 * k
            and max(abs(x0), abs(x1)) < A / 2 - 1e-4 * k
            and max(abs(y0), abs(y1)) < inner
        ):
            rim.append(c)
    vols = occ.fillet([vol], rim, [p["r_rim"]], removeVolume=True)
    occ.synchronize()
    vol = vols[0][1]
    faces = [t for _, t in gmsh.model.getBoundary([(3, vol)], oriented=False)]
    skin = []
    for f in faces:
        x0, y0, z0_, x1, y1, z1 = gmsh.model.getBoundingBox(2, f)
        bottom = -thick if p["kind"] == "pocket" else -0.02 * k
        if z0_ < bottom + 1e-6 * k:
            continue  # the block's underside and its sides reach the bottom
        skin.append(f)
    occ.remove([(3, vol)])
    occ.remove([(2, f) for f in faces if f not in skin], recursive=True)


def _wire(occ, surface: int) -> int:
    """A wire from a planar surface's outer boundary curves."""
    _, loops = occ.getCurveLoops(surface)
    return occ.addWire([int(c) for c in loops[0]])


def write_step(m: CorpusMould, path: Path) -> None:
    """The mould's B-rep as STEP (in millimetres, as CAD writes it; the file says so)."""
    from .cad import _quiet_stdout

    with gmsh_session() as gmsh, _quiet_stdout():
        # said explicitly: OpenCASCADE keeps its unit in a process-wide setting that gmsh's finalize
        # does not reset, so after a STEP import (which reads into metres) the writer would scale
        # the millimetre numbers by 1000 again
        gmsh.option.setString("Geometry.OCCTargetUnit", "MM")
        gmsh.model.add(m.name)
        build_brep(m, gmsh, unit_m=1e-3)  # the kernel writes the numbers as they are, labelled mm
        gmsh.write(str(path))


def write_solid_step(m: CorpusMould, path: Path, thickness_m: float = 0.01) -> None:
    """A profile mould as the solid a CAD system would model it as: the drape surface on top of a
    block whose flat base lies ``thickness_m`` below its lowest point (millimetres, as
    :func:`write_step`). Its upward skin is the mould; the base, ends and sides are not."""
    from .cad import _quiet_stdout

    if m.params["kind"] != "profile":
        raise ValueError(f"{m.name}: only profile moulds are written as solids")
    k = 1e3
    corners = [(x * k, z * k) for x, z in m.params["corners"]]
    segments, _ = filleted_profile(corners, [r * k for r in m.params["radii"]])
    length = m.params["length"] * k
    with gmsh_session() as gmsh, _quiet_stdout():
        gmsh.option.setString("Geometry.OCCTargetUnit", "MM")
        gmsh.model.add(m.name)
        occ = gmsh.model.occ
        top = _profile_curves(occ, segments, length)
        base_z = min(z for _, z in corners) - thickness_m * k
        x0, x1 = segments[0].p0[0], segments[-1].p1[0]
        a = occ.addPoint(x1, length, base_z)
        b = occ.addPoint(x0, length, base_z)
        occ.synchronize()
        end = gmsh.model.getBoundary([(1, top[-1])], oriented=True)[-1][1]
        start = gmsh.model.getBoundary([(1, top[0])], oriented=True)[0][1]
        closing = [occ.addLine(abs(end), a), occ.addLine(a, b), occ.addLine(b, abs(start))]
        loop = occ.addCurveLoop(top + closing)
        occ.extrude([(2, occ.addPlaneSurface([loop]))], 0, -length, 0)
        occ.synchronize()
        gmsh.write(str(path))


# ---------------------------------------------------------------------------------------------
# tessellations
# ---------------------------------------------------------------------------------------------


def _gmsh_mesh(gmsh, size_max: float, per_circle: float, size_min: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mesh the current model's surfaces: nodes (N, 3), triangles (T, 3), each triangle's surface."""
    o = gmsh.option
    o.setNumber("Mesh.MeshSizeMax", size_max)
    o.setNumber("Mesh.MeshSizeMin", size_min)
    o.setNumber("Mesh.MeshSizeFromCurvature", per_circle)
    o.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
    o.setNumber("Mesh.MeshSizeFromPoints", 0)
    o.setNumber("Mesh.Algorithm", 6)
    gmsh.model.mesh.generate(2)
    tags, coords, _ = gmsh.model.mesh.getNodes()
    index = np.full(int(tags.max()) + 1, -1, dtype=np.int64)
    index[tags.astype(np.int64)] = np.arange(len(tags))
    tris, surf = [], []
    for _, s in gmsh.model.getEntities(2):
        types, _, nodes = gmsh.model.mesh.getElements(2, s)
        for t, n in zip(types, nodes):
            if t == 2:
                f = index[np.asarray(n, dtype=np.int64).reshape(-1, 3)]
                tris.append(f)
                surf.append(np.full(len(f), s))
    return coords.reshape(-1, 3), np.vstack(tris), np.concatenate(surf)


def _orient_up(vertices: np.ndarray, faces: np.ndarray, m: CorpusMould) -> np.ndarray:
    """Consistent winding, then the side whose area-weighted normal points up (+z) — every corpus
    mould is draped from above."""
    faces = orient_faces(faces, len(vertices))
    v = vertices
    cross = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    if cross[:, 2].sum() < 0:
        faces = faces[:, [0, 2, 1]]
    return faces


def tessellate(m: CorpusMould, style: str, size_m: float = ANALYSIS_SIZE_M, seed: int = 0) -> Mesh:
    """The mould as one of the :data:`STYLES` of mesh (metres, normals towards the ply)."""
    if style not in STYLES:
        raise ValueError(f"style must be one of {STYLES}")
    with gmsh_session() as gmsh:
        gmsh.model.add(m.name)
        build_brep(m, gmsh)
        if style == "uniform":
            v, f, _ = _gmsh_mesh(gmsh, size_m, 2 * math.pi / math.radians(30.0))
            return Mesh(v, _orient_up(v, f, m), f"{m.name}.uniform")
        if style == "decimated":
            v, f, _ = _gmsh_mesh(gmsh, 0.7 * size_m, 2 * math.pi / math.radians(20.0))
            f = _orient_up(v, f, m)
            return _decimate_noisy(Mesh(v, f, f"{m.name}.decimated"), seed)
        if m.params["kind"] == "profile":
            v, f, surf = _profile_cad_faces(m, seed)
        else:
            v, f, surf = _gmsh_mesh(gmsh, 0.05, 2 * math.pi / CAD_DEFLECTION_RAD)
        f = _orient_up(v, f, m)
        return _cad_style(v, f, surf, m.name, seed)


def _profile_cad_faces(m: CorpusMould, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A profile's faces as a CAD STL export writes them: each plane from its four corners (plus
    seam points on one side), fanned — long slivers, no interior vertex; each fillet a strip of
    facets one per ``CAD_DEFLECTION_RAD`` of turn, each facet two triangles the length of the part."""
    rng = np.random.default_rng(seed)
    p = m.params
    segments, _ = filleted_profile([tuple(c) for c in p["corners"]], list(p["radii"]))
    L = p["length"]
    verts, faces, surf = [], [], []
    base = 0

    def lift(s: np.ndarray, y: np.ndarray) -> np.ndarray:
        dz = profile_at(segments, s)
        return np.c_[dz[:, 0], y, dz[:, 1]]

    for k, seg in enumerate(segments):
        s0, s1 = seg.s0, seg.s0 + seg.length
        if seg.kind == "line":
            extra = np.sort(rng.uniform(0.1, 0.9, rng.integers(0, 4))) * L
            ring_s = np.r_[s1, s0, np.full(len(extra), s0), s0, s1]  # (s1, L) last
            ring_y = np.r_[0.0, 0.0, extra, L, L]
            pts = lift(ring_s, ring_y)  # apex (s1, 0) first, then round the border
            n = len(pts)
            # the border runs clockwise in (s, y): reversed fans wind like the strips (normal along s x y)
            tri = np.c_[np.zeros(n - 2, dtype=np.int64), np.arange(2, n), np.arange(1, n - 1)]
        else:
            n_f = max(1, math.ceil(abs(seg.a1 - seg.a0) / CAD_DEFLECTION_RAD))
            s = np.linspace(s0, s1, n_f + 1)
            pts = np.vstack([lift(s, np.zeros_like(s)), lift(s, np.full_like(s, L))])
            i = np.arange(n_f)
            a, b, c, d = i, i + 1, n_f + 1 + i + 1, n_f + 1 + i
            diag = rng.random(n_f) < 0.5
            t1 = np.where(diag[:, None], np.c_[a, b, c], np.c_[a, b, d])
            t2 = np.where(diag[:, None], np.c_[a, c, d], np.c_[b, c, d])
            tri = np.r_[t1, t2]
        verts.append(pts)
        faces.append(tri + base)
        surf.append(np.full(len(tri), k))
        base += len(pts)
    return np.vstack(verts), np.vstack(faces), np.concatenate(surf)


def _decimate_noisy(mesh: Mesh, seed: int) -> Mesh:
    import open3d as o3d

    raw = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices), o3d.utility.Vector3iVector(mesh.faces.astype(np.int32)))
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        dec = raw.simplify_quadric_decimation(max(200, mesh.n_faces // 4), boundary_weight=1e3)
        dec.remove_unreferenced_vertices()
    v = np.asarray(dec.vertices).copy()
    f = np.asarray(dec.triangles).astype(np.int64)
    rng = np.random.default_rng(seed)
    v += rng.normal(0.0, NOISE_SIGMA_M, v.shape)
    return Mesh(v, f, mesh.name)


def _cad_style(v: np.ndarray, f: np.ndarray, surf: np.ndarray, name: str, seed: int) -> Mesh:
    """Each face on its own vertices (seams duplicated), and T-junctions: a face's seam edge split
    at a point its neighbour's triangles do not have."""
    rng = np.random.default_rng(seed)
    verts, faces = [], []
    base = 0
    for s in np.unique(surf):
        fs = f[surf == s]
        used, local = np.unique(fs, return_inverse=True)
        verts.append(v[used])
        faces.append(local.reshape(-1, 3) + base)
        base += len(used)
    V = np.vstack(verts)
    F = np.vstack(faces)
    # T-junctions: split boundary edges (seams and rim alike) of planar faces at a random point
    from .topology import topology

    topo = topology(F, len(V))
    border = np.flatnonzero(topo.edge_faces[:, 1] < 0)
    length = np.linalg.norm(V[topo.edges[border, 1]] - V[topo.edges[border, 0]], axis=1)
    pick = border[(length > 0.02) & (rng.random(len(border)) < 0.5)]
    new_faces = [F]
    drop = np.zeros(len(F), dtype=bool)
    extra = []
    n = len(V)
    for e in pick:
        face = topo.edge_faces[e, 0]
        if drop[face]:
            continue
        a, b = topo.edges[e]
        tri = F[face]
        c = [x for x in tri if x != a and x != b][0]
        t = rng.uniform(0.3, 0.7)
        extra.append(V[a] + t * (V[b] - V[a]))
        p = n + len(extra) - 1
        # keep the face's winding: the edge appears in it as (i, j) in cyclic order
        i = list(tri).index(a)
        j = list(tri).index(b)
        if (j - i) % 3 == 1:
            new_faces.append(np.array([[a, p, c], [p, b, c]]))
        else:
            new_faces.append(np.array([[b, p, c], [p, a, c]]))
        drop[face] = True
    F = np.vstack([new_faces[0][~drop], *new_faces[1:]])
    V = np.vstack([V, *extra]) if extra else V
    return Mesh(V, F, f"{name}.cad")


def write_corpus(out_dir: Path, seed: int = 0, names: list[str] | None = None) -> list[Path]:
    """Write every mould of the corpus: ``<name>.<style>.stl`` (millimetres, as CAD writes STL:
    ``units: mm`` when loading), ``<name>.step`` and ``<name>.truth.json`` (metres)."""
    from .mesh import save_mesh

    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for m in corpus(seed):
        if names and m.name not in names:
            continue
        for style in STYLES:
            mesh = tessellate(m, style, seed=seed)
            path = out_dir / f"{m.name}.{style}.stl"
            save_mesh(Mesh(mesh.vertices * 1000.0, mesh.faces, mesh.name), path)
            written.append(path)
        step = out_dir / f"{m.name}.step"
        write_step(m, step)
        (out_dir / f"{m.name}.truth.json").write_text(json.dumps(m.truth(), indent=1) + "\n")
        written += [step, out_dir / f"{m.name}.truth.json"]
    return written


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out_dir", type=Path)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", nargs="*", help="mould names")
    args = ap.parse_args(argv)
    paths = write_corpus(args.out_dir, args.seed, args.only)
    print(f"wrote {len(paths)} files to {args.out_dir}")


if __name__ == "__main__":
    main()
