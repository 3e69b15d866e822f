"""A predicted tool motion as a stroke seed on the surface, and how close such seeds come to the
expert's strokes at the held-out mould's touchdowns.

A motion predictor predicts where the tool's points go; a contact skill needs a stroke: where it
starts on the surface, which way along the surface it goes, how far, and the contact points on
the way. :func:`stroke_seed` makes one from any predicted tool path: the displacement from the
start is split into its part along the surface normal (pressing in or lifting off) and its part
along the surface, and only the latter is the stroke — laid back onto the mould, so every
contact point is on the surface. What the prediction spent going into the surface is kept as
``normal_share``: a path that only continues a descent gives a seed of no length, not a stroke
into the mould.

:func:`evaluate_touchdowns` measures seeds where the answer is known: in each held-out recording
the frame the expert's tool touches the mould (its style's approach time) ends a four-frame input
window; each method's prediction of the next ``horizon`` frames becomes a seed, and so does the
truth (the simulator's tool motion), and the two are compared: the stroke direction within
``angle_deg`` and the travel within ``travel_share`` of the expert's.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

MIN_TRAVEL_M = 0.001  # a seed shorter than this has no direction


@dataclass(frozen=True)
class StrokeSeed:
    start: np.ndarray  # (3,) on the surface [m]
    direction: np.ndarray  # (3,) unit, along the surface at the start (zeros: no stroke)
    length_m: float  # travel along the surface
    contact: np.ndarray  # K × 3: the stroke laid on the surface [m]
    normal_share: float  # of the predicted net displacement, the share along the normal (1: it only presses in or lifts)

    def as_dict(self) -> dict:
        return {
            "start": self.start.round(5).tolist(),
            "direction": self.direction.round(4).tolist(),
            "length_mm": round(self.length_m * 1000.0, 2),
            "contact": self.contact.round(5).tolist(),
            "normal_share": round(self.normal_share, 3),
        }


def stroke_seed(path: np.ndarray, normal: np.ndarray, closest: Callable[[np.ndarray], np.ndarray]) -> StrokeSeed:
    """The stroke along the surface of a predicted tool path (K × 3, first the observed position).

    ``normal``: the surface's unit normal at the start (towards the ply); ``closest``: points (N × 3)
    → their closest points on the mould."""
    path = np.asarray(path, dtype=float)
    n = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    d = path - path[0]
    along = d - np.outer(d @ n, n)
    contact = closest(closest(path[:1]) + along)
    net = d[-1]
    share = float(abs(net @ n) / np.linalg.norm(net)) if np.linalg.norm(net) > 1e-12 else 0.0
    length = float(np.linalg.norm(np.diff(contact, axis=0), axis=1).sum())
    lateral = contact[-1] - contact[0]
    lateral -= (lateral @ n) * n
    norm = np.linalg.norm(lateral)
    direction = lateral / norm if norm >= MIN_TRAVEL_M else np.zeros(3)
    return StrokeSeed(contact[0], direction, length, contact, share)


def angle_deg(a: StrokeSeed, b: StrokeSeed) -> float:
    """Angle between two seeds' directions [deg]; 180 where either has none."""
    if not a.direction.any() or not b.direction.any():
        return 180.0
    return float(np.degrees(np.arccos(np.clip(a.direction @ b.direction, -1.0, 1.0))))


@dataclass
class StrokeEvaluation:
    touchdowns: int
    horizon: int
    angle_deg: float  # the bar on direction
    travel_share: float  # the bar on travel
    expert_travel_mm: float  # median of the expert's travel over the horizon
    # method → figure
    within: dict[str, float] = field(default_factory=dict)  # share of touchdowns meeting both bars
    direction_ok: dict[str, float] = field(default_factory=dict)
    travel_ok: dict[str, float] = field(default_factory=dict)
    median_angle_deg: dict[str, float] = field(default_factory=dict)
    median_travel_mm: dict[str, float] = field(default_factory=dict)
    median_normal_share: dict[str, float] = field(default_factory=dict)
    seconds: float = 0.0


def touchdown_frames(dataset: str | Path, split: str = "heldout") -> dict[str, int]:
    """Recording id → the frame in which its tool first touches the mould (from its style)."""
    import h5py

    out = {}
    with h5py.File(dataset, "r") as f:
        fps = float(f.attrs.get("fps", 30.0))
        for rid, g in f["recordings"].items():
            if g.attrs["split"] != split:
                continue
            if "style" not in g.attrs:
                raise ValueError(f"{dataset}: recording {rid} has no recorded style (a build from before styles were kept); rebuild it")
            out[rid] = int(np.ceil(json.loads(g.attrs["style"])["approach_s"] * fps - 1e-9))
    return out


