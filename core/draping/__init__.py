"""Draping a whole ply with FlexDraper's suction grid (docs/architecture.md).

One module per step of the paper's flow (Fig. 2):

- ``grid_model``: the tool as the driver checks it (cups, actuator limits, interlinks).
- ``surface``: closest points and normals on a mould mesh, continued smoothly past its rim.
- ``ply``: the flat ply (outline, fibre angle, material) and its pick points under the cups.
- ``fishnet``: kinematic draping — the fibre net on the mould, r_mold(u, v), shear per cell.
- ``tool_kinematics``: cup positions from the tool pose, strokes and actuator tilts, and back.
- ``preshape``: the tool pose over the drape location and the strokes that shape the ply.
- ``waves``: touchdown order — square and skewed waves, first contact, strategy choice.
- ``schedule``: the timed grid and arm trajectories with the suction release of every cup.
- ``quality``: the simulated outcome against the paper's tolerances.
- ``figures``: the wave sequence and the shear map as pictures.
"""
