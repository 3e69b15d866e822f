# Uses the joint_sweep skill this package adds:  drapecell run examples/plugins/drapecell-joint-sweep/recipe.yaml
version: 1
name: joint-sweep-demo
cell:
  drivers:
    - {kind: cobot, name: arm, backend: sim}
  initial_joints_deg: [0, -90, 90, -90, -90, 0]
steps:
  - skill: joint_sweep
    params: {joint: wrist_3_joint, amplitude_deg: 60, cycles: 2, speed_fraction: 0.5}
