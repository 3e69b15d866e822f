"""Batched forward kinematics agrees with the robot model's pinocchio FK."""

from __future__ import annotations

import numpy as np
import pytest

from drapecell.core.motion.kinematics import BatchKinematics
from drapecell.core.robot import load_robot


@pytest.mark.parametrize("name", ["ur10", "ur5"])
def test_batch_fk_matches_pinocchio_with_and_without_a_tool(name, ur10, ur5):
    robot = {"ur10": ur10, "ur5": ur5}[name]
    q = np.random.default_rng(7).uniform(-np.pi, np.pi, (200, 6))
    for model in (robot, load_robot(name)):
        batch = BatchKinematics(model).tcp_poses(q)
        reference = model.fk_many(q)
        np.testing.assert_allclose(batch, reference, atol=1e-12)
