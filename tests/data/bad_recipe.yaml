version: 1
name: several-mistakes
cell:
  id: sim
  robot: ur11
  drivers:
    - {kind: cobot, name: arm, backend: sim}
  poses:
    home: {joints_deg: [0, -90, 90, -90, -90]}
    up: {position: [0.5, 0.0], rpy_deg: [180, 0, 0]}
mould:
  mesh: ../moulds/does_not_exist.stl
safty:
  heartbeat_timeout_s: 0.05
steps:
  - skill: moove
    params: {through: [home]}
  - skill: move
    params: {throug: [home]}
  - skill: move
    params: {through: [home, nowhere], speed_fraction: 1.5}
