"""Perception: cameras, stereo depth, and (later) encoders, the splat model, tracking, grasps.

Imports only numpy, torch, OpenCV and gsplat (docs/design.md), so it runs on a bare GPU
host and in worker processes.
"""
