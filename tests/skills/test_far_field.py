"""The far field's clear spheres are clear: every point of a sphere it shows clear lies in front of
the mould by at least the bound it gives, it never shows clear a sphere reaching under an open
rim, and each grid node's exact distance is computed once."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drapecell.core.contact.collision import MouldDistance
from drapecell.core.geometry.examples import MOULDS


@pytest.fixture(scope="module")
def moulds():
    return {name: MouldDistance(MOULDS[name](0.02).mesh) for name in ("dome", "tray", "propeller_blade")}


def _ball_points(rng, centre: np.ndarray, radius: float, n: int) -> np.ndarray:
    """Points filling the sphere: its centre, its surface and inside it."""
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    r = radius * np.r_[0.0, np.ones(n // 2), rng.uniform(0, 1, n - n // 2 - 1) ** (1 / 3)]
    return centre + u * r[:, None]


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**16), name=st.sampled_from(["dome", "tray", "propeller_blade"]), margin=st.floats(0.0, 0.02))
def test_a_sphere_shown_clear_is_clear_by_its_bound(moulds, seed, name, margin):
    mould = moulds[name]
    rng = np.random.default_rng(seed)
    lo, hi = mould.far.origin, mould.far.origin + (np.asarray(mould.far.shape) - 1) * 0.01
    centres = rng.uniform(lo - 0.05, hi + 0.05, (300, 3))
    radii = rng.uniform(0.002, 0.08, 300)
    clear, bound = mould.far.clear(centres, radii, margin)
    assert np.isnan(bound[~clear]).all()
    assert (bound[clear] > margin).all()
    for c, r, b in zip(centres[clear][:40], radii[clear][:40], bound[clear][:40]):
        d = mould.query(_ball_points(rng, c, r, 200))[0]
        assert d.min() >= b - 1e-5  # the bound holds (single-precision nodes, kept a micrometre short)


def test_a_sphere_reaching_under_an_open_rim_is_never_shown_clear(moulds):
    mould = moulds["dome"]  # a 700 mm plate with the dome on it: its rim is the plate's edge
    v = MOULDS["dome"](0.02).mesh.vertices
    x_rim, z_top = float(v[:, 0].max()), float(v[:, 2].min())
    rng = np.random.default_rng(3)
    for _ in range(200):
        r = rng.uniform(0.01, 0.08)
        centre = np.array([x_rim + rng.uniform(-0.5, 1.0) * r, rng.uniform(-0.2, 0.2), z_top + rng.uniform(-1.0, 0.5) * r])
        clear, _ = mould.far.clear(centre[None], np.array([r]), 0.0)
        pts = _ball_points(rng, centre, r, 400)
        if (mould.query(pts)[0] < 0).any():
            assert not clear[0]


def test_each_node_is_asked_of_the_mould_once():
    mould = MouldDistance(MOULDS["tray"](0.02).mesh)
    rng = np.random.default_rng(1)
    centres = rng.uniform(-0.4, 0.4, (500, 3))
    radii = np.full(500, 0.01)
    first = mould.far.clear(centres, radii, 0.0)
    computed = mould.far.nodes_computed
    assert 0 < computed <= 500
    again = mould.far.clear(centres, radii, 0.0)
    assert mould.far.nodes_computed == computed
    assert np.array_equal(first[0], again[0])
    assert np.array_equal(first[1][first[0]], again[1][again[0]])


def _swing(rng, mould_mesh, n: int) -> np.ndarray:
    """TCP poses of a straight swing between two random points above the mould, the tool turning
    on the way, some passing through the mould (z into the surface, roughly down)."""
    from scipy.spatial.transform import Rotation, Slerp

    v = mould_mesh.vertices
    lo, hi = v.min(axis=0), v.max(axis=0)
    a = rng.uniform(lo, hi) + [0, 0, rng.uniform(-0.02, 0.15)]
    b = rng.uniform(lo, hi) + [0, 0, rng.uniform(-0.02, 0.15)]
    down = Rotation.from_euler("x", np.pi)
    turns = Rotation.from_rotvec(rng.normal(0, 0.4, (2, 3))) * down
    s = np.linspace(0, 1, n)
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = Slerp([0, 1], turns)(s).as_matrix()
    poses[:, :3, 3] = a + s[:, None] * (b - a)
    return poses


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**16), name=st.sampled_from(["dome", "tray"]))
def test_a_motions_verdict_is_that_of_every_body_sample_at_every_pose(moulds, seed, name):
    """Whatever the far field and the probes skip, the verdict of a whole motion is that of
    querying every sample of the tool at every pose."""
    from drapecell.core.contact.collision import body_clearance, tool_geometry
    from drapecell.plugins.tools import combined

    tool = combined()
    whole = tool_geometry(tool, tool.face("stamp"))
    mesh = MOULDS[name](0.02).mesh
    poses = _swing(np.random.default_rng(seed), mesh, 60)
    mould = moulds[name]
    pts = np.einsum("kij,nj->kni", poses[:, :3, :3], whole.body) + poses[:, None, :3, 3]
    exhaustive = float(mould.query(pts.reshape(-1, 3))[0].min())
    verdict = body_clearance(whole, poses, mould, exact_m=0.0)
    assert verdict.ok == (exhaustive >= 0.0)
    if not verdict.ok:
        assert verdict.min_distance_m >= exhaustive - 1e-9
