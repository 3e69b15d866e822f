"""Per-frame point feature extractors: EdgeConv, PointNet++ set abstraction, ConvPoint.

Each maps one frame (xyz B × N × 3 [m], features B × N × C) to per-point features B × N × F, and is
permutation-equivariant: reordering a frame's points reorders its outputs the same way.
"""

from __future__ import annotations

from itertools import pairwise

import torch
from torch import nn

from .common import farthest_points, gather, knn, mlp


class EdgeConv(nn.Module):
    """One EdgeConv layer (Wang et al.): h_i = max_j act(Θ(x_j − x_i) + Φ x_i) over k neighbours.

    With one linear layer this is Θx_j + (Φ − Θ)x_i, so every point is projected once and the max
    is taken over the projections (exact, and ~6× cheaper on CPU than building N × k × 2C edge
    features). LeakyReLU is monotone, so it commutes with the max.
    """

    def __init__(self, c_in: int, c_out: int, k: int = 16) -> None:
        super().__init__()
        self.k = k
        self.theta = nn.Linear(c_in, c_out, bias=False)
        self.phi = nn.Linear(c_in, c_out)
        self.act = nn.LeakyReLU(0.2)

    def forward(self, x: torch.Tensor, neighbours_of: torch.Tensor | None = None, idx: torch.Tensor | None = None) -> torch.Tensor:
        """x: B × N × C; neighbours found in ``neighbours_of`` (B × N × D), or given as ``idx``
        (B × N × k, a graph built once and shared by several layers) → B × N × c_out."""
        if idx is None:
            if neighbours_of is None:
                raise ValueError("EdgeConv needs the points to find neighbours in, or their indices")
            idx = knn(neighbours_of, neighbours_of, self.k)
        pj = self.theta(x)
        return self.act(self.phi(x) - pj + gather(pj, idx).amax(dim=2))


class EdgeConvNet(nn.Module):
    """DGCNN-style stack: first layer's graph on xyz, later layers' graphs in feature space."""

    def __init__(self, c_in: int, widths: tuple[int, ...] = (32, 64), out: int = 64, k: int = 16) -> None:
        super().__init__()
        sizes = (c_in + 3,) + widths
        self.layers = nn.ModuleList(EdgeConv(a, b, k) for a, b in pairwise(sizes))
        self.out = mlp([sum(widths), out])
        self.out_dim = out

    def forward(self, xyz: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        x, skips = torch.cat([xyz, feat], -1), []
        for i, layer in enumerate(self.layers):
            x = layer(x, xyz if i == 0 else x)
            skips.append(x)
        return self.out(torch.cat(skips, -1))


class SetAbstraction(nn.Module):
    """PointNet++ set abstraction: FPS centroids, k nearest points each, shared MLP on
    (relative xyz, features), max-pooled."""

    def __init__(self, c_in: int, widths: list[int], ratio: int = 4, k: int = 16) -> None:
        super().__init__()
        self.ratio, self.k = ratio, k
        self.mlp = mlp([c_in + 3] + widths)

    def forward(self, xyz: torch.Tensor, feat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        centre_idx = farthest_points(xyz, max(1, xyz.shape[1] // self.ratio))
        centres = gather(xyz, centre_idx.unsqueeze(-1)).squeeze(2)
        idx = knn(centres, xyz, self.k)
        grouped = torch.cat([gather(xyz, idx) - centres.unsqueeze(2), gather(feat, idx)], -1)
        return centres, self.mlp(grouped).amax(dim=2)


def interpolate(xyz: torch.Tensor, centres: torch.Tensor, feat: torch.Tensor, k: int = 3) -> torch.Tensor:
    """PointNet++ feature propagation: inverse-distance weights of the k nearest centres."""
    idx = knn(xyz, centres, k)
    d2 = (gather(centres, idx) - xyz.unsqueeze(2)).pow(2).sum(-1)
    w = 1.0 / (d2 + 1e-8)
    return (gather(feat, idx) * (w / w.sum(-1, keepdim=True)).unsqueeze(-1)).sum(2)


class PointNet2(nn.Module):
    """Two set-abstraction levels (N/4, N/16 centres) and feature propagation back to every point."""

    def __init__(self, c_in: int, out: int = 64, k: int = 16) -> None:
        super().__init__()
        self.sa1 = SetAbstraction(c_in, [32, 64], 4, k)
        self.sa2 = SetAbstraction(64, [64, 96], 4, k)
        self.fp2 = mlp([64 + 96, 64])
        self.fp1 = mlp([c_in + 3 + 64, out])
        self.out_dim = out

    def forward(self, xyz: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        c1, f1 = self.sa1(xyz, feat)
        c2, f2 = self.sa2(c1, f1)
        f1 = self.fp2(torch.cat([f1, interpolate(c1, c2, f2)], -1))
        return self.fp1(torch.cat([xyz, feat, interpolate(xyz, c1, f1)], -1))


class ConvPointLayer(nn.Module):
    """ConvPoint (Boulch): a continuous kernel of K learned kernel points. A neighbour's offset,
    scaled by the neighbourhood's radius, is compared with every kernel point; a small MLP turns
    those distances into K weights; features are summed per kernel point and mixed linearly."""

    def __init__(self, c_in: int, c_out: int, kernel: int = 12, k: int = 16, seed: int = 0) -> None:
        super().__init__()
        self.k = k
        g = torch.Generator().manual_seed(seed)
        pts = torch.randn(kernel, 3, generator=g)
        self.kernel = nn.Parameter(pts / pts.norm(dim=-1, keepdim=True) * torch.rand(kernel, 1, generator=g))
        self.weights = mlp([kernel, 2 * kernel, kernel])
        self.mix = nn.Linear(kernel * c_in, c_out)
        self.act = nn.LeakyReLU(0.2)

    def forward(self, xyz: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        idx = knn(xyz, xyz, self.k)
        rel = gather(xyz, idx) - xyz.unsqueeze(2)  # B × N × k × 3
        rel = rel / (rel.norm(dim=-1).amax(-1, keepdim=True).unsqueeze(-1) + 1e-9)
        dist = (rel.unsqueeze(3) - self.kernel).norm(dim=-1)  # B × N × k × K
        w = self.weights(dist)
        summed = torch.einsum("bnkq,bnkc->bnqc", w, gather(feat, idx)) / idx.shape[-1]
        return self.act(self.mix(summed.flatten(-2)))


class ConvPointNet(nn.Module):
    def __init__(self, c_in: int, widths: tuple[int, ...] = (32, 64), out: int = 64, k: int = 16) -> None:
        super().__init__()
        sizes = (c_in + 3,) + widths
        self.layers = nn.ModuleList(ConvPointLayer(a, b, k=k, seed=i) for i, (a, b) in enumerate(pairwise(sizes)))
        self.out = mlp([sum(widths), out])
        self.out_dim = out

    def forward(self, xyz: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        x, skips = torch.cat([xyz, feat], -1), []
        for layer in self.layers:
            x = layer(xyz, x)
            skips.append(x)
        return self.out(torch.cat(skips, -1))


EXTRACTORS: dict[str, type[nn.Module]] = {"edgeconv": EdgeConvNet, "pointnet2": PointNet2, "convpoint": ConvPointNet}
