"""joint_sweep from outside drapecell: located validation, the planned sweep, a run."""

from __future__ import annotations

import numpy as np
import pytest

from drapecell.api import RecipeError


def recipe(joint: str = "wrist_3_joint", amplitude_deg: float = 60) -> str:
    return f"""version: 1
name: joint-sweep
cell:
  sim_speed: 10
  drivers:
    - {{kind: cobot, name: arm, backend: sim}}
  initial_joints_deg: [0, -90, 90, -90, -90, 0]
steps:
  - skill: joint_sweep
    params: {{joint: {joint}, amplitude_deg: {amplitude_deg}, cycles: 2, speed_fraction: 0.5}}
"""


def test_an_unknown_joint_is_located(drapecell):
    with pytest.raises(RecipeError) as caught:
        drapecell.validate(recipe(joint="wrist_4_joint"))
    (problem,) = caught.value.problems
    assert problem.line == 10 and "steps[0].params.joint: no joint 'wrist_4_joint'" in problem.message


def test_the_sweep_swings_only_its_joint_by_the_amplitude(drapecell):
    (plan,) = drapecell.plan(recipe()).plans
    (traj,) = plan.trajectories
    swing = traj.q - traj.q[0]
    assert np.degrees(swing[:, 5].max()) == pytest.approx(60.0, abs=1e-6)
    assert np.degrees(swing[:, 5].min()) == pytest.approx(-60.0, abs=1e-6)
    assert np.abs(swing[:, :5]).max() == 0.0
    np.testing.assert_allclose(traj.q[-1], traj.q[0], atol=1e-9)


def test_the_sweep_runs_end_to_end(drapecell):
    run = drapecell.run(recipe())
    assert run.returncode == 0 and run.status == "succeeded", run.output[-3000:]
    assert "wrist_3_joint ±60°" in run.output.replace("\n", " ")
