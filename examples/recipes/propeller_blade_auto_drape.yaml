# auto_drape on the propeller blade: its one surface is double-curved so tightly that no tool
# suits it (the suction grid's cups would let the ply sag more than the tolerance between them),
# so auto_drape plans no motion and reports the whole blade for the person, with the reason.
#   .venv/bin/drapecell plan examples/recipes/propeller_blade_auto_drape.yaml
#   .venv/bin/drapecell run examples/recipes/propeller_blade_auto_drape.yaml
version: 1
name: propeller-blade-auto-drape
cell:
  id: sim
  robot: ur10
  tool: combined
  drivers:
    - {kind: cobot, name: arm, backend: sim}
  initial_joints_deg: [0, -90, 90, -90, -90, 0]
mould:
  mesh: ../moulds/propeller_blade.ply
  pose: {position: [-0.3, 0.0, -0.3], rpy_deg: [0, 0, 180]}
steps:
  - skill: auto_drape
