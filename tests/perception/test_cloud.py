"""Preprocessing: deprojection, crop, clean-up, FPS — checked against brute force and geometry."""

from __future__ import annotations

import numpy as np

from drapecell.core.perception.camera_model import Intrinsics
from drapecell.core.perception.cloud import Box, farthest_point_sample, rgbd_to_cloud, sample_cloud, unique_points


def brute_fps(p: np.ndarray, m: int, start: int) -> list[int]:
    chosen = [start]
    for _ in range(m - 1):
        d = np.min(((p[:, None, :] - p[None, chosen, :]) ** 2).sum(-1), axis=1)
        chosen.append(int(d.argmax()))
    return chosen


def test_fps_equals_brute_force_and_covers_the_cloud():
    rng = np.random.default_rng(1)
    p = rng.random((400, 3)).astype(np.float32)
    idx = farthest_point_sample(p, 40, start=7)
    assert idx.tolist() == brute_fps(p, 40, 7)
    sample = p[idx]
    pair = np.sqrt(((sample[:, None] - sample[None]) ** 2).sum(-1))
    cover = np.sqrt(((p[:, None] - sample[None]) ** 2).sum(-1)).min(axis=1).max()
    assert cover <= pair[np.triu_indices(40, 1)].min() + 1e-6  # FPS: no point farther than the closest pair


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
    cloud, carried = rgbd_to_cloud(depth, color, intr, None, None, T, 0.001, Box((-1, -1, 0.5), (1, 1, 1.5)),
                                   extra=np.arange(8).reshape(2, 4))
    assert len(cloud) == 6  # one missing, one beyond the box
    assert sorted(carried.tolist()) == [0, 2, 4, 5, 6, 7]
    u, v = 0, 0  # pixel (0, 0) at z = 1 m → x = (0 − 1.5) / 2
    assert np.allclose(cloud[carried.tolist().index(0), :3], [(u - 1.5) / 2.0, (v - 0.5) / 2.0, 1.0])
    assert np.allclose(cloud[:, 3:], 200 / 255.0)


def test_sample_cloud_is_m_points_of_the_cloud_and_seeded():
    rng = np.random.default_rng(0)
    cloud = np.concatenate([rng.random((5000, 3)) * 0.5, rng.random((5000, 3))], axis=1).astype(np.float32)
    a, _ = sample_cloud(cloud, 256, rng=np.random.default_rng(3))
    b, _ = sample_cloud(cloud, 256, rng=np.random.default_rng(3))
    assert a.shape == (256, 6) and np.array_equal(a, b)
    assert {tuple(r) for r in a} <= {tuple(r) for r in cloud}
