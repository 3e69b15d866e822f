# First motion of a real UR arm: a joint jog of the wrist through the ur_rtde driver, the safety
# monitor on, at a tenth of the collaborative joint limits. Before running it, set
#   - options.host to the controller's address (URSim: the container's address or 127.0.0.1),
#   - cell.robot to the arm's model (ur3e | ur5e | ur10e, or ur3 | ur5 | ur10 for a CB3),
#   - jog_from to the joints the teach pendant shows now (Move tab), in degrees,
#   - jog_to to the same joints with wrist 3 turned by 5 degrees.
# Check it with `drapecell validate` and `drapecell plan` first (README: "Bring up a real cell").
version: 1
name: bringup-ur-jog
cell:
  id: lab
  robot: ur10e
  # robot_calibration: calibration.conf   # the controller's /root/.urcontrol/calibration.conf, copied here
  drivers:
    - kind: cobot
      name: arm
      backend: ur_rtde
      options: {host: 192.168.1.10, lookahead_time_s: 0.1, servo_gain: 300}
  poses:
    jog_from: {joints_deg: [0, -90, 90, -90, -90, 0]}
    jog_to: {joints_deg: [0, -90, 90, -90, -90, 5]}
safety:
  free_move_tcp_speed_m_s: 0.1
steps:
  - skill: move
    name: to the jog start (it should already be there)
    params: {through: [jog_from], speed_fraction: 0.1}
  - skill: move
    name: jog wrist 3 by 5 degrees
    params: {through: [jog_to], speed_fraction: 0.1}
  - skill: move
    name: and back
    params: {through: [jog_from], speed_fraction: 0.1}
