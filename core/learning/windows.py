"""Training and evaluation samples cut from recordings: 4 input frames, the frames after them, and
the simulator's ground truth for where the tool's points go.

Points are re-sampled independently per frame (FPS), so there is no point-to-point correspondence
between frames; the tool, though, is rigid and its true flange pose is known in every frame, so
a tool point p of frame t is at T_t+h · T_t⁻¹ · p at frame t + h. That gives end-point errors and an
"oracle" prediction (the true motion applied to frame t) whose Chamfer/EMD to frame t + h is what
independent resampling (and occlusion) alone cost: the floor no predictor can go under.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .augment import AugmentParams
from .dataset import Recording
from .models.predictor import FRAMES


@dataclass
class Window:
    frames: np.ndarray  # 4 × M × 6, frames t−3 … t
    future: np.ndarray  # H × M × 6, frames t+1 … t+H
    tool: np.ndarray  # M bool: frame t's points on the tool (sim label)
    tool_future: np.ndarray  # H × M × 3: where frame t's points truly are at t+1 … t+H (tool moved rigidly)
    mould: str


def tool_motion(T_world_flange: np.ndarray, t: int, h: int) -> np.ndarray:
    """4 × 4 rigid motion of the tool from frame t to frame t + h (world = mould frame)."""
    return T_world_flange[t + h] @ np.linalg.inv(T_world_flange[t])


def cut(rec: Recording, t: int, horizon: int, params: AugmentParams | None = None) -> Window:
    """The window ending at frame t (needs t ≥ 3 and t + horizon < T); ``params`` augments all of it
    with one transform (the motion is transformed with it: A · T · A⁻¹)."""
    if t < FRAMES - 1 or t + horizon >= len(rec.points):
        raise ValueError(f"window at t={t}, horizon {horizon} does not fit recording {rec.id} of {len(rec.points)} frames")
    pts = rec.points[t - FRAMES + 1 : t + horizon + 1]
    tool = rec.label[t] == 1
    last = rec.points[t, :, :3].astype(np.float64)
    future = np.repeat(last[None], horizon, 0)
    for h in range(1, horizon + 1):
        T = tool_motion(rec.T_world_flange, t, h)
        future[h - 1, tool] = last[tool] @ T[:3, :3].T + T[:3, 3]
    if params is not None:
        pts = params.apply(pts)
        future = future @ params.matrix().T
    return Window(pts[:FRAMES].astype(np.float32), pts[FRAMES:].astype(np.float32), tool, future.astype(np.float32), rec.mould)


def window_starts(length: int, horizon: int, stride: int) -> list[int]:
    return list(range(FRAMES - 1, length - horizon, stride))
