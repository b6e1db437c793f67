"""Whether something the camera should see is hidden behind known shapes (the arm, a
held tool): a miss that is explained is not a lost target.

The shapes are convex parts (vertices in the world frame, as
:func:`pogs_bt.motion.robot_shape.robot_parts` gives them, or a held object's points);
their silhouettes come from :func:`pogs_bt.perception.self_filter.robot_silhouette`.
"""

from __future__ import annotations

import cv2
import numpy as np

from pogs_bt.perception.cameras import Intrinsics
from pogs_bt.perception.self_filter import robot_silhouette


def hidden_behind(
    points_world: np.ndarray,
    parts: list[tuple[np.ndarray, np.ndarray | None]],
    T_world_camera: np.ndarray,
    intrinsics: Intrinsics,
    pad_px: int = 8,
) -> bool:
    """True when any of ``points_world`` (N, 3; m) projects into the image within
    ``pad_px`` of a part's silhouette with the part nearer the camera than the point (a
    marker whose corner touches an edge is not detected either, and the shapes are
    stand-ins). Points outside the image or behind the camera are not hidden (they are
    simply not in view)."""
    K, w, h = intrinsics.K, intrinsics.width, intrinsics.height
    T_cw = np.linalg.inv(T_world_camera)
    pc = np.asarray(points_world, float) @ T_cw[:3, :3].T + T_cw[:3, 3]
    in_front = pc[:, 2] > 0.02
    if not in_front.any():
        return False
    pc = pc[in_front]
    uv = pc[:, :2] / pc[:, 2:3] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    px = np.round(uv).astype(int)
    inside = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
    if not inside.any():
        return False
    covered, near = robot_silhouette(
        [(v, f) for v, f in parts if len(v) >= 3], T_world_camera, K, w, h
    )
    if pad_px > 0 and covered.any():
        kernel = np.ones((2 * pad_px + 1, 2 * pad_px + 1), np.uint8)
        covered = cv2.dilate(covered.astype(np.uint8), kernel).astype(bool)
        near = -cv2.dilate(np.where(np.isfinite(near), -near, -1e6).astype(np.float32), kernel)
    px, depth = px[inside], pc[inside, 2]
    return bool(np.any(covered[px[:, 1], px[:, 0]] & (near[px[:, 1], px[:, 0]] < depth)))
