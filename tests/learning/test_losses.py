"""Chamfer against brute force; the subset EMD's error against the exact EMD, measured."""

from __future__ import annotations

import itertools

import numpy as np
import torch
from drapecell.core.learning.losses import chamfer, emd_exact, emd_subset, motion_loss


def test_chamfer_matches_brute_force():
    g = torch.Generator().manual_seed(0)
    a, b = torch.rand(2, 40, 3, generator=g), torch.rand(2, 55, 3, generator=g)
    for i in range(2):
        d = ((a[i, :, None, :] - b[i, None, :, :]) ** 2).sum(-1).numpy()
        expected = 0.5 * (d.min(1).mean() + d.min(0).mean())
        assert abs(float(chamfer(a, b)[i]) - expected) < 1e-6
    assert float(chamfer(a, a).abs().max()) == 0.0


def test_exact_emd_is_the_optimal_matching_by_enumeration():
    g = torch.Generator().manual_seed(1)
    a, b = torch.rand(1, 6, 3, generator=g), torch.rand(1, 6, 3, generator=g)
    d = ((a[0, :, None] - b[0, None]) ** 2).sum(-1).numpy()
    best = min(d[np.arange(6), list(p)].mean() for p in itertools.permutations(range(6)))
    assert abs(float(emd_exact(a, b)[0]) - best) < 1e-6
    assert float(emd_exact(a, b[:, torch.randperm(6, generator=g)])[0]) == float(emd_exact(a, b)[0])


def test_subset_emd_error_against_exact():
    """Measured on a moved-scene pair (a plane of 512 points, a strip of it raised 2 cm, both
    resampled): matching independent random subsets overestimates the EMD, because a subset's
    points are sparser and must travel further — by about 1.3–3× at 128 of 512 points and less
    at 256. That is why training uses the exact EMD on the whole cloud at M ≤ 1024 (22 ms per
    cloud at 512) and the subset estimate only beyond; the bounds asserted are the measured ones."""
    rng = np.random.default_rng(2)

    def scene(shift: float) -> np.ndarray:
        p = rng.random((512, 3)) * [0.5, 0.5, 0.0]
        p[p[:, 0] > 0.4, 2] += shift
        return p

    a = torch.tensor(np.stack([scene(0.0) for _ in range(4)]), dtype=torch.float32)
    b = torch.tensor(np.stack([scene(0.02) for _ in range(4)]), dtype=torch.float32)
    exact = emd_exact(a, b)
    rel = {
        k: ((torch.stack([emd_subset(a, b, k, torch.Generator().manual_seed(s)) for s in range(5)]).mean(0) - exact) / exact).numpy()
        for k in (128, 256)
    }
    assert (rel[128] > 0).all() and (rel[128] < 3.2).all(), rel
    assert (rel[256] > 0).all() and (rel[256].mean() < rel[128].mean()) and (rel[256] < 2.0).all(), rel
    assert torch.equal(emd_subset(a, b, 512), exact)  # the whole cloud: exact


def test_loss_gradient_flows_to_the_prediction():
    g = torch.Generator().manual_seed(3)
    pred = torch.rand(2, 64, 3, generator=g, requires_grad=True)
    target = torch.rand(2, 64, 3, generator=g)
    motion_loss(pred, target, emd_points=32, generator=g).backward()
    assert pred.grad is not None and pred.grad.abs().sum() > 0
