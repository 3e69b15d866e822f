"""Who made a dataset's recordings and how they differ: one row per person, read back from the file.

From each recording's attributes (its person and :class:`~.demos.Style`) and its true TCP poses:
how fast the person stroked (planned, and measured as the TCP's travel in contact over the time it
moved), how deep they pressed (planned), their pauses and hesitations, how often they worked an
edge from its other end, their raster lane order; and from the camera, how often the tool's ArUco
marker was seen and how far its pose was from the truth. This is how a build's people are checked
to differ as intended, on the recordings themselves.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DrapecellError


@dataclass
class PersonRow:
    person: int  # -1: recordings of nobody in particular (a build without people)
    recordings: int
    moulds: list[str]
    speed_m_s: float  # planned mean speed while moving, mean over recordings
    measured_speed_m_s: float  # TCP travel in contact / the time it moved, mean over recordings
    press_mm: float
    pauses: int
    paused_s: float
    hesitations: int
    reversed_share: float  # of their edge recordings (NaN: none)
    lane_order: str
    marker_seen: float  # share of frames with the tool's marker detected
    flange_error_mm: float  # median marker pose error where seen (NaN: never seen)


def people_rows(dataset: str | Path) -> list[PersonRow]:
    """One row per person of ``dataset`` (a file ``dataset build`` wrote)."""
    import h5py

    from ..perception.aruco import pose_error

    path = Path(dataset)
    if not path.is_file():
        raise DrapecellError(f"{path}: no such dataset file")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise DrapecellError(f"{path}: not an HDF5 file ({exc})") from exc
    by: dict[int, list[dict]] = {}
    with f:
        fps = float(f.attrs.get("fps", 30.0))
        for rid, g in f.get("recordings", {}).items():
            if "style" not in g.attrs:
                continue  # an imported real recording, or a build from before styles were kept
            style = json.loads(g.attrs["style"])
            t = g["t"][()]
            stroke_s = max(0.5, len(t) / fps - style["approach_s"] - style["retract_s"])
            on = (t >= style["approach_s"]) & (t < style["approach_s"] + stroke_s)
            p = g["T_world_tcp"][()][on, :3, 3]
            moving_s = stroke_s - style.get("hesitation_s", 0.0) - sum(q["seconds"] for q in style.get("pauses", []))
            aruco, truth = g["aruco_T_world_flange"][()], g["T_world_flange"][()]
            seen = np.isfinite(aruco[:, 0, 0])
            errors = [pose_error(aruco[i], truth[i])[0] for i in np.flatnonzero(seen)]
            by.setdefault(int(g.attrs["person"]), []).append(
                {
                    "mould": str(g.attrs["mould"]),
                    "style": style,
                    "measured": float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum() / moving_s) if len(p) > 1 else float("nan"),
                    "edge": str(g.attrs["feature_kind"]) in ("inside", "outside"),
                    "seen": seen,
                    "errors": errors,
                }
            )
    rows = []
    for person, recs in sorted(by.items()):
        styles = [r["style"] for r in recs]
        edges = [r["style"]["reverse"] for r in recs if r["edge"]]
        errors = [e for r in recs for e in r["errors"]]
        measured = [r["measured"] for r in recs if np.isfinite(r["measured"])]  # NaN: never in contact in the frames recorded
        rows.append(
            PersonRow(
                person,
                len(recs),
                sorted({r["mould"] for r in recs}),
                float(np.mean([s["speed_m_s"] for s in styles])),
                float(np.mean(measured)) if measured else float("nan"),
                float(np.mean([s["press_m"] for s in styles]) * 1000.0),
                sum(len(s.get("pauses", [])) for s in styles),
                float(sum(q["seconds"] for s in styles for q in s.get("pauses", []))),
                sum(1 for s in styles if s.get("hesitation_s", 0.0) > 0),
                float(np.mean(edges)) if edges else float("nan"),
                "/".join(sorted({s.get("lane_order", "side") for s in styles})),
                float(np.mean(np.concatenate([r["seen"] for r in recs]))),
                float(np.median(errors) * 1000.0) if errors else float("nan"),
            )
        )
    return rows


def markdown_table(rows: list[PersonRow]) -> str:
    head = (
        "| person | recordings | speed planned / measured [m/s] | press [mm] | pauses (s) | hesitations "
        "| edges reversed | lane order | marker seen | flange error [mm] |"
    )
    lines = [head, "|" + "---|" * 10]
    for r in rows:
        who = "nobody in particular" if r.person < 0 else str(r.person)
        reversed_ = "–" if np.isnan(r.reversed_share) else f"{r.reversed_share:.0%}"  # no edge recorded
        lines.append(
            f"| {who} | {r.recordings} | {r.speed_m_s:.3f} / {r.measured_speed_m_s:.3f} | {r.press_mm:.2f} | {r.pauses} ({r.paused_s:.2f}) "
            f"| {r.hesitations} | {reversed_} | {r.lane_order} | {r.marker_seen:.0%} | {r.flange_error_mm:.1f} |"
        )
    return "\n".join(lines) + "\n"
