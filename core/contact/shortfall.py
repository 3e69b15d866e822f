"""What a plan leaves unpressed of the features it was given, said when it is planned.

``make_plan`` reports each target's planned coverage; a share short of 100 % alone says neither
what is left nor where. Here the samples no planned stroke presses (by the coverage model the run
is judged by) are found, and for each the nearest face of another feature: a part left at the
border with a feature given to the person is named with that feature and who has it, so the plan
says plainly, before the arm moves, what the robot will not press and beside what.
"""

from __future__ import annotations

import numpy as np

from ..plots import percent
from ..geometry.mesh import Mesh
from .collision import MouldDistance
from .coverage import FeatureSamples, coverage
from .strokes import Stroke, planned_touch


def _owners(ws, n_faces: int) -> np.ndarray:
    """Per mesh face the id of the feature it belongs to ('' for none; an edge's band wins a face
    an area shares, as the edge is the narrower feature)."""
    owner = np.full(n_faces, "", dtype=object)
    for f in sorted(ws.features.all(), key=lambda f: hasattr(f, "polylines")):
        faces = np.asarray(getattr(f, "faces", ()), dtype=np.int64)
        owner[faces] = f.id
    return owner


def short_of_full(
    ws, strokes: list[Stroke], targets: dict[str, FeatureSamples], planned: dict[str, float], holders: dict[str, str]
) -> dict[str, dict]:
    """For each target planned short of 100 % (``planned``: feature id → planned coverage, as
    ``make_plan`` reports it from every point the plan's ``strokes`` press): how many of its
    samples no stroke presses, the share of the feature they stand for, the first of them [m,
    base frame], and the features nearest them with who has each (``holders``: feature id → "for
    the person", "for another tool", "for the robot", …) and how far the nearest is [m]."""
    short = sorted(fid for fid, share in planned.items() if share < 1.0)
    if not short:
        return {}
    touched = planned_touch(ws, strokes)
    mesh = ws.ctx.mould.mesh
    owner = _owners(ws, len(mesh.faces))
    out = {}
    for fid in short:
        samples = targets[fid]
        left = ~coverage(samples, touched).covered
        points = samples.points[left]
        others = np.flatnonzero((owner != fid) & (owner != ""))
        beside: dict[str, dict] = {}
        if others.size and len(points):
            distance, _, nearest = MouldDistance(Mesh(mesh.vertices, mesh.faces[others])).query(points)
            for d, k in zip(np.abs(distance), nearest):
                name = str(owner[others[k]])
                entry = beside.setdefault(name, {"holder": holders.get(name, "not in this plan"), "nearest_m": float(d)})
                entry["nearest_m"] = round(min(entry["nearest_m"], float(d)), 4)
        out[fid] = {
            "planned": planned[fid],
            "samples_left": int(left.sum()),
            "samples": int(left.size),
            "share_left": float(samples.weight[left].sum() / max(samples.weight.sum(), 1e-18)),
            "first_left": np.round(points[0], 4).tolist() if len(points) else None,
            "beside": beside,
        }
    return out


def shortfall_text(fid: str, short: dict) -> str:
    """One line for the plan's summary: "area-1 planned to 97.8 % (1 of 8 samples left, beside
    edge-0 (for the person, 2.1 mm away))"."""
    beside = ", ".join(f"{name} ({b['holder']}, {b['nearest_m'] * 1000:.1f} mm away)" for name, b in short["beside"].items())
    return (
        f"{fid} planned to {percent(short['planned'])} ({short['samples_left']} of {short['samples']} samples left"
        + (f", beside {beside}" if beside else "")
        + ")"
    )
