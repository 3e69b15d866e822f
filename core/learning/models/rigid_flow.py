"""A motion predictor that uses what it knows: the tool is rigid and the mould does not move.

It starts from the rigid-motion baseline (``learning.rigid``): the tool's points are those off the
mould's CAD cloud, and ICP between the last frames gives the tool's per-frame motion S₀. A network
then corrects it:

- an **SE(3) head** for the tool: from the tool points' pooled features and the ICP steps over
  1, 2 and 3 frames, a twist ξ(h) = h·δ₁ + h²·δ₂ about the tool's centroid, applied after S₀ʰ (so
  the tool can slow down, speed up or turn as it meets the surface, and stays rigid);
- a **residual flow** for every other point (the ply, or tool points the segmentation missed):
  r(h) = h·r₁ + h²·r₂ per point.

Both last layers are zero-initialised, so an untrained model is exactly the rigid baseline: training
can only start from the stronger bar. The whole horizon comes out of one forward pass (the
correction is a function of h), so a rollout of H frames costs one feature pass, not H.

The point features are a static-graph EdgeConv on the last frame alone, its neighbours found once
by a k-d tree (O(N log N), where ``torch.cdist`` + ``topk`` is O(N²)); no neighbour search in
feature space. Inputs per point: XYZ [m], RGB, the tool mask, the distance to the mould [cm] and
the displacement S₀ gives it [cm].
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation
from torch import nn

from ..rigid import RigidConfig, aligned_step, surface_of, tool_points
from .common import mlp
from .extractors import EdgeConv

SPANS = (1, 2, 3)  # ICP steps given to the SE(3) head (frames t − k → t)
ROTATION_SCALE_RAD = 0.02  # the SE(3) head's rotation unit (about 1.1°), so its outputs are order one


def tree_knn(xyz: np.ndarray, k: int) -> np.ndarray:
    """N × k indices of each point's k nearest points (itself first) by a k-d tree."""
    return cKDTree(xyz).query(xyz, k=min(k, len(xyz)))[1].reshape(len(xyz), -1)


def twist(T: np.ndarray) -> np.ndarray:
    """6: rotation vector [rad] and translation [m] of a 4 × 4 pose."""
    return np.concatenate([Rotation.from_matrix(T[:3, :3]).as_rotvec(), T[:3, 3]])


def prior(frames_xyz: np.ndarray, cad_xyz: np.ndarray, k: int, cfg: RigidConfig = RigidConfig()) -> dict[str, np.ndarray]:
    """The non-learned part for one window (frames F × N × 3, CAD cloud K × 3): tool mask,
    distance to the mould [m], the baseline's step S₀ (4 × 4), ICP steps over ``SPANS`` (as twists)
    and the last frame's neighbour graph."""
    surface = surface_of(cad_xyz, cfg.cad_neighbours)
    last = frames_xyz[-1]
    tool = tool_points(last, surface, cfg)
    steps = {s: np.eye(4) for s in SPANS}
    if tool.sum() >= cfg.min_points:
        for s in SPANS:
            first = frames_xyz[-1 - s]
            m_first = tool_points(first, surface, cfg)
            if m_first.sum() >= cfg.min_points:
                steps[s] = aligned_step(first[m_first], last[tool], s, cfg)
    return {
        "tool": tool,
        "distance": surface.distance(last),
        "step": steps[cfg.span],
        "twists": np.concatenate([twist(steps[s]) for s in SPANS]),
        "graph": tree_knn(last, k),
    }


def skew(w: torch.Tensor) -> torch.Tensor:
    """… × 3 → … × 3 × 3 cross-product matrices."""
    z = torch.zeros_like(w[..., 0])
    return torch.stack(
        [
            torch.stack([z, -w[..., 2], w[..., 1]], -1),
            torch.stack([w[..., 2], z, -w[..., 0]], -1),
            torch.stack([-w[..., 1], w[..., 0], z], -1),
        ],
        -2,
    )


