"""The robot's own shape from its joint angles: what the simulator draws, and what the
self-filter (:mod:`pogs_bt.perception.self_filter`) removes from camera frames.

The shapes are simple (UR-sized tubes, a parallel gripper); on a real arm they are a
slightly generous stand-in for the real links, and the self-filter pads them further.
"""

from __future__ import annotations

import numpy as np

from pogs_bt.motion.kinematics import URKinematics
from pogs_bt.shapes import box, tube


def robot_parts(
    kin: URKinematics, q: np.ndarray, gripper_width: float
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Convex link shapes in the world frame (tubes between DH frames, a wrist, a palm and
    two fingers), each as (vertices, faces).

    Each part is convex, so the convex hull of its projected vertices is its exact
    silhouette: that keeps the self-filter a few polygon fills per frame.
    """
    frames = kin.link_frames(np.asarray(q, float))
    parts: list[tuple[np.ndarray, np.ndarray]] = []
    base_top = np.array([0, 0, kin.model.d[0]])
    parts.append(tube(np.array([[0.0, 0.0, 0.01], base_top]), 0.06, 14))
    # shoulder offset: UR links are offset sideways along each joint axis
    p1 = frames[0][:3, 3]
    z1 = frames[0][:3, 2]
    shoulder = p1 + z1 * (kin.model.d[3] + 0.02)
    p2 = frames[1][:3, 3] + z1 * (kin.model.d[3] + 0.02)
    p3 = frames[2][:3, 3] + z1 * kin.model.d[3]
    parts.append(tube(np.array([p1, shoulder]), 0.055, 14))
    parts.append(tube(np.array([shoulder, p2]), 0.045, 14))
    parts.append(tube(np.array([p2, p3]), 0.038, 14))
    p4 = frames[3][:3, 3]
    p5 = frames[4][:3, 3]
    p6 = frames[5][:3, 3]
    parts.append(tube(np.array([p3, p4]), 0.035, 12))
    parts.append(tube(np.array([p4, p5]), 0.035, 12))
    parts.append(tube(np.array([p5, p6]), 0.033, 12))
    T_f = frames[5]
    T_tcp = T_f @ kin.T_flange_tcp
    R, z_axis = T_tcp[:3, :3], T_tcp[:3, 2]
    tcp = T_tcp[:3, 3]
    depth = np.linalg.norm(tcp - T_f[:3, 3])
    palm_centre = tcp - z_axis * (0.045 + 0.02)
    palm_v, palm_f = box((0.04, max(gripper_width + 0.03, 0.05), 0.03))
    parts.append((palm_v @ R.T + palm_centre, palm_f))
    if depth > 0.09:
        parts.append(tube(np.array([T_f[:3, 3], palm_centre - z_axis * 0.015]), 0.032, 12))
    for side in (-1.0, 1.0):
        centre = tcp + R[:, 1] * side * (gripper_width / 2 + 0.005) - z_axis * 0.02
        fv, ff = box((0.02, 0.01, 0.06))
        parts.append((fv @ R.T + centre, ff))
    return parts  # separate parts keep the screen boxes that gate ray casting tight
