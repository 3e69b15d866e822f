"""The predictors: shapes, permutation equivariance, the zero-initialised head, one training step."""

from __future__ import annotations

import pytest
import torch
from drapecell.core.learning.losses import chamfer, motion_loss
from drapecell.core.learning.models import ModelConfig, build_model, rollout

M = 128
VARIANTS = [ModelConfig(e, m, width=32, k=8, k_flow=8) for e in ("edgeconv", "pointnet2", "convpoint") for m in (False, True)]


def _batch(seed: int = 0, b: int = 2) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    frames = torch.rand(b, 4, M, 6, generator=g)
    frames[..., :3] *= 0.3
    return frames, torch.rand(b, 96, 6, generator=g)


def _perturb(model: torch.nn.Module) -> None:
    """Give the zero-initialised last layer weights, so the outputs are non-trivial."""
    g = torch.Generator().manual_seed(7)
    with torch.no_grad():
        model.last.weight.copy_(torch.randn(model.last.weight.shape, generator=g))


@pytest.mark.parametrize("cfg", VARIANTS, ids=lambda c: c.name)
def test_untrained_model_is_exactly_the_identity_and_shapes_hold(cfg):
    model = build_model(cfg)
    frames, mould = _batch()
    motion = model(frames, mould)
    assert motion.shape == (2, M, 3) and torch.equal(motion, torch.zeros_like(motion))
    steps = rollout(model, frames, 3, mould)
    assert len(steps) == 3 and all(torch.equal(s, frames[:, -1]) for s in steps)


@pytest.mark.parametrize("cfg", VARIANTS, ids=lambda c: c.name)
def test_per_point_motion_is_permutation_equivariant(cfg):
    model = build_model(cfg)
    _perturb(model)
    frames, mould = _batch(1)
    out = model(frames, mould)
    assert out.abs().max() > 0
    g = torch.Generator().manual_seed(5)
    perm_last = torch.randperm(M, generator=g)
    shuffled = frames.clone()
    shuffled[:, 3] = frames[:, 3, perm_last]
    for t in range(3):  # the earlier frames' and the mould's orders must not matter at all
        shuffled[:, t] = frames[:, t, torch.randperm(M, generator=g)]
    mould_shuffled = mould[:, torch.randperm(mould.shape[1], generator=g)]
    assert torch.allclose(model(shuffled, mould_shuffled), out[:, perm_last], atol=1e-6)


def test_mould_variant_needs_the_mould():
    with pytest.raises(ValueError, match="CAD"):
        build_model(ModelConfig("edgeconv", True, width=16, k=4, k_flow=4))(_batch()[0])


def test_one_training_step_reduces_the_loss_on_a_fixed_batch():
    """A toy batch whose last frame is shifted 1 cm in x to give the target."""
    torch.manual_seed(0)
    frames, _ = _batch(2)
    target = frames[:, -1, :, :3] + torch.tensor([0.01, 0.0, 0.0])
    model = build_model(ModelConfig("edgeconv", width=32, k=8, k_flow=8))
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=1e-4)

    def loss() -> torch.Tensor:
        return motion_loss(frames[:, -1, :, :3] + model(frames), target)

    before = loss()
    opt.zero_grad()
    before.backward()
    opt.step()
    after = loss()
    assert after.item() < before.item()
    with torch.no_grad():
        assert chamfer(frames[:, -1, :, :3] + model(frames), target).mean() < chamfer(frames[:, -1, :, :3], target).mean()


@pytest.mark.parametrize("cfg", [VARIANTS[0], VARIANTS[3]], ids=lambda c: c.name)
def test_rollout_reuses_frame_features_and_equals_calling_the_model_per_window(cfg):
    """The cached rollout (each frame's features computed once) is the plain autoregressive loop."""
    model = build_model(cfg)
    _perturb(model)
    frames, mould = _batch(3)
    cached = rollout(model, frames, 4, mould)
    window, plain = frames, []
    with torch.no_grad():
        for _ in range(4):
            nxt = window[:, -1].clone()
            nxt[..., :3] += model(window, mould)
            plain.append(nxt)
            window = torch.cat([window[:, 1:], nxt.unsqueeze(1)], 1)
    assert all(torch.allclose(a, b, atol=1e-7) for a, b in zip(cached, plain))