class RigidFlowPredictor(nn.Module):
    """4 frames B × 4 × N × 6 + mould B × K × 6 → ``rollout``: H clouds B × N × 6."""

    def __init__(self, cfg) -> None:
        super().__init__()
        if not cfg.mould:
            raise ValueError("the rigid-flow model needs the mould's CAD cloud (use it with --mould)")
        self.cfg = cfg
        w = cfg.width
        self.rigid = RigidConfig()
        c_in = 3 + 3 + 1 + 1 + 3  # xyz, rgb, tool mask, distance to the mould, S₀'s displacement
        # two 32-wide layers on one shared graph: at M = 2048 the neighbour gathers are most of
        # the network's time, and their cost is N · k · width
        self.layers = nn.ModuleList([EdgeConv(c_in, 32, cfg.k), EdgeConv(32, 32, cfg.k)])
        self.point = mlp([64, w])
        self.se3 = mlp([2 * w + 6 * len(SPANS), 128, 64])
        self.se3_last = nn.Linear(64, 12)
        self.flow = mlp([3 * w, 64])
        self.flow_last = nn.Linear(64, 6)
        for layer in (self.se3_last, self.flow_last):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    def priors(self, frames: torch.Tensor, mould: torch.Tensor) -> list[dict[str, np.ndarray]]:
        xyz = frames[..., :3].detach().double().cpu().numpy()
        cad = mould[..., :3].detach().double().cpu().numpy()
        return [prior(xyz[b], cad[b], self.cfg.k, self.rigid) for b in range(len(xyz))]

    def rollout(self, frames: torch.Tensor, horizon: int, mould: torch.Tensor | None) -> list[torch.Tensor]:
        if mould is None:
            raise ValueError(f"{self.cfg.name} needs the mould's CAD cloud")
        dev, dt = frames.device, frames.dtype
        pri = self.priors(frames, mould)
        last = frames[:, -1, :, :3]
        tool = torch.from_numpy(np.stack([p["tool"] for p in pri])).to(dev)
        mask = tool.to(dt).unsqueeze(-1)
        S0 = torch.from_numpy(np.stack([p["step"] for p in pri])).to(dev, dt)
        unit = self.cfg.motion_scale_m
        prior_shift = (last @ S0[:, :3, :3].transpose(1, 2) + S0[:, None, :3, 3] - last) * mask
        dist = torch.from_numpy(np.stack([p["distance"] for p in pri])).to(dev, dt).unsqueeze(-1)
        x = torch.cat([last, frames[:, -1, :, 3:], mask, dist / unit, prior_shift / unit], -1)
        graph = torch.from_numpy(np.stack([p["graph"] for p in pri])).to(dev)
        h1 = self.layers[0](x, idx=graph)
        h2 = self.layers[1](h1, idx=graph)
        feat = self.point(torch.cat([h1, h2], -1))  # B × N × w
        n_tool = mask.sum(1).clamp(min=1.0)
        pooled_mean = (feat * mask).sum(1) / n_tool
        pooled_max = torch.where(tool.unsqueeze(-1), feat, feat.new_full((), -1e4)).amax(1) * (mask.sum(1) > 0).to(dt)
        tw = torch.from_numpy(np.stack([p["twists"] for p in pri])).to(dev, dt)
        tw = torch.cat(
            [tw.reshape(-1, len(SPANS), 2, 3)[:, :, 0] / ROTATION_SCALE_RAD, tw.reshape(-1, len(SPANS), 2, 3)[:, :, 1] / unit], 1
        )
        d = self.se3_last(self.se3(torch.cat([pooled_mean, pooled_max, tw.flatten(1)], -1))).reshape(-1, 2, 2, 3)
        scene = torch.cat([pooled_mean, pooled_max], -1).unsqueeze(1).expand(-1, feat.shape[1], -1)
        r = self.flow_last(self.flow(torch.cat([feat, scene], -1))).reshape(*feat.shape[:2], 2, 3) * unit
        out, T = [], torch.eye(4, device=dev, dtype=dt).expand(len(frames), 4, 4)
        rgb = frames[:, -1, :, 3:]
        for h in range(1, horizon + 1):
            T = S0 @ T  # S₀ʰ
            moved = last @ T[:, :3, :3].transpose(1, 2) + T[:, None, :3, 3]
            centre = (moved * mask).sum(1, keepdim=True) / n_tool.unsqueeze(1)
            xi = h * d[:, 0] + h * h * d[:, 1]  # B × 2 × 3: rotation, translation (head units)
            R = torch.linalg.matrix_exp(skew(xi[:, 0] * ROTATION_SCALE_RAD))
            rigid = (moved - centre) @ R.transpose(1, 2) + centre + (xi[:, 1] * unit).unsqueeze(1)
            flow = last + h * r[:, :, 0] + h * h * r[:, :, 1]
            out.append(torch.cat([mask * rigid + (1 - mask) * flow, rgb], -1))
        return out

    def forward(self, frames: torch.Tensor, mould: torch.Tensor | None = None) -> torch.Tensor:
        """Motion B × N × 3 [m] of the last frame's points one frame on."""
        return self.rollout(frames, 1, mould)[0][..., :3] - frames[:, -1, :, :3]
