"""The rigid-motion baseline: segmentation off the mould, ICP, constant-twist extrapolation."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from drapecell.core.learning.rigid import (
    MouldSurface,
    RigidConfig,
    extrapolate,
    icp,
    aligned_step,
    kabsch,
    metric_for,
    rigid_rollout,
    root,
    tool_points,
    tool_step,
)
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation


def _pose(rotvec, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


def _mould(rng: np.random.Generator, n: int = 400) -> np.ndarray:
    """A curved plate 0.4 m square (z = 0.05 sin(πx/0.4)), sparse like a dataset's CAD cloud."""
    xy = rng.uniform(-0.2, 0.2, (n, 2))
    return np.column_stack([xy, 0.05 * np.cos(np.pi * xy[:, 0] / 0.4)])


def _box_surface(rng: np.random.Generator, lo, hi, n: int) -> np.ndarray:
    """n points uniformly on the faces of the box [lo, hi] (area-weighted)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    size = hi - lo
    areas = np.array([size[1] * size[2], size[0] * size[2], size[0] * size[1]]).repeat(2)
    face = rng.choice(6, n, p=areas / areas.sum())
    pts = rng.uniform(lo, hi, (n, 3))
    axis, side = face // 2, face % 2
    pts[np.arange(n), axis] = np.where(side == 1, hi[axis], lo[axis])
    return pts


def _tool_surface(rng: np.random.Generator, n: int = 4000) -> np.ndarray:
    """A dense cloud on an asymmetric tool body's surface (a 60 × 30 × 20 mm block with a 40 mm
    handle off its centre), in its own frame; each frame of a recording samples it afresh."""
    block = _box_surface(rng, [-0.03, -0.015, 0.0], [0.03, 0.015, 0.02], n)
    handle = _box_surface(rng, [0.01, -0.005, 0.02], [0.02, 0.005, 0.06], n // 3)
    return np.concatenate([block, handle])


def test_kabsch_recovers_a_transform_exactly():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(50, 3))
    T = _pose([0.3, -0.2, 0.5], [0.1, 0.02, -0.3])
    assert np.allclose(kabsch(a, a @ T[:3, :3].T + T[:3, 3]), T, atol=1e-10)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-0.3, 0.3), min_size=3, max_size=3), st.lists(st.floats(-0.02, 0.02), min_size=3, max_size=3), st.integers(1, 5))
def test_root_is_an_exact_nth_root(rotvec, t, n):
    S = _pose(rotvec, t)
    T = np.linalg.matrix_power(S, n)
    assert np.allclose(root(T, n), S, atol=1e-9)


def test_points_on_the_mould_and_the_table_are_not_the_tool():
    rng = np.random.default_rng(1)
    cad = _mould(rng)
    surface = MouldSurface(cad)
    on_mould = _mould(rng, 300) + rng.normal(0, 0.002, (300, 3))  # fresh samples of the surface, with noise
    table = np.column_stack([rng.uniform(-0.3, 0.3, (50, 2)), np.full(50, cad[:, 2].min())])
    above = _tool_surface(rng, 300) + [0.0, 0.0, 0.10]
    assert not tool_points(on_mould, surface).any() and not tool_points(table, surface).any()
    assert tool_points(above, surface).all()


def test_a_synthetic_rigid_motion_is_recovered_from_resampled_frames():
    """A tool screwing over a mould at a constant twist (3 mm and 1° a frame), every frame sampled
    afresh with sensor noise, some of the mould in view: the step ICP finds is the true one, and its
    extrapolation ten frames on lands near where the tool truly is."""
    rng = np.random.default_rng(2)
    cad = _mould(rng)
    step = _pose(np.radians([0.0, 0.0, 1.0]), [0.003, -0.001, -0.0005])
    start = _pose([0.0, 0.0, 0.3], [-0.05, 0.02, 0.12])
    body = _tool_surface(rng)
    frames, poses = [], []
    for f in range(4 + 10):
        pose = np.linalg.matrix_power(step, f) @ start
        pts = body[rng.choice(len(body), 150, replace=False)]
        tool = pts @ pose[:3, :3].T + pose[:3, 3] + rng.normal(0, 0.0005, (150, 3))
        frames.append(np.concatenate([tool, _mould(rng, 362)]))
        poses.append(pose)
    frames = np.stack(frames)
    surface = MouldSurface(cad)
    got, mask = tool_step(frames[:4], surface)
    assert mask.sum() == 150 and mask[:150].all()
    # 150 noisy points on a 6 cm tool: the step is found to a fraction of a degree ...
    assert np.degrees(np.linalg.norm(Rotation.from_matrix(got[:3, :3] @ step[:3, :3].T).as_rotvec())) < 1.0
    # ... and the extrapolated tool points ten frames on are within 15 % of the true travel of
    # where those same points truly are (the identity's error is the whole travel)
    pred = rigid_rollout(frames[None, :4], cad[None], 10)[0]
    T = poses[13] @ np.linalg.inv(poses[3])
    truth = frames[3, :150] @ T[:3, :3].T + T[:3, 3]
    travel = np.linalg.norm(truth - frames[3, :150], axis=-1).mean()
    assert travel > 0.03 and np.linalg.norm(pred[9, :150] - truth, axis=-1).mean() < 0.15 * travel
    assert np.array_equal(pred[:, 150:], np.repeat(frames[3:4, 150:], 10, 0))  # the mould stays


def test_icp_aligns_a_shifted_shape_without_correspondences():
    rng = np.random.default_rng(3)
    body = _tool_surface(rng)
    T = _pose([0.02, -0.03, 0.1], [0.01, 0.005, -0.004])
    a = body[rng.choice(len(body), 300, replace=False)]
    b = body[rng.choice(len(body), 300, replace=False)] @ T[:3, :3].T + T[:3, 3]
    got = icp(a, b)
    assert np.linalg.norm(got[:3, 3] - T[:3, 3]) < 1e-3


def test_too_few_tool_points_is_no_motion():
    rng = np.random.default_rng(4)
    cad = _mould(rng)
    frames = np.stack([_mould(rng, 200) for _ in range(4)])
    step, mask = tool_step(frames, MouldSurface(cad), RigidConfig())
    assert np.array_equal(step, np.eye(4)) and mask.sum() < RigidConfig().min_points
    assert np.array_equal(extrapolate(frames[-1], mask, step, 3), np.repeat(frames[-1:], 3, 0))


@pytest.mark.parametrize("span", [1, 3])
def test_span_one_and_three_agree_on_a_noise_free_motion(span):
    rng = np.random.default_rng(5)
    cad = _mould(rng)
    body = _tool_surface(rng, 600)[:400] + [0.0, 0.0, 0.15]
    step = _pose([0.0, 0.01, 0.0], [0.002, 0.0, 0.0])
    frames = np.stack(
        [np.concatenate([body @ np.linalg.matrix_power(step, f)[:3, :3].T + np.linalg.matrix_power(step, f)[:3, 3], cad]) for f in range(4)]
    )
    got, _ = tool_step(frames, MouldSurface(cad), RigidConfig(span=span))
    assert np.allclose(got, step, atol=1e-6)


def test_a_sparse_tool_cloud_gets_its_translation_and_an_implausible_step_is_no_motion():
    """A dataset's 512-point clouds hold 15–40 tool points: too few for a rotation, so ICP fits
    the translation alone; a step faster than a hand moves (here 5 cm a frame) is a mismatch."""
    rng = np.random.default_rng(6)
    cfg = RigidConfig()
    body = _tool_surface(rng)
    a = body[rng.choice(len(body), 30, replace=False)]
    b = body[rng.choice(len(body), 30, replace=False)] + [0.009, -0.003, 0.0]
    assert metric_for(30, 30, cfg) == "translation" and metric_for(80, 200, cfg) == "point" and metric_for(150, 150, cfg) == "plane"
    step = aligned_step(a, b, 3, cfg)
    assert np.allclose(step[:3, :3], np.eye(3)) and np.linalg.norm(step[:3, 3] - [0.003, -0.001, 0.0]) < 1.5e-3
    assert np.array_equal(aligned_step(a, a + [0.15, 0.0, 0.0], 3, cfg), np.eye(4))


def _scene(seed: int, n_tool: int = 150, frames: int = 4):
    """Frames 1 × F × N × 6 of the screwing tool over the plate, and the plate's CAD cloud 1 × K × 6."""
    rng = np.random.default_rng(seed)
    cad = _mould(rng)
    step = _pose(np.radians([0.0, 0.0, 1.0]), [0.003, -0.001, -0.0005])
    start = _pose([0.0, 0.0, 0.3], [-0.05, 0.02, 0.12])
    body = _tool_surface(rng)
    out = []
    for f in range(frames):
        pose = np.linalg.matrix_power(step, f) @ start
        pts = body[rng.choice(len(body), n_tool, replace=False)] @ pose[:3, :3].T + pose[:3, 3]
        out.append(np.concatenate([pts, _mould(rng, 362)]))
    rgb = lambda x: np.concatenate([x, np.full(x.shape, 0.5)], -1)[None].astype(np.float32)  # noqa: E731
    return torch.from_numpy(rgb(np.stack(out))), torch.from_numpy(rgb(cad))


