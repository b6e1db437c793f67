"""The tracker's SO(3) maths in torch (differentiable, batched, for the GPU hot path) and
quaternion algebra; host-side pose helpers are in :mod:`pogs_bt.geometry`."""

from __future__ import annotations

import math

import numpy as np
import torch


def so3_exp(w: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) from rotation vectors (..., 3); smooth at zero."""
    theta2 = (w * w).sum(-1, keepdim=True)[..., None]
    theta = torch.sqrt(theta2 + 1e-12)
    zero = torch.zeros_like(w[..., 0])
    K = torch.stack(
        [zero, -w[..., 2], w[..., 1], w[..., 2], zero, -w[..., 0], -w[..., 1], w[..., 0], zero],
        dim=-1,
    ).reshape(*w.shape[:-1], 3, 3)
    small = theta2 < 1e-8
    a = torch.where(small, 1 - theta2 / 6, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / theta2.clamp(min=1e-12))
    eye = torch.eye(3, dtype=w.dtype, device=w.device).expand_as(K)
    return eye + a * K + b * (K @ K)


def rotmat_to_quat(R: np.ndarray) -> np.ndarray:
    """wxyz unit quaternion of a rotation matrix (w >= 0)."""
    m = np.asarray(R, float)
    tr = np.trace(m)
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.asarray(q) / np.linalg.norm(q)
    return -q if q[0] < 0 else q


# --- quaternion algebra as constant tensors ------------------------------------------------
# The tracker composes poses on every optimiser step; written component by component that
# is dozens of tiny tensor ops (and as many in backward), which on a GPU costs far more
# launch time than arithmetic. Both the Hamilton product and the rotation matrix of a
# quaternion are bilinear in its components, so each becomes one outer product and one
# matmul against a constant table.


def _hamilton(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def _rotation_homogeneous(q: np.ndarray) -> np.ndarray:
    """Rotation matrix entries of q, written homogeneous (exact for unit q, quadratic in q)."""
    w, x, y, z = q
    return np.array(
        [
            w * w + x * x - y * y - z * z,
            2 * (x * y - w * z),
            2 * (x * z + w * y),
            2 * (x * y + w * z),
            w * w - x * x + y * y - z * z,
            2 * (y * z - w * x),
            2 * (x * z - w * y),
            2 * (y * z + w * x),
            w * w - x * x - y * y + z * z,
        ]
    )


E4 = np.eye(4)
# HAMILTON[i, j, k]: (a * b)_i = sum_jk HAMILTON[i, j, k] a_j b_k
HAMILTON = np.zeros((4, 4, 4))
# ROTATION[i, k, l]: R.flat[i] = sum_kl ROTATION[i, k, l] q_k q_l (symmetric in k, l)
ROTATION = np.zeros((9, 4, 4))
for _j in range(4):
    HAMILTON[:, _j, :] = np.stack([_hamilton(E4[_j], E4[_k]) for _k in range(4)], -1)
    for _k in range(4):  # polarisation of the quadratic form
        both = _rotation_homogeneous(E4[_j] + E4[_k])
        ROTATION[:, _j, _k] = (
            _rotation_homogeneous(E4[_j])
            if _j == _k
            else (both - _rotation_homogeneous(E4[_j]) - _rotation_homogeneous(E4[_k])) / 2
        )


def left_matrix(a: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
    """(..., 4, 4) matrices L with L @ b = a * b (Hamilton product, a on the left)."""
    if isinstance(a, torch.Tensor):
        H = torch.as_tensor(HAMILTON, dtype=a.dtype, device=a.device)
        return torch.einsum("ijk,...j->...ik", H, a)
    return np.einsum("ijk,...j->...ik", HAMILTON, a)


def right_matrix(b: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
    """(..., 4, 4) matrices M with M @ a = a * b (Hamilton product, b on the right)."""
    if isinstance(b, torch.Tensor):
        H = torch.as_tensor(HAMILTON, dtype=b.dtype, device=b.device)
        return torch.einsum("ijk,...k->...ij", H, b)
    return np.einsum("ijk,...k->...ij", HAMILTON, b)


def quat_rotmat(q: torch.Tensor, table: torch.Tensor | None = None) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4): two ops, one matmul.
    ``table``: :data:`ROTATION` as a (16, 9) tensor on q's device (pass it to save a copy)."""
    if table is None:
        table = torch.as_tensor(ROTATION, dtype=q.dtype, device=q.device).reshape(9, 16).T
    qq = (q[..., :, None] * q[..., None, :]).reshape(*q.shape[:-1], 16)
    return (qq @ table).reshape(*q.shape[:-1], 3, 3)
