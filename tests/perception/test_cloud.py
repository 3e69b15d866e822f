"""Preprocessing: deprojection, crop, clean-up, FPS — checked against brute force and geometry.

The fast paths (pixel window before deprojecting, duplicates skipped where pixels cannot collide,
FPS in phases) must compute exactly what the plain versions compute: the references here are the
plain versions written out."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from drapecell.core.perception.camera_model import Intrinsics, d455_depth, look_at
from drapecell.core.perception.cloud import (
    Box,
    _fps_loop,
    _pixels_can_collide,
    box_pixel_window,
    farthest_point_sample,
    rgbd_to_cloud,
    sample_cloud,
    unique_points,
    voxel_thin,
)


def brute_fps(p: np.ndarray, m: int, start: int) -> list[int]:
    chosen = [start]
    for _ in range(m - 1):
        d = np.min(((p[:, None, :] - p[None, chosen, :]) ** 2).sum(-1), axis=1)
        chosen.append(int(d.argmax()))
    return chosen


def plain_cloud(depth, color, intr, T, scale, box, extra):
    """The plain pipeline: every pixel deprojected, transformed, cropped, then de-duplicated."""
    v, u = np.nonzero(depth)
    z = depth[v, u].astype(np.float32) * np.float32(scale)
    cam = np.column_stack(
        [
            (u.astype(np.float32) - np.float32(intr.cx)) * (z / np.float32(intr.fx)),
            (v.astype(np.float32) - np.float32(intr.cy)) * (z / np.float32(intr.fy)),
            z,
        ]
    )
    T32 = T.astype(np.float32)
    xyz = cam @ T32[:3, :3].T + T32[:3, 3]
    keep = np.all((xyz >= np.float32(box.lo)) & (xyz <= np.float32(box.hi)), axis=1)
    cloud = np.concatenate([xyz[keep], color[v[keep], u[keep]].astype(np.float32) / 255.0], axis=1)
    cloud, first = unique_points(cloud)
    return cloud, extra[v[keep], u[keep]][first]


def scene(seed: int, scale: float = 0.25):
    """A random depth image of a bumpy surface seen from above (D455 optics at ``scale``)."""
    rng = np.random.default_rng(seed)
    intr = d455_depth(scale)
    T = look_at((0.02, -0.05, 1.0), (0.0, 0.0, 0.0))
    z = 0.8 + 0.2 * rng.random((intr.height, intr.width))
    depth = np.rint(z / 0.001).astype(np.uint16)
    depth[rng.random(depth.shape) < 0.1] = 0
    color = rng.integers(0, 256, (intr.height, intr.width, 3), dtype=np.uint8)
    return intr, T, depth, color


def test_fps_equals_brute_force_and_covers_the_cloud():
    rng = np.random.default_rng(1)
    p = rng.random((400, 3)).astype(np.float32)
    idx = farthest_point_sample(p, 40, start=7)
    assert idx.tolist() == brute_fps(p, 40, 7)
    sample = p[idx]
    pair = np.sqrt(((sample[:, None] - sample[None]) ** 2).sum(-1))
    cover = np.sqrt(((p[:, None] - sample[None]) ** 2).sum(-1)).min(axis=1).max()
    assert cover <= pair[np.triu_indices(40, 1)].min() + 1e-6  # FPS: no point farther than the closest pair


@settings(max_examples=25, deadline=None, derandomize=True)
@given(
    n=st.integers(300, 3000), frac=st.floats(0.01, 0.9), seed=st.integers(0, 2**16), flat=st.booleans(), grid=st.sampled_from([0, 20, 200])
)
def test_fast_fps_equals_the_plain_loop(n, frac, seed, flat, grid):
    """Same indices, same order, ties included (points on a coarse grid tie often)."""
    rng = np.random.default_rng(seed)
    p = rng.random((n, 3)).astype(np.float32) * np.float32([0.6, 0.4, 0.3])
    if flat:
        p[:, 2] = 0.0
    if grid:
        p = np.round(p * grid) / grid
    m = max(2, int(frac * n))
    start = int(rng.integers(n))
    assert np.array_equal(farthest_point_sample(p, m, start), _fps_loop(p, m, start))


def test_fast_fps_of_a_real_frame_is_the_plain_loop_and_is_a_cover():
    intr, T, depth, color = scene(3, scale=0.5)
    cloud, _ = rgbd_to_cloud(depth, color, intr, None, None, T, 0.001, Box((-0.5, -0.5, -0.5), (0.5, 0.5, 0.5)))
    xyz = cloud[voxel_thin(cloud[:, :3], 0.008), :3]
    idx = farthest_point_sample(xyz, 1024, 11)
    assert np.array_equal(idx, _fps_loop(xyz, 1024, 11))
    assert len(set(idx.tolist())) == 1024


def test_fps_of_a_small_cloud_repeats_to_fill_m():
    p = np.eye(3, dtype=np.float32)
    assert sorted(set(farthest_point_sample(p, 8).tolist())) == [0, 1, 2]
    assert len(farthest_point_sample(p, 8)) == 8


def test_unique_points_drops_duplicates_keeping_order():
    c = np.array([[0, 0, 0, 1, 1, 1], [1, 0, 0, 0, 0, 0], [0, 0, 0, 0.5, 0.5, 0.5]], dtype=np.float32)
    out, kept = unique_points(c)
    assert kept.tolist() == [0, 1] and out.shape == (2, 6)


def test_cloud_drops_missing_depth_and_crops_to_the_box():
    intr = Intrinsics(4, 2, 2.0, 2.0, 1.5, 0.5)
    depth = np.array([[1000, 0, 1000, 2000], [1000, 1000, 1000, 1000]], dtype=np.uint16)
    color = np.full((2, 4, 3), 200, np.uint8)
    T = np.eye(4)
    cloud, carried = rgbd_to_cloud(
        depth, color, intr, None, None, T, 0.001, Box((-1, -1, 0.5), (1, 1, 1.5)), extra=np.arange(8).reshape(2, 4)
    )
    assert len(cloud) == 6  # one missing, one beyond the box
    assert sorted(carried.tolist()) == [0, 2, 4, 5, 6, 7]
    u, v = 0, 0  # pixel (0, 0) at z = 1 m → x = (0 − 1.5) / 2
    assert np.allclose(cloud[carried.tolist().index(0), :3], [(u - 1.5) / 2.0, (v - 0.5) / 2.0, 1.0])
    assert np.allclose(cloud[:, 3:], 200 / 255.0)


@settings(max_examples=15, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**16), lo=st.tuples(*[st.floats(-0.4, 0.0)] * 3), size=st.tuples(*[st.floats(0.05, 0.6)] * 3))
def test_cloud_is_the_plain_pipeline_exactly(seed, lo, size):
    """Pixel window, depth range and skipped duplicate check change nothing: same points, bit for
    bit, same order, and every point finite, inside the box and unique."""
    intr, T, depth, color = scene(seed)
    box = Box(lo, tuple(a + b for a, b in zip(lo, size)))
    extra = np.arange(depth.size).reshape(depth.shape)
    cloud, carried = rgbd_to_cloud(depth, color, intr, None, None, T, 0.001, box, extra)
    ref, ref_carried = plain_cloud(depth, color, intr, T, 0.001, box, extra)
    assert np.array_equal(cloud, ref) and np.array_equal(carried, ref_carried)
    assert np.isfinite(cloud).all() and box.contains(cloud[:, :3]).all()
    assert len(unique_points(cloud)[0]) == len(cloud)


def test_pixel_window_holds_every_pixel_that_lands_in_the_box():
    intr, T, depth, color = scene(5)
    box = Box((-0.1, -0.2, -0.05), (0.25, 0.1, 0.2))
    _, carried = plain_cloud(depth, color, intr, T, 0.001, box, np.arange(depth.size).reshape(depth.shape))
    v, u = np.divmod(carried, intr.width)
    w = box_pixel_window(box, intr, T, 0.001)
    assert len(carried) > 100
    assert (v >= w.v0).all() and (v < w.v1).all() and (u >= w.u0).all() and (u < w.u1).all()
    assert (depth[v, u] >= w.d_lo).all() and (depth[v, u] <= w.d_hi).all()
    assert (w.v1 - w.v0) * (w.u1 - w.u0) < 0.8 * depth.size  # and it does skip pixels


def test_duplicates_near_the_camera_are_still_dropped():
    """Closer than the collision bound, neighbouring pixels can share a 0.1 mm cell: the
    quantised check runs there, and the result is the plain pipeline's."""
    intr = Intrinsics(8, 6, 2000.0, 2000.0, 3.5, 2.5)  # narrow pixels: 0.05 mm apart at 0.1 m
    assert _pixels_can_collide(intr, 0.1, 1e-4) and not _pixels_can_collide(d455_depth(), 0.4, 1e-4)
    depth = np.full((6, 8), 100, np.uint16)  # 0.1 m away
    color = np.zeros((6, 8, 3), np.uint8)
    extra = np.arange(48).reshape(6, 8)
    box = Box((-1, -1, -1), (1, 1, 1))
    cloud, carried = rgbd_to_cloud(depth, color, intr, None, None, np.eye(4), 0.001, box, extra)
    ref, ref_carried = plain_cloud(depth, color, intr, np.eye(4), 0.001, box, extra)
    assert len(ref) < 48 and np.array_equal(cloud, ref) and np.array_equal(carried, ref_carried)


