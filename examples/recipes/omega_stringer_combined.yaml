# auto_drape on the omega stringer with the combined tool (squeegee, roller and stamp faces on one
# holder, turned ±60° apart): every feature the rules give a contact tool is draped without a tool
# change — the flanges with the stamp's roll-off, the walls and top strip with the squeegee, the
# outside edges with the squeegee, the inside fillets with the roller. Planning takes about 2 minutes
# on 2 cores (238 strokes, each checked for the whole tool against the mould); the sim arm runs 20×.
# Preview:  .venv/bin/drapecell plan examples/recipes/omega_stringer_combined.yaml
# Run:      .venv/bin/drapecell run examples/recipes/omega_stringer_combined.yaml
version: 1
name: omega-stringer-combined
cell:
  id: sim
  robot: ur10
  tool: combined
  sim_speed: 20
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
