# The first demo: the simulated UR10 moves from home over a table-top mould area and back.
# Run it with:  .venv/bin/drapecell run examples/recipes/demo_move.yaml
version: 1
name: demo-move
cell:
  id: sim
  robot: ur10
  drivers:
    - {kind: cobot, name: arm, backend: sim}
  initial_joints_deg: [0, -90, 90, -90, -90, 0]
  poses:
    home: {joints_deg: [0, -90, 90, -90, -90, 0]}
    # TCP poses in the robot's base frame (UR convention: the arm reaches toward -x at home);
    # rpy [180, 0, 0] points the tool straight down
    over_mould_left:  {position: [-0.75, -0.30, 0.35], rpy_deg: [180, 0, 0]}
    over_mould_right: {position: [-0.75,  0.30, 0.35], rpy_deg: [180, 0, 90]}
    over_mould_near:  {position: [-0.55,  0.00, 0.25], rpy_deg: [180, 0, 45]}
safety:
  free_move_tcp_speed_m_s: 0.8
steps:
  - skill: move
    name: approach the mould
    params: {through: [over_mould_left], speed_fraction: 0.6}
  - skill: move
    name: survey the mould
    params: {through: [over_mould_right, over_mould_near, over_mould_left], speed_fraction: 0.6}
  - skill: move
    name: back home
    params: {through: [home]}