def test_colour_from_the_other_camera_is_the_aligned_colour():
    from drapecell.core.perception.align import align_color_to_depth, deproject
    from drapecell.core.perception.camera_model import color_from_depth_camera, d455_color

    intr, T, depth, _ = scene(7)
    ci = d455_color(0.25)
    color = np.random.default_rng(7).integers(0, 256, (ci.height, ci.width, 3), dtype=np.uint8)
    T_dc = color_from_depth_camera()
    box = Box((-0.4, -0.3, -0.1), (0.4, 0.3, 0.3))
    aligned = align_color_to_depth(deproject(depth, intr, 0.001), color, ci, T_dc)
    extra = np.arange(depth.size).reshape(depth.shape)
    a, ca = rgbd_to_cloud(depth, color, intr, ci, T_dc, T, 0.001, box, extra)
    b, cb = rgbd_to_cloud(depth, aligned, intr, None, None, T, 0.001, box, extra)
    assert np.array_equal(a, b) and np.array_equal(ca, cb)


@settings(max_examples=20, deadline=None, derandomize=True)
@given(n=st.integers(1, 4000), m=st.sampled_from([16, 128, 512]), seed=st.integers(0, 2**16), voxel=st.sampled_from([None, 0.008, 0.05]))
def test_sample_cloud_properties(n, m, seed, voxel):
    """M rows of the cloud; no repeats while the cloud has M distinct points; seeded."""
    rng = np.random.default_rng(seed)
    cloud = np.concatenate([rng.random((n, 3)) * 0.5, rng.random((n, 3))], axis=1).astype(np.float32)
    a, _ = sample_cloud(cloud, m, voxel, rng=np.random.default_rng(seed))
    b, _ = sample_cloud(cloud, m, voxel, rng=np.random.default_rng(seed))
    assert a.shape == (m, 6) and np.array_equal(a, b)
    rows = {tuple(r) for r in cloud}
    assert {tuple(r) for r in a} <= rows
    assert len({tuple(r) for r in a}) == min(m, len(rows))


def test_sample_cloud_is_m_points_of_the_cloud_and_seeded():
    rng = np.random.default_rng(0)
    cloud = np.concatenate([rng.random((5000, 3)) * 0.5, rng.random((5000, 3))], axis=1).astype(np.float32)
    a, _ = sample_cloud(cloud, 256, rng=np.random.default_rng(3))
    b, _ = sample_cloud(cloud, 256, rng=np.random.default_rng(3))
    assert a.shape == (256, 6) and np.array_equal(a, b)
    assert {tuple(r) for r in a} <= {tuple(r) for r in cloud}
