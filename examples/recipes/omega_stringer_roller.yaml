# The roller in the omega stringer's inside fillet (edge-0), planned and executed in the sim.
# Preview:  .venv/bin/drapecell plan examples/recipes/omega_stringer_roller.yaml
# Run:      .venv/bin/drapecell run examples/recipes/omega_stringer_roller.yaml
version: 1
name: omega-stringer-roller
cell:
  id: sim
  robot: ur10
  tool: roller
  drivers:
    - {kind: cobot, name: arm, backend: sim}
  initial_joints_deg: [0, -90, 90, -90, -90, 0]
mould:
  mesh: ../moulds/omega_stringer.ply
  # the stringer's length along the base y axis, 0.4 to 0.7 m in front of the arm (toward -x)
  pose: {position: [-0.55, -0.3, 0.0], rpy_deg: [0, 0, 90]}
safety:
  free_move_tcp_speed_m_s: 0.8
steps:
  - skill: roller
    params: {feature: edge-0, force_n: 25}
