"""Feature extraction against the mould corpus's truth, per tessellation (and from STEP).

    .venv/bin/python bench/bench_feature_corpus.py [--corpus DIR] [--only NAME ...] [--real DIR]

Writes the corpus into DIR once (default /tmp/drapecell-corpus; about 5 minutes on 2 cores), then
for every mould and every form it arrives in (near-uniform, CAD-style, decimated + noisy STL, and
STEP) loads it as `drapecell analyze` does, extracts features and scores them: true edge length
found with the right kind (recall), found edge length on no true edge (false), fillet radius
error, bend-angle error, area error, and the rule-based tool choice against the choice the same
rules make on the true features. The worst moulds are named. With ``--real DIR`` the two real CAD
exports there (see its README) are analysed too, and the time of `analyze` on a 200k-triangle
CAD-style mesh and on its STEP is measured.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from drapecell.core.errors import MeshError
from drapecell.core.geometry import corpus as C
from drapecell.core.geometry.accuracy import score
from drapecell.core.geometry.features import AreaFeature, EdgeFeature, Features, extract_features
from drapecell.core.geometry.mesh import load_mesh
from drapecell.core.materials import Material
from drapecell.core.plugins import load_plugins

FORMS = ("uniform", "cad", "decimated", "step")


def truth_features(truth: dict) -> Features:
    """The truth as the selector reads features: exact radii, kinds, sizes."""
    edges = []
    for i, e in enumerate(truth["edges"]):
        line = np.asarray(e["polyline"])
        lr = e.get("line_radius_m")
        edges.append(
            EdgeFeature(
                f"true-edge-{i}",
                e["kind"],
                [line],
                e["length_m"],
                math.radians(e["bend_angle_deg"]),
                0.0,
                e["radius_m"],
                0.0,
                math.inf if lr is None else lr,
                np.zeros(0, int),
                np.zeros(0, int),
            )
        )
    areas = []
    for i, a in enumerate(truth["areas"]):
        q = a.get("quadrant_gaussian", [a["gaussian_integral"] / 4] * 4)
        areas.append(
            AreaFeature(
                f"true-area-{i}",
                a["kind"],
                a["area_m2"],
                np.asarray(a["point"]),
                np.array([0, 0, 1.0]),
                np.eye(3)[:2],
                tuple(a["extent_m"]),
                a["inscribed_width_m"],
                a["max_curvature_per_m"],
                0.0,
                a["gaussian_integral"],
                tuple(q),
                a["height_range_m"],
                math.radians(a["max_normal_tilt_deg"]),
                {},
                np.zeros(0, int),
            )
        )
    return Features(truth["mould"], 0, edges, areas, np.zeros(0, int))


def _dense(line: np.ndarray, step: float = 0.002) -> np.ndarray:
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    q = np.linspace(0, s[-1], max(2, int(s[-1] / step) + 1))
    return np.stack([np.interp(q, s, line[:, k]) for k in range(3)], axis=1)


def match_edges(truth: dict, feats: Features) -> list[EdgeFeature | None]:
    """For each true edge, the found edge of its kind that lies along it most."""
    out = []
    for e in truth["edges"]:
        line = np.asarray(e["polyline"])
        if e["closed"]:
            line = np.vstack([line, line[:1]])
        tp = _dense(line)
        tol = max(0.006, 2.0 * e["radius_m"] * math.sin(math.radians(e["bend_angle_deg"]) / 4) + 0.002)
        best, best_n = None, 0
        for f in feats.edges:
            if f.kind != e["kind"]:
                continue
            fp = np.vstack([_dense(p) for p in f.polylines if len(p) > 1]) if f.polylines else np.zeros((0, 3))
            if not len(fp):
                continue
            d, _ = cKDTree(fp).query(tp)
            n = int((d <= tol).sum())
            if n > best_n:
                best, best_n = f, n
        out.append(best)
    return out


def tool_agreement(truth: dict, feats: Features, tsel: dict, fsel: dict, mesh) -> tuple[int, int, list[str]]:
    """Features whose found counterpart got the truth's tool (edges by match, areas by point)."""
    agree, total, bad = 0, 0, []
    for i, f in enumerate(match_edges(truth, feats)):
        total += 1
        t = tsel[f"true-edge-{i}"]
        got = fsel.get(f.id) if f is not None else None
        if got == t:
            agree += 1
        else:
            bad.append(f"true-edge-{i} ({truth['edges'][i]['kind']} R{truth['edges'][i]['radius_m'] * 1000:.0f}): {t} vs {got}")
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    tree = cKDTree(centroids)
    for i, a in enumerate(truth["areas"]):
        total += 1
        _, face = tree.query(np.asarray(a["point"]))
        lab = int(feats.face_label[face])
        found = feats.areas[lab - len(feats.edges)] if lab >= len(feats.edges) else None
        got = fsel.get(found.id) if found is not None else None
        t = tsel[f"true-area-{i}"]
        if got == t:
            agree += 1
        else:
            bad.append(f"true-area-{i} ({a['kind']}): {t} vs {got}")
    return agree, total, bad


