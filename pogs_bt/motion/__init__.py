"""Motion: kinematics, ruckig trajectories, safety limits, robot and gripper drivers.

Imports neither behaviours nor py_trees (docs/design.md): behaviours call into it.
"""
