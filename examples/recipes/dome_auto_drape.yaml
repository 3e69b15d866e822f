# auto_drape on the dome with the combined tool: the plate round the dome with the stamp's roll-off
# (tiles following the dome's foot, rows over the rest), the inside fillet at the dome's foot with
# the roller (passes held so the tool's other faces clear both the plate and the dome), the cap —
# too double-curved for any tool (the woven ply would shear past its locking angle) — for the
# person. Planning takes several minutes on 2 cores (every stroke checked for the whole tool).
# Preview:  .venv/bin/drapecell plan examples/recipes/dome_auto_drape.yaml
# Run:      .venv/bin/drapecell run examples/recipes/dome_auto_drape.yaml
version: 1
name: dome-auto-drape
cell:
  id: sim
  robot: ur10
  tool: combined
  sim_speed: 20
  drivers:
    - {kind: cobot, name: arm, backend: sim}
  initial_joints_deg: [0, -90, 90, -90, -90, 0]
mould:
  mesh: ../moulds/dome.ply
  # the dome's centre 0.75 m in front of the arm (toward -x), the plate 0.35 m below its base
  pose: {position: [-0.75, 0.0, -0.35], rpy_deg: [0, 0, 0]}
safety:
  free_move_tcp_speed_m_s: 0.8
steps:
  - skill: auto_drape