def evaluate(path: Path, units: str, truth: dict, selector, tools, material) -> dict:
    t0 = time.perf_counter()
    mesh = load_mesh(path, units=units)
    feats = extract_features(mesh)
    seconds = time.perf_counter() - t0
    sc = score(feats, truth, mesh.vertices, mesh.faces)
    matched = match_edges(truth, feats)
    radius_err, bend_err = [], []
    for e, f in zip(truth["edges"], matched):
        if f is None:
            continue
        bend_err.append(abs(math.degrees(f.bend_angle_rad) - e["bend_angle_deg"]))
        if e["radius_m"] > 0:
            radius_err.append((f.radius_m - e["radius_m"]) / e["radius_m"])
    area_err = [abs(a["relative_error"]) for a in sc.areas]
    tsel = {d.feature_id: d.tool_kind for d in selector.select(truth_features(truth), tools, material).decisions}
    fsel = {d.feature_id: d.tool_kind for d in selector.select(feats, tools, material).decisions}
    agree, total, bad = tool_agreement(truth, feats, tsel, fsel, mesh)
    return {
        "true_len": sc.true_edge_length_m,
        "found_len": sc.found_fraction * sc.true_edge_length_m,
        "false_len": sc.false_length_m,
        "radius_err": radius_err,
        "bend_err": bend_err,
        "area_err": area_err,
        "agree": agree,
        "total": total,
        "bad_tools": bad,
        "seconds": seconds,
        "triangles": mesh.n_faces,
    }


def _pct(x: list[float], q: float) -> float:
    return float(np.percentile(np.abs(x), q)) if len(x) else float("nan")


def report(rows: dict[str, dict[str, dict]]) -> None:
    print(
        f"\n{'form':10s} {'moulds':>6s} {'recall':>7s} {'false':>6s} {'R err p50/p95/max':>22s} {'R ok':>6s} "
        f"{'bend p95/max':>13s} {'bend ok':>7s} {'area p95':>8s} {'tool':>6s} {'s/mould':>7s}"
    )
    for form in FORMS:
        r = {k: v[form] for k, v in rows.items() if form in v and isinstance(v[form], dict)}
        if not r:
            continue
        tl = sum(x["true_len"] for x in r.values())
        fl = sum(x["found_len"] for x in r.values())
        fal = sum(x["false_len"] for x in r.values())
        re = [e for x in r.values() for e in x["radius_err"]]
        be = [e for x in r.values() for e in x["bend_err"]]
        ae = [e for x in r.values() for e in x["area_err"]]
        lim = 0.01 if form == "step" else 0.15
        agree = sum(x["agree"] for x in r.values())
        total = sum(x["total"] for x in r.values())
        print(
            f"{form:10s} {len(r):6d} {fl / max(tl, 1e-12):7.1%} {fal / max(tl, 1e-12):6.1%} "
            f"{_pct(re, 50):7.1%}/{_pct(re, 95):6.1%}/{_pct(re, 100):6.1%} "
            f"{np.mean(np.abs(re) <= lim) if re else float('nan'):6.1%} {_pct(be, 95):5.1f}/{_pct(be, 100):5.1f}deg "
            f"{np.mean(np.asarray(be) <= 3.0) if be else float('nan'):7.1%} {_pct(ae, 95):8.1%} {agree / max(total, 1):6.1%} "
            f"{np.mean([x['seconds'] for x in r.values()]):7.2f}"
        )
        fails = {k: v[form] for k, v in rows.items() if isinstance(v.get(form), str)}
        if fails:
            print(f"{'':10s} refused: " + "; ".join(f"{k}: {v}" for k, v in list(fails.items())[:3]))
        worst = sorted(
            r.items(),
            key=lambda kv: (
                (kv[1]["found_len"] / kv[1]["true_len"] if kv[1]["true_len"] > 0 else 1.0)
                - kv[1]["false_len"] / max(kv[1]["true_len"], 0.1)
                - 0.01 * (kv[1]["total"] - kv[1]["agree"])
            ),
        )[:5]
        print(
            f"{'':10s} worst: "
            + ", ".join(
                f"{k} (recall {v['found_len'] / v['true_len'] if v['true_len'] > 0 else 1.0:.0%}, false {v['false_len'] * 1000:.0f} mm, "
                f"tools {v['agree']}/{v['total']})"
                for k, v in worst
            )
        )


