# The whole safety chain with a depth camera: the sim D455 renders the cell from the side, a
# scripted person walks up to the UR10, and the safety monitor finds them in the depth frames
# (not the arm, which the camera also sees), slows and stops the arm, and lets it resume.
#   .venv/bin/drapecell run examples/recipes/demo_camera_person.yaml
version: 1
name: demo-camera-person
cell:
  id: sim
  robot: ur10
  drivers:
    - {kind: cobot, name: arm, backend: sim}
    - {kind: camera, name: top, backend: sim}
  initial_joints_deg: [0, -90, 90, -90, -90, 0]
  poses:
    home: {joints_deg: [0, -90, 90, -90, -90, 0]}
    left:  {position: [-0.75, -0.30, 0.35], rpy_deg: [180, 0, 0]}
    right: {position: [-0.75,  0.30, 0.35], rpy_deg: [180, 0, 90]}
mould:
  mesh: ../moulds/tray.ply
  pose: {position: [-0.75, 0.0, 0.0], rpy_deg: [0, 0, 0]}
safety:
  person_sources: [camera:top]
  scripted_person:
    path: [[-4.0, -1.6], [-0.9, -0.8]]   # cell (= arm base) frame x, y [m]
    speed_m_s: 1.0
    start_after_s: 1.0
    dwell_s: 2.0
steps:
  - skill: move
    name: sweep over the table while the person comes and goes
    params: {through: [left, right, left, right, left, right, left, home], speed_fraction: 0.4}
