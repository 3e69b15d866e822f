# auto_drape on the tray (a female mould) with the combined tool: the floor with the stamp's
# roll-off where the tool fits (its squeegee and roller faces stand out 0.14 m along the roll and
# would hit the walls nearer them), the rest of the floor with the roller face rolled round it
# in passes along the walls; the walls with squeegee strokes from their top edge down, the flange
# with the stamp, the sharp top edge with the squeegee and the floor's fillet with the roller.
# Planning takes several minutes on 2 cores (every stroke checked for the whole tool).
# Preview:  .venv/bin/drapecell plan examples/recipes/tray_auto_drape.yaml
# Run:      .venv/bin/drapecell run examples/recipes/tray_auto_drape.yaml
version: 1
name: tray-auto-drape
cell:
  id: sim
  robot: ur10
  tool: combined
  sim_speed: 20
  drivers:
    - {kind: cobot, name: arm, backend: sim}
  initial_joints_deg: [0, -90, 90, -90, -90, 0]
mould:
  mesh: ../moulds/tray.ply
  # the tray's centre 0.62 m in front of the arm (toward -x), turned so its long side runs along y,
  # its floor 0.3 m below the arm's base
  pose: {position: [-0.62, 0.0, -0.3], rpy_deg: [0, 0, 90]}
safety:
  free_move_tcp_speed_m_s: 0.8
steps:
  - skill: auto_drape
