# FlexDraper's proof of concept: a 1200 × 350 mm ply on the gently double-curved edge panel,
# 0/90 ply (fibres along the panel's edges): square wave from the top.
# The grid (12 × 10 cups, 110 mm pitch, 150 mm stroke) preshapes the ply, the UR10 holds it
# 20 mm over the mould, and the cups touch down in a wave, releasing suction as they land.
#   .venv/bin/drapecell plan examples/recipes/edge_panel_0_90.yaml
#   .venv/bin/drapecell run examples/recipes/edge_panel_0_90.yaml
version: 1
name: edge-panel-0_90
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
  - skill: grid_wave_drape
    name: drape the ply
    params: {strategy: auto, clearance_m: 0.02, wave_speed_m_s: 0.1}
