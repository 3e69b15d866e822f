"""The contact model's cluster prefilter queries only the face samples that can touch: the force,
penetration and touched points are exactly those of querying every sample."""

from __future__ import annotations

import numpy as np
import pytest

from drapecell.core.contact.collision import MouldDistance, tool_geometry
from drapecell.core.contact.force import area_stiffness, face_contact
from drapecell.core.tools import tool_faces


@pytest.fixture(scope="module")
def scene():
    from helpers import MOULDS, host

    from drapecell.core.geometry.mesh import load_mesh
    from drapecell.core.robot import pose_from_xyz_rpy

    T = pose_from_xyz_rpy([-0.55, -0.3, 0.0], np.radians([0.0, 0.0, 90.0]))
    mesh = load_mesh(MOULDS / "omega_stringer.ply", pose=T)
    return host().offered("tool"), mesh, MouldDistance(mesh)


def _poses_on(mesh, rng, n: int) -> np.ndarray:
    """TCP poses at random mould points, z into the surface, pressed up to 3 mm or held up to 3 mm off, tilted."""
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    tri = f[rng.integers(0, len(f), n)]
    w = rng.dirichlet(np.ones(3), n)
    p = np.einsum("nk,nkj->nj", w, v[tri])
    nrm = np.cross(v[tri[:, 1]] - v[tri[:, 0]], v[tri[:, 2]] - v[tri[:, 0]])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    poses = np.tile(np.eye(4), (n, 1, 1))
    for k in range(n):
        z = -nrm[k] + 0.3 * rng.normal(size=3)
        z /= np.linalg.norm(z)
        x = np.cross(z, rng.normal(size=3))
        x /= np.linalg.norm(x)
        poses[k, :3, :3] = np.c_[x, np.cross(z, x), z]
        poses[k, :3, 3] = p[k] + rng.uniform(-0.003, 0.003) * nrm[k]
    return poses


def test_the_prefiltered_contact_is_the_contact_of_every_sample(scene):
    tools, mesh, mould = scene
    tool = tools["combined"]
    rng = np.random.default_rng(7)
    for spec in tool_faces(tool):
        geometry = tool_geometry(tool, spec)
        poses = _poses_on(mesh, rng, 60)
        fast = face_contact(geometry, poses, mould, area_stiffness(spec))
        full = face_contact(geometry, poses, mould, area_stiffness(spec), prefilter=False)
        assert fast.force_n.max() > 0.0  # the poses press: the check is not vacuous
        assert np.array_equal(fast.force_n, full.force_n)
        assert np.array_equal(fast.penetration_m, full.penetration_m)
        assert all(np.array_equal(a, b) for a, b in zip(fast.touched, full.touched))


def test_the_grouped_verdict_is_the_verdict_of_every_body_sample(scene):
    """A free move's check (the verdict only) skips whole groups of clusters clear of the mould:
    whether the tool touches is what looking at every one of its samples says."""
    from drapecell.core.contact.collision import ToolGeometry, body_clearance

    tools, mesh, mould = scene
    tool = tools["combined"]
    rng = np.random.default_rng(11)
    seen = set()
    for spec in tool_faces(tool):
        g = tool_geometry(tool, spec)
        whole = ToolGeometry(g.name, g.points, g.area, np.zeros(len(g.points), bool))  # every sample as body
        poses = _poses_on(mesh, rng, 16)
        poses[:, :3, 3] -= 0.02 * poses[:, :3, 2] * rng.uniform(0.0, 1.0, (16, 1))  # some lifted clear
        for T in poses:
            exhaustive = mould.query(whole.points @ T[:3, :3].T + T[:3, 3])[0].min()
            grouped = body_clearance(whole, T[None], mould, exact_m=0.0)
            assert grouped.ok == (exhaustive >= 0.0)
            assert grouped.ok == body_clearance(whole, T[None], mould, exact_m=0.0, groups=False).ok
            seen.add(grouped.ok)
        along = body_clearance(whole, poses, mould, exact_m=0.0)
        assert along.ok == body_clearance(whole, poses, mould, exact_m=0.0, groups=False).ok
    assert seen == {True, False}  # both verdicts occur: the check is not vacuous


def test_the_verdict_in_small_sample_batches_is_the_verdict_of_every_body_sample(scene, monkeypatch):
    """The verdict-only check queries a batch of its live parts' samples at a time, deepest part
    first, and stops at the first batch with a sample behind the mould: with batches of a few
    samples (many batches, an early stop in most touching poses) the verdict is still that of
    looking at every sample, and a reported depth is a real sample's."""
    from drapecell.core.contact import collision
    from drapecell.core.contact.collision import ToolGeometry, body_clearance

    tools, mesh, mould = scene
    tool = tools["combined"]
    rng = np.random.default_rng(13)
    monkeypatch.setattr(collision, "VERDICT_SAMPLES", 7)
    seen = set()
    for spec in tool_faces(tool):
        g = tool_geometry(tool, spec)
        whole = ToolGeometry(g.name, g.points, g.area, np.zeros(len(g.points), bool))
        poses = _poses_on(mesh, rng, 12)
        poses[:, :3, 3] -= 0.02 * poses[:, :3, 2] * rng.uniform(0.0, 1.0, (12, 1))
        for T in poses:
            world = whole.points @ T[:3, :3].T + T[:3, 3]
            exhaustive = mould.query(world)[0].min()
            batched = body_clearance(whole, T[None], mould, exact_m=0.0)
            assert batched.ok == (exhaustive >= 0.0)
            if not batched.ok:
                assert batched.min_distance_m >= exhaustive - 1e-12  # a sample's depth, not deeper than the deepest
                assert np.min(np.linalg.norm(world - batched.point, axis=1)) < 1e-12
            seen.add(batched.ok)
        along = body_clearance(whole, poses, mould, exact_m=0.0)
        assert along.ok == body_clearance(whole, poses, mould, exact_m=0.0, groups=False).ok
    assert seen == {True, False}


def test_a_pressed_face_gives_the_contact_models_forces_at_every_depth_it_is_asked(scene):
    """The depth search and the regulated path look again only at the samples that can press after
    a change of depth: every call's forces are face_contact's at those depths, to the bit."""
    from drapecell.core.contact.force import PressedFace

    tools, mesh, mould = scene
    tool = tools["combined"]
    rng = np.random.default_rng(5)
    pressing = 0
    for spec in tool_faces(tool):
        geometry = tool_geometry(tool, spec)
        poses = _poses_on(mesh, rng, 24)
        poses[:, :3, 3] -= 0.003 * poses[:, :3, 2]  # from 3 mm off the surface
        pressed = PressedFace(geometry, poses, poses[:, :3, 2], mould, area_stiffness(spec))
        depths = np.zeros(len(poses))
        for _ in range(8):  # up and down by up to 3 mm a call, as a search or a regulation moves them
            depths = np.clip(depths + rng.uniform(-0.003, 0.003, len(poses)), -0.002, 0.008)
            T = poses.copy()
            T[:, :3, 3] += depths[:, None] * poses[:, :3, 2]
            expected = face_contact(geometry, T, mould, area_stiffness(spec)).force_n
            assert np.array_equal(pressed.forces(depths), expected)
            pressing += int((expected > 0).sum())
    assert pressing > 50  # the faces pressed at many of the depths: the check is not vacuous
