"""Motion: kinematics, ruckig trajectories, safety limits, robot and gripper drivers.

Imports neither behaviours nor py_trees (DESIGN.md): behaviours call into it.
"""