def real_parts(real: Path, selector, tools, material) -> None:
    print("\nreal CAD exports (features a person sees: see the folder's README)")
    cases = [
        ("ncc_bent_sheet.stp", "m", False),
        ("ncc_bent_sheet.stp", "m", True),
        ("ncc_bent_sheet_tess.stl", "mm", True),
        ("ncc_bent_sheet_fine_tess.stl", "mm", True),
        ("amr_motor_bracket.step", "m", False),
        ("amr_motor_bracket_tess.stl", "mm", False),
    ]
    for name, units, flip in cases:
        p = real / name
        if not p.is_file():
            continue
        t0 = time.perf_counter()
        try:
            mesh = load_mesh(p, units=units, flip=flip)
            feats = extract_features(mesh)
        except MeshError as exc:
            print(f"  {name:30s} refused: {exc}")
            continue
        dt = time.perf_counter() - t0
        edges = "; ".join(
            f"{e.kind} R{e.radius_m * 1000:.1f} {math.degrees(e.bend_angle_rad):.0f}deg {e.length_m * 1000:.0f}mm" for e in feats.edges
        )
        areas = ", ".join(f"{a.kind} {a.area_m2 * 1e6:.0f}mm2" for a in feats.areas)
        print(
            f"  {name:30s}{' flipped' if flip else '        '} {mesh.n_faces:7d} tri {dt:5.2f}s  edges: {edges or 'none'}; areas: {areas}"
        )


def timing(cache: Path) -> None:
    """analyze against triangle count: CAD-style meshes of one tray (fine deflection, sizes down to
    ~200k triangles), and its STEP; load (read, seam repair) and feature extraction timed apart."""
    from drapecell.core.geometry.analyze import analyze
    from drapecell.core.geometry.mesh import Mesh, save_mesh

    m = next(x for x in C.corpus() if x.name == "tray_0")
    truth = m.truth()
    paths = []
    for size in (0.012, 0.006, 0.004, 0.0016):
        stl = cache / f"tray_0.cad{size * 1e4:.0f}.stl"
        if not stl.is_file():
            with C.gmsh_session() as gmsh:
                C.build_brep(m, gmsh)
                v, f, s = C._gmsh_mesh(gmsh, size, 2 * math.pi / 0.05)
                f = C._orient_up(v, f, m)
                mesh = C._cad_style(v, f, s, m.name, 0)
            save_mesh(Mesh(mesh.vertices * 1000, mesh.faces), stl)
        paths.append((stl, "mm"))
    paths.append((cache / "tray_0.step", "m"))
    host = load_plugins()
    analyze(paths[0][0], units="mm", host=host)  # warm (imports, plugin host)
    print(f"\nanalyze time against triangle count (tray_0: {len(truth['edges'])} true edges, {len(truth['areas'])} areas)")
    for path, units in paths:
        t0 = time.perf_counter()
        mesh = load_mesh(path, units=units)
        t1 = time.perf_counter()
        feats = extract_features(mesh)
        t2 = time.perf_counter()
        doc = analyze(path, units=units, host=host)
        dt = time.perf_counter() - t2
        print(
            f"  {path.name:24s} {mesh.n_faces:7d} triangles: load {t1 - t0:5.2f} s, features {t2 - t1:5.2f} s, "
            f"analyze {dt:5.2f} s ({len(doc['features']['edges'])} edges, {len(doc['features']['areas'])} areas: "
            + ", ".join(f"{e.kind} R{e.radius_m * 1000:.1f} {math.degrees(e.bend_angle_rad):.0f}deg" for e in feats.edges)
            + ")"
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--corpus", type=Path, default=Path("/tmp/drapecell-corpus"))
    ap.add_argument("--only", nargs="*")
    ap.add_argument("--forms", nargs="*", default=list(FORMS))
    ap.add_argument("--real", type=Path)
    args = ap.parse_args(argv)
    moulds = [m for m in C.corpus() if not args.only or m.name in args.only]
    missing = [m.name for m in moulds if not (args.corpus / f"{m.name}.truth.json").is_file()]
    if missing:
        t0 = time.perf_counter()
        C.write_corpus(args.corpus, names=missing)
        print(f"wrote {len(missing)} moulds to {args.corpus} in {time.perf_counter() - t0:.0f} s")
    host = load_plugins()
    tools = host.offered("tool")
    selector = host.offered("tool_selector")["rules"]
    material = Material()
    rows: dict[str, dict] = {}
    import json

    for m in moulds:
        truth = json.loads((args.corpus / f"{m.name}.truth.json").read_text())
        rows[m.name] = {}
        for form in args.forms:
            path = args.corpus / (f"{m.name}.step" if form == "step" else f"{m.name}.{form}.stl")
            try:
                rows[m.name][form] = evaluate(path, "m" if form == "step" else "mm", truth, selector, tools, material)
            except MeshError as exc:
                rows[m.name][form] = str(exc)
        print(".", end="", flush=True, file=sys.stderr)
    report(rows)
    if args.real:
        real_parts(args.real, selector, tools, material)
        timing(args.corpus)
    return 0


if __name__ == "__main__":
    sys.exit(main())
