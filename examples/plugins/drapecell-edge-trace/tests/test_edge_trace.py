"""edge_trace from outside drapecell: located validation, a plan the preview validates in full, a run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from drapecell.api import BatchKinematics, RecipeError, RobotModel, load_robot, validate_trajectory


def recipe(mesh: Path, feature: str = "edge-0", standoff: float = 0.02) -> str:
    return f"""version: 1
name: edge-trace
cell:
  id: sim
  robot: ur10
  tool: squeegee
  sim_speed: 10
  drivers:
    - {{kind: cobot, name: arm, backend: sim}}
  initial_joints_deg: [0, -90, 90, -90, -90, 0]
mould:
  mesh: {mesh}
  pose: {{position: [-0.6, -0.2, 0.0], rpy_deg: [0, 0, 90]}}
steps:
  - skill: edge_trace
    params: {{feature: {feature}, standoff_m: {standoff}}}
"""


@pytest.fixture
def corner(tmp_path: Path) -> Path:
    """A V trough (a sharp inside edge along y between two flat walls at 30°) as an ASCII PLY [m]."""
    xs, ys = np.linspace(-0.06, 0.06, 41), np.linspace(-0.08, 0.08, 41)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    V = np.c_[X.ravel(), Y.ravel(), (np.abs(X) * np.tan(np.radians(30.0))).ravel()]
    idx = np.arange(len(V)).reshape(X.shape)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    F = np.concatenate([np.c_[a, b, c], np.c_[a, c, d]])
    head = [
        "ply",
        "format ascii 1.0",
        f"element vertex {len(V)}",
        "property float x",
        "property float y",
        "property float z",
        f"element face {len(F)}",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    path = tmp_path / "corner.ply"
    path.write_text("\n".join(head + [f"{x:.6f} {y:.6f} {z:.6f}" for x, y, z in V] + [f"3 {i} {j} {k}" for i, j, k in F]) + "\n")
    return path


def test_an_unknown_edge_is_located(drapecell, corner):
    with pytest.raises(RecipeError) as caught:
        drapecell.validate(recipe(corner, feature="edge-7"))
    (problem,) = caught.value.problems
    assert problem.line == 16 and "steps[0].params.feature: the mould has no feature 'edge-7'" in problem.message


def test_the_trace_keeps_the_standoff_and_passes_the_full_preview_validation(drapecell, corner):
    planned = drapecell.plan(recipe(corner))
    (plan,) = planned.plans
    (traj,) = plan.trajectories
    assert plan.validation and plan.tcps  # so `drapecell plan` checks TCP speed and path deviation, not only joints
    bare = load_robot(planned.recipe.model.cell.robot)
    robot = RobotModel(bare.name, bare.urdf, T_flange_tcp=plan.tcps[0])
    report = validate_trajectory(traj, traj.limits, robot=robot, **plan.validation[0])
    assert report.ok, report.first_failure()
    # along the edge the TCP is the standoff above the crease (z = 0 in the base frame here)
    along = traj.q[plan.validation[0]["reference_samples"]]
    z = BatchKinematics(robot).tcp_poses(along)[:, :3, 3][:, 2]
    assert z.min() == pytest.approx(0.02, abs=0.002)


def test_the_trace_runs_end_to_end(drapecell, corner):
    run = drapecell.run(recipe(corner))
    assert run.returncode == 0 and run.status == "succeeded", run.output[-3000:]
    assert run.planned_metrics(0)["standoff_m"] == 0.02