def _rigid_flow():
    from drapecell.core.learning.models import ModelConfig, build_model

    return build_model(ModelConfig("edgeconv", True, width=32, k=8, arch="rigid-flow"))


def test_an_untrained_rigid_flow_model_is_exactly_the_rigid_baseline():
    from drapecell.core.learning.models import rollout

    frames, cad = _scene(7)
    model = _rigid_flow()
    with torch.no_grad():
        out = rollout(model, frames, 10, cad)
    base = rigid_rollout(frames.numpy(), cad.numpy(), 10)[0]
    assert len(out) == 10 and all(o.shape == (1, 512, 6) for o in out)
    assert max(float((o[0, :, :3].double() - torch.from_numpy(b)).abs().max()) for o, b in zip(out, base)) < 1e-6
    assert not np.allclose(base[-1], frames[0, -1, :, :3].numpy())  # and the baseline did move the tool


def test_the_rigid_flow_heads_learn_and_keep_the_tool_rigid():
    """Gradients reach both zero-initialised heads, and after a step the tool points still move
    as one rigid body (pairwise distances kept), the others by the residual flow."""
    from drapecell.core.learning.models import rollout

    frames, cad = _scene(8)
    model = _rigid_flow()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    target = frames[:, -1, :, :3] + torch.tensor([0.0, 0.004, 0.0])  # everything 4 mm further in y
    losses = []
    for _ in range(3):
        pred = rollout(model, frames, 2, cad)[0][..., :3]
        loss = (pred - target).pow(2).sum(-1).mean() * 1e4
        opt.zero_grad()
        loss.backward()
        assert model.se3_last.weight.grad.abs().sum() > 0 and model.flow_last.weight.grad.abs().sum() > 0
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < losses[0]
    with torch.no_grad():
        pred = rollout(model, frames, 3, cad)[2][0, :150, :3].double()
    last = frames[0, -1, :150, :3].double()
    assert torch.allclose(torch.cdist(pred, pred), torch.cdist(last, last), atol=1e-5)


