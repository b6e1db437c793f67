"""Self-filter: which pixels of a camera frame show the robot itself.

A static camera watching the table also sees the arm, and a tracker that does not know
which pixels are the arm explains them with the objects: a placed object slides toward
the retreating gripper, a held one is pulled onto the fingers. The arm's pose is known
(joint angles and kinematics), so its silhouette is drawn into the frame from its link
shapes (:func:`pogs_bt.motion.robot_shape.robot_parts`) and those pixels carry no
evidence for any object.

Only pixels whose observed surface lies at or behind the robot's front are removed: an
object held up in front of the arm stays visible. Each part is convex, so its silhouette
is the convex hull of its projected vertices: a few polygon fills a frame, no ray casting
(the same on a laptop and beside a real arm).
"""

from __future__ import annotations

import cv2
import numpy as np

NEAR = 0.02  # m: vertices closer to the camera than this are left out of a silhouette


def robot_silhouette(
    parts: list[tuple[np.ndarray, np.ndarray]],
    T_world_camera: np.ndarray,
    K: np.ndarray,
    width: int,
    height: int,
) -> tuple[np.ndarray, np.ndarray]:
    """The robot's pixels and, per pixel, the nearest camera depth of any part covering it
    (``inf`` where none does). ``K`` follows OpenCV (pixel centres at integers)."""
    T_cw = np.linalg.inv(T_world_camera)
    near = np.full((height, width), np.inf, np.float32)
    scratch = np.zeros((height, width), np.uint8)
    for verts, _faces in parts:
        pc = verts @ T_cw[:3, :3].T + T_cw[:3, 3]
        pc = pc[pc[:, 2] > NEAR]
        if len(pc) < 3:
            continue
        uv = pc[:, :2] / pc[:, 2:3] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
        if (
            uv[:, 0].max() < 0
            or uv[:, 1].max() < 0
            or uv[:, 0].min() >= width
            or uv[:, 1].min() >= height
        ):
            continue
        hull = cv2.convexHull(np.round(np.clip(uv, -4 * width, 5 * width)).astype(np.int32))
        scratch[:] = 0
        cv2.fillConvexPoly(scratch, hull, 1)
        hit = scratch.astype(bool)
        np.minimum(near, np.where(hit, float(pc[:, 2].min()), np.inf), out=near)
    return np.isfinite(near), near


def robot_pixels(
    parts: list[tuple[np.ndarray, np.ndarray]],
    T_world_camera: np.ndarray,
    K: np.ndarray,
    width: int,
    height: int,
    depth: np.ndarray | None = None,
    pad_px: int = 2,
    margin: float = 0.03,
) -> np.ndarray:
    """Pixels to ignore as the robot: inside its (padded) silhouette, unless the observed
    ``depth`` there is more than ``margin`` in front of the robot's nearest part."""
    mask, near = robot_silhouette(parts, T_world_camera, K, width, height)
    if pad_px > 0 and mask.any():
        kernel = np.ones((2 * pad_px + 1, 2 * pad_px + 1), np.uint8)
        mask = cv2.dilate(mask.astype(np.uint8), kernel).astype(bool)
        near = -cv2.dilate(np.where(np.isfinite(near), -near, -1e6).astype(np.float32), kernel)
    if depth is not None:
        d = np.asarray(depth, np.float32)
        in_front = (d > 0) & (d < near - margin)
        mask &= ~in_front
    return mask
