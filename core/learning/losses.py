"""Point-cloud losses: Chamfer distance and earth mover's distance (EMD), in plain torch + scipy.

Definitions follow Deng & Zakhor's code: CD is half the symmetric mean of
squared nearest-neighbour distances [m²]; EMD is the per-point mean of squared distances under the
optimal one-to-one matching [m²]. Nearest neighbours and the matching are found without gradient and
the distances gathered after, so the backward pass only sees an M × 3 gather (the cost note there).

The exact EMD (Hungarian, ``scipy.optimize.linear_sum_assignment``) costs 22 ms at 512 points and
0.56 s at 2048. Training uses it on the whole cloud up to ``emd_points`` (1024 by default); beyond
that, on random subsets of that many points of each cloud. Matching sparser subsets overestimates
the EMD (measured in ``tests/learning/test_losses.py``: 1.3–3× at 128 of 512 points), so the
subset is a fallback for large M, not an equivalent.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment


def _nn_index(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """For each point of a (B × N × 3), the index of its nearest point in b (B × K × 3); no gradient."""
    with torch.no_grad():
        return torch.cdist(a, b).argmin(dim=-1)


def _gather(points: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    return torch.gather(points, 1, index.unsqueeze(-1).expand(-1, -1, points.shape[-1]))


def chamfer(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Per-batch-item Chamfer distance [m²], B: ½(mean_i min_j |a_i − b_j|² + mean_j min_i |b_j − a_i|²)."""
    d_ab = ((a - _gather(b, _nn_index(a, b))) ** 2).sum(-1).mean(-1)
    d_ba = ((b - _gather(a, _nn_index(b, a))) ** 2).sum(-1).mean(-1)
    return 0.5 * (d_ab + d_ba)


def emd_exact(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Per-batch-item EMD [m²] of equal-size clouds (B × N × 3), exact matching by the Hungarian method."""
    if a.shape != b.shape:
        raise ValueError(f"EMD needs equal-size clouds, got {tuple(a.shape)} and {tuple(b.shape)}")
    with torch.no_grad():
        cost = torch.cdist(a, b).pow(2).double().cpu().numpy()
    cols = np.stack([linear_sum_assignment(c)[1] for c in cost])
    matched = _gather(b, torch.as_tensor(cols, device=a.device))
    return ((a - matched) ** 2).sum(-1).mean(-1)


def emd_subset(a: torch.Tensor, b: torch.Tensor, subset: int = 256, generator: torch.Generator | None = None) -> torch.Tensor:
    """EMD [m²] estimated by exactly matching ``subset`` random points of a with as many of b."""
    n, nb = a.shape[1], b.shape[1]
    if subset >= n and n == nb:
        return emd_exact(a, b)
    k = min(subset, n, nb)
    ia = torch.stack([torch.randperm(n, generator=generator)[:k] for _ in range(a.shape[0])])
    ib = torch.stack([torch.randperm(nb, generator=generator)[:k] for _ in range(b.shape[0])])
    return emd_exact(_gather(a, ia.to(a.device)), _gather(b, ib.to(b.device)))


def correspondence_loss(pred: torch.Tensor, true: torch.Tensor) -> torch.Tensor:
    """Batch mean of the per-point squared error [m²] against known correspondences (B × N × 3 each).

    The paper had none (independently resampled frames), but the simulator knows where each point
    of frame t truly is later (the tool's points moved rigidly with its flange, the rest still), so
    this is ordinary supervised regression on labels the recordings carry, not a peek at test data.
    """
    return (pred - true).pow(2).sum(-1).mean()


def motion_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    alpha: float = 1.0,
    beta: float = 0.02,
    emd_points: int = 1024,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """α·CD + β·EMD, batch mean [m²]; the weights are Deng & Zakhor's (1.0, 0.02)."""
    loss = alpha * chamfer(pred, target).mean()
    if beta:
        loss = loss + beta * emd_subset(pred, target, emd_points, generator).mean()
    return loss
