# Speed and separation monitoring in simulation: while the UR10 sweeps over the table, a scripted
# person walks up to it, waits, and walks away. The robot slows in the reduced zone, stops before
# the protective separation is violated, and resumes once the person has left.
#   .venv/bin/drapecell run examples/recipes/demo_person.yaml
version: 1
name: demo-person
cell:
  id: sim
  robot: ur10
  drivers:
    - {kind: cobot, name: arm, backend: sim}
  initial_joints_deg: [0, -90, 90, -90, -90, 0]
  poses:
    home: {joints_deg: [0, -90, 90, -90, -90, 0]}
    left:  {position: [-0.75, -0.30, 0.35], rpy_deg: [180, 0, 0]}
    right: {position: [-0.75,  0.30, 0.35], rpy_deg: [180, 0, 90]}
safety:
  scripted_person:
    path: [[-5.0, 0.4], [-1.5, 0.4]]   # cell (= robot base) frame x, y [m]; the arm works around x = -0.75
    speed_m_s: 1.2
    start_after_s: 0.5
    dwell_s: 2.0
steps:
  - skill: move
    name: sweep over the table while the person comes and goes
    params: {through: [left, right, left, right, left, right, left, home], speed_fraction: 0.4}