def evaluate_touchdowns(
    dataset: str | Path, models: dict, horizon: int = 10, angle_deg_max: float = 20.0, travel_share: float = 0.25, split: str = "heldout"
) -> StrokeEvaluation:
    """Stroke seeds at every touchdown of ``split`` (see the module) for the identity, the rigid
    baseline, the oracle (the truth itself: the check) and each of ``models`` (name → predictor)."""
    import torch

    from .dataset import load_recordings, mould_clouds
    from .demos import Surface, load_mould
    from .evaluate import RIGID, constant_velocity
    from .models import rollout
    from .rigid import rigid_rollout
    from .windows import FRAMES, cut

    started = time.perf_counter()
    frames_at = touchdown_frames(dataset, split)
    recs = [r for r in load_recordings(dataset, (split,)) if FRAMES - 1 <= frames_at[r.id] < len(r.points) - horizon]
    if not recs:
        raise ValueError(f"{dataset}: no '{split}' recording has {FRAMES - 1} frames before its touchdown and {horizon} after")
    cads = mould_clouds(dataset)
    surfaces: dict[str, Surface] = {}
    seeds: dict[str, list[StrokeSeed]] = {}
    expert: list[StrokeSeed] = []
    for rec in recs:
        w = cut(rec, frames_at[rec.id], horizon)
        if not w.tool.any():
            continue  # the camera saw none of the tool at touchdown: nothing to roll out from
        surface = surfaces.setdefault(rec.mould, Surface(load_mould(rec.mould)))
        frames = torch.from_numpy(w.frames[None])
        preds = {
            "identity": [frames[0, -1, :, :3].numpy()] * horizon,
            "constant velocity": [p[0].numpy() for p in constant_velocity(frames, horizon)],
            RIGID: list(rigid_rollout(w.frames[None], cads[rec.mould][None], horizon)[0]),
            "oracle (the truth)": list(w.tool_future),
        }
        with torch.no_grad():
            for name, model in models.items():
                cad = torch.from_numpy(cads[rec.mould][None]) if model.cfg.mould else None
                preds[name] = [p[0, :, :3].numpy() for p in rollout(model.eval(), frames, horizon, cad)]
        start = w.frames[-1, w.tool, :3].mean(axis=0)
        _, normal = surface.closest(start[None])

        def closest(p: np.ndarray, surface=surface) -> np.ndarray:
            return surface.closest(p)[0]

        expert.append(stroke_seed(np.vstack([start, [f[w.tool].mean(axis=0) for f in w.tool_future]]), normal[0], closest))
        for name, p in preds.items():
            path = np.vstack([start, [np.asarray(f)[w.tool].mean(axis=0) for f in p]])
            seeds.setdefault(name, []).append(stroke_seed(path, normal[0], closest))
    res = StrokeEvaluation(len(expert), horizon, angle_deg_max, travel_share, float(np.median([e.length_m for e in expert]) * 1000.0))
    for name, got in seeds.items():
        angles = np.array([angle_deg(g, e) for g, e in zip(got, expert)])
        ratio = np.array([g.length_m / max(e.length_m, 1e-9) for g, e in zip(got, expert)])
        d_ok, t_ok = angles <= angle_deg_max, np.abs(ratio - 1.0) <= travel_share
        res.within[name] = float(np.mean(d_ok & t_ok))
        res.direction_ok[name] = float(np.mean(d_ok))
        res.travel_ok[name] = float(np.mean(t_ok))
        res.median_angle_deg[name] = float(np.median(angles))
        res.median_travel_mm[name] = float(np.median([g.length_m for g in got]) * 1000.0)
        res.median_normal_share[name] = float(np.median([g.normal_share for g in got]))
    res.seconds = time.perf_counter() - started
    return res


def markdown(res: StrokeEvaluation) -> str:
    lines = [
        f"Stroke seeds at {res.touchdowns} touchdowns, {res.horizon} frames ahead (expert's median travel "
        f"{res.expert_travel_mm:.1f} mm); bars: direction within {res.angle_deg:.0f}°, travel within {res.travel_share:.0%}",
        "",
        "| method | both bars | direction | travel | median angle [deg] | median travel [mm] | median normal share |",
        "|---|---|---|---|---|---|---|",
    ]
    for m in res.within:
        lines.append(
            f"| {m} | {res.within[m]:.0%} | {res.direction_ok[m]:.0%} | {res.travel_ok[m]:.0%} | {res.median_angle_deg[m]:.0f} "
            f"| {res.median_travel_mm[m]:.1f} | {res.median_normal_share[m]:.2f} |"
        )
    return "\n".join(lines) + "\n"