def test_rigid_flow_is_permutation_equivariant():
    from drapecell.core.learning.models import rollout

    frames, cad = _scene(9)
    model = _rigid_flow()
    g = torch.Generator().manual_seed(7)
    with torch.no_grad():
        model.se3_last.weight.copy_(torch.randn(model.se3_last.weight.shape, generator=g) * 0.1)
        model.flow_last.weight.copy_(torch.randn(model.flow_last.weight.shape, generator=g) * 0.1)
        out = rollout(model, frames, 3, cad)
        perm = torch.randperm(frames.shape[2], generator=g)
        shuffled = frames.clone()
        shuffled[:, 3] = frames[:, 3, perm]
        for t in range(3):
            shuffled[:, t] = frames[:, t, torch.randperm(frames.shape[2], generator=g)]
        again = rollout(model, shuffled, 3, cad[:, torch.randperm(cad.shape[1], generator=g)])
    assert all(torch.allclose(a, b[:, perm], atol=2e-5) for a, b in zip(again, out))


def test_rigid_flow_needs_the_mould():
    from drapecell.core.learning.models import ModelConfig, build_model

    with pytest.raises(ValueError, match="mould"):
        build_model(ModelConfig("edgeconv", False, arch="rigid-flow"))
    with pytest.raises(ValueError, match="arch"):
        build_model(ModelConfig("edgeconv", True, arch="transformer"))
