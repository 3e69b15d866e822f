"""Motion: geometry first, timing second (docs/architecture.md).

From a curve on the mould to a validated joint trajectory, one module per step:

- ``surface_path``: points + outward normals (mould frame) → :class:`ToolPath` of TCP poses in world,
  with depth, tool yaw/tilt, approach and retract, and the corners where the tool must rest.
- ``path_ik``: :func:`solve_path_ik` → :class:`JointPath` (placo for the first pose, pinocchio Newton
  along the path; joint limits, branch continuity and a singularity margin, failures name the point).
- ``path_timing``: :func:`time_joint_path` → :class:`TimedPath` (1-DoF ruckig on the path parameter,
  slowed until joint velocity, acceleration, jerk and the TCP cap hold, sampled at ``dt``).
- ``validate``: :func:`validate_trajectory` for any trajectory (limits, continuity, TCP speed, path).
- ``plan``: :func:`plan_surface_stroke` / :func:`plan_tool_path` do the three steps and validate.
- ``joint_moves`` and ``axes``: free moves, ruckig state to state for any number of axes.
- ``plots``: :func:`write_motion_plots` for ``drapecell plan`` and run records.

A contact skill's ``plan`` typically does::

    plan = plan_surface_stroke(robot, points, normals, q_now, T_world_mould=..., T_world_base=...,
                               depth=0.002, tilt_rad=..., contact_speed=0.25, ik=ik)
    move_in = rest_to_rest(q_now, plan.trajectory.q[0], robot.limits, plan.trajectory.dt)
    trajectory = move_in.then(plan.trajectory)
"""
