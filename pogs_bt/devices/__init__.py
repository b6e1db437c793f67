"""Drivers for the real cell's sensors that are not the arm (the arm and gripper drivers
are in :mod:`pogs_bt.motion`): stereo cameras and their calibration."""
