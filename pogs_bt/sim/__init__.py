"""The built-in simulated world (CPU only): arm, gripper, clock; scene and cameras build on it."""
