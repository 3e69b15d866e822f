"""Neighbour search and gathering for point networks, plain torch (no compiled extensions).

Indices are found without gradient (``torch.cdist`` + ``topk``); features are gathered after, so
autograd only sees the gathers (the cheap way on 2 cores).
"""

from __future__ import annotations

from itertools import pairwise

import torch


def knn(query: torch.Tensor, ref: torch.Tensor, k: int) -> torch.Tensor:
    """B × N × k indices of the k nearest ``ref`` points (B × K × D) to each ``query`` point (B × N × D)."""
    with torch.no_grad():
        return torch.cdist(query, ref).topk(min(k, ref.shape[1]), dim=-1, largest=False).indices


def gather(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """x (B × K × C) at index (B × N × k) → B × N × k × C.

    Rows are copied with ``index_select`` on the flattened batch: the same values as
    ``torch.gather`` with an index expanded over the channels, at half its CPU time (measured at
    2048 × 16 × 64 on one core), as it copies whole rows instead of single elements."""
    b, n, k = index.shape
    flat = (index + torch.arange(b, device=index.device).view(b, 1, 1) * x.shape[1]).reshape(-1)
    return x.reshape(b * x.shape[1], x.shape[-1]).index_select(0, flat).reshape(b, n, k, x.shape[-1])


def farthest_points(xyz: torch.Tensor, m: int) -> torch.Tensor:
    """B × m indices by farthest-point sampling, started at the point farthest from the centroid, so
    the choice depends on the geometry and not on the points' order (keeps the networks
    permutation-equivariant for points in general position)."""
    with torch.no_grad():
        b, n, _ = xyz.shape
        out = torch.zeros(b, m, dtype=torch.long, device=xyz.device)
        far = (xyz - xyz.mean(1, keepdim=True)).pow(2).sum(-1).argmax(-1)
        dist = torch.full((b, n), float("inf"), device=xyz.device)
        rows = torch.arange(b, device=xyz.device)
        for i in range(m):
            out[:, i] = far
            dist = torch.minimum(dist, (xyz - xyz[rows, far].unsqueeze(1)).pow(2).sum(-1))
            far = dist.argmax(-1)
        return out


def mlp(sizes: list[int], last_act: bool = True) -> torch.nn.Sequential:
    """Point-wise MLP (Linear + LeakyReLU), GroupNorm-free so a batch of one behaves like any other."""
    layers: list[torch.nn.Module] = []
    for i, (a, b) in enumerate(pairwise(sizes)):
        layers.append(torch.nn.Linear(a, b))
        if last_act or i < len(sizes) - 2:
            layers.append(torch.nn.LeakyReLU(0.2))
    return torch.nn.Sequential(*layers)
