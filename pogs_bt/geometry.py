"""Host-side rigid-body helpers (numpy, scipy): rotations, yaw about world up, poses,
errors. Everything that composes or compares poses off the GPU's hot path uses these;
the tracker's differentiable torch SO(3) maps live in
:mod:`pogs_bt.perception.tracking.se3`. Poses are 4x4 homogeneous matrices
(``T_world_obj``: the object's frame in the world), angles in radians, lengths in m.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation


def exp_so3(w: np.ndarray) -> np.ndarray:
    """The rotation matrix of rotation vector ``w`` (axis times angle, rad)."""
    return Rotation.from_rotvec(np.asarray(w, float)).as_matrix()


def log_so3(R: np.ndarray) -> np.ndarray:
    """The rotation vector (axis times angle in [0, pi], rad) of rotation matrix ``R``;
    exact near a half turn, where the axis comes from the matrix's symmetric part."""
    return Rotation.from_matrix(np.asarray(R, float)).as_rotvec()


def yaw_of(T: np.ndarray) -> float:
    """The heading (rad) of a pose or rotation's x axis about world z."""
    return math.atan2(T[1][0], T[0][0])


def rot_z(yaw: float) -> np.ndarray:
    """The rotation (3x3) by ``yaw`` (rad) about z."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_pose(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    """The pose (4x4) at (x, y, z) m turned by ``yaw`` rad about world z."""
    T = np.eye(4)
    T[:3, :3] = rot_z(yaw)
    T[:3, 3] = (x, y, z)
    return T


def turn_about(pivot: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The rigid motion (4x4) that turns by ``R`` about ``pivot`` (world frame): how an
    object turned about its centre, or a held tool about its grip, moves."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(pivot, float) - R @ np.asarray(pivot, float)
    return T


def pose_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """Translation error (m) and rotation error (rad) between two poses."""
    dt = float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]))
    R = T_est[:3, :3].T @ T_true[:3, :3]
    ang = float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)))
    return dt, ang


def extrapolate(T_prev: np.ndarray, T_now: np.ndarray, ratio: float) -> np.ndarray:
    """Constant velocity: continue the motion from ``T_prev`` to ``T_now`` by ``ratio``
    of it (the rotation about the object's position, in the world frame)."""
    T = np.eye(4)
    dR = T_now[:3, :3] @ T_prev[:3, :3].T
    T[:3, :3] = exp_so3(log_so3(dR) * ratio) @ T_now[:3, :3]
    T[:3, 3] = T_now[:3, 3] + (T_now[:3, 3] - T_prev[:3, 3]) * ratio
    return T


__all__ = [
    "exp_so3",
    "extrapolate",
    "log_so3",
    "pose_error",
    "rot_z",
    "turn_about",
    "yaw_of",
    "yaw_pose",
]
