# auto_drape on the omega stringer: features, a tool for each (rules selector), the mounted tool's features
# planned in order (areas before edges, centre outwards) and executed; the rest reported.
# Preview:  .venv/bin/drapecell plan examples/recipes/omega_stringer_auto_drape.yaml
# Run:      .venv/bin/drapecell run examples/recipes/omega_stringer_auto_drape.yaml
version: 1
name: omega-stringer-auto-drape
cell:
  id: sim
  robot: ur10
  tool: roller
  sim_speed: 10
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
  - skill: auto_drape
