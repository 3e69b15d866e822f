# auto_drape on the edge panel with the suction grid mounted: the rules give the whole gently
# double-curved panel to the grid, and auto_drape drapes the recipe's ply with the grid skill's
# planner (square wave for this 0/90 ply, chosen from its fibre angle).
#   .venv/bin/drapecell plan examples/recipes/edge_panel_auto_drape.yaml
#   .venv/bin/drapecell run examples/recipes/edge_panel_auto_drape.yaml
version: 1
name: edge-panel-auto-drape
cell:
  id: sim
  robot: ur10
  drivers:
    - {kind: cobot, name: arm, backend: sim}
    - {kind: grid, name: grid, backend: sim}
  initial_joints_deg: [0, -90, 90, -90, -90, 0]
  tool: suction_grid
mould:
  mesh: ../moulds/edge_panel.ply
  # base convention: the UR10 reaches toward -x; the panel's top lies 0.45 m below the base
  pose: {position: [-0.85, 0.0, -0.45], rpy_deg: [0, 0, 0]}
ply:
  outline: [[-0.6, -0.175], [0.6, -0.175], [0.6, 0.175], [-0.6, 0.175]]
  fibre_angle_deg: 0
  material: {name: 4-harness satin carbon prepreg, locking_angle_deg: 45}
safety:
  free_move_tcp_speed_m_s: 0.5
steps:
  - skill: auto_drape
