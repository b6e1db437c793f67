"""The pose side of a tracker iteration, on the host in numpy: each object's motion from
its scan pose to ``pose · exp(w, v)``, the chain rule back to ``(w, v)``, and Adam.

Why numpy and not torch on the host: with G objects this is a few dozen numbers, and
through torch (autograd recording ~25 tiny ops forward and replaying them backward, plus
``torch.optim.Adam`` at 0.2 ms a step) it cost more host time per iteration than the
GPU spends on the whole render (H100, profiled 2026-12-17). Here it is a handful of
vectorised numpy calls; the gradient is written out and tested against autograd and
finite differences (``tests/test_pose_update.py``).

Conventions: quaternions wxyz; ``w`` a rotation vector and ``v`` a translation, both in
the object's frame (the update ``pose · exp(w, v)``); the motion is from the object's
scan pose (where its Gaussians were trained) to the updated pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pogs_bt.perception.tracking.se3 import ROTATION, left_matrix, right_matrix, rotmat_to_quat

# d R.flat[k] / d q = (A_k + A_k^T) q, with R.flat[k] = q^T A_k q
_ROTATION_SYM = ROTATION + ROTATION.transpose(0, 2, 1)


def quat_exp(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit quaternions (G, 4) of rotation vectors ``w`` (G, 3) and their Jacobians
    (G, 4, 3), exact at and near zero (series there)."""
    theta2 = (w * w).sum(-1)
    small = theta2 < 1e-8
    theta = np.sqrt(np.where(small, 1.0, theta2))
    half = 0.5 * theta
    s, c = np.sin(half), np.cos(half)
    k = np.where(small, 0.5 - theta2 / 48.0, s / theta)  # sin(theta/2) / theta
    # (dk/dtheta) / theta, so that dk/dw = that * w
    dk = np.where(small, -1.0 / 24.0 + theta2 / 960.0, (0.5 * c * theta - s) / theta**3)
    cos_half = np.where(small, 1.0 - theta2 / 8.0, c)
    q = np.concatenate([cos_half[:, None], k[:, None] * w], axis=1)
    J = np.empty((len(w), 4, 3))
    J[:, 0, :] = -0.5 * k[:, None] * w  # d cos(theta/2) / dw = -sin(theta/2)/(2 theta) w
    J[:, 1:, :] = k[:, None, None] * np.eye(3) + dk[:, None, None] * w[:, :, None] * w[:, None, :]
    return q, J


@dataclass
class PoseFrame:
    """The constants of one set of object poses: everything :func:`object_motion` needs
    besides the update (made once per optimisation, not per iteration)."""

    compose: np.ndarray  # (G, 4, 4): q_motion = compose @ exp(w) = q_pose * exp(w) * q_scan^-1
    R_pose: np.ndarray  # (G, 3, 3)
    p_pose: np.ndarray  # (G, 3)
    scan_origin: np.ndarray  # (G, 3): each object's frame origin at scan time

    @classmethod
    def of(cls, poses: list[np.ndarray], scan_poses: list[np.ndarray]) -> PoseFrame:
        return ScanPoses.of(scan_poses).frame(poses)


@dataclass(frozen=True)
class ScanPoses:
    """What of the objects' scan poses every :class:`PoseFrame` needs, made once (a
    tracker makes a frame per optimisation and per render)."""

    inverse: np.ndarray  # (G, 4, 4): e -> e * q_scan^-1
    origin: np.ndarray  # (G, 3)

    @classmethod
    def of(cls, scan_poses: list[np.ndarray]) -> ScanPoses:
        q_scan = np.stack([rotmat_to_quat(T[:3, :3]) for T in scan_poses])
        return cls(
            right_matrix(q_scan * np.array([1.0, -1.0, -1.0, -1.0])),
            np.stack([T[:3, 3] for T in scan_poses]),
        )

    def frame(self, poses: list[np.ndarray]) -> PoseFrame:
        q_pose = np.stack([rotmat_to_quat(P[:3, :3]) for P in poses])
        return PoseFrame(
            left_matrix(q_pose) @ self.inverse,  # q * e * q0^-1 = L(q) R(q0^-1) e
            np.stack([P[:3, :3] for P in poses]),
            np.stack([P[:3, 3] for P in poses]),
            self.origin,
        )


@dataclass
class ObjectMotion:
    """Each object's motion from its scan pose: ``R`` (G, 3, 3), ``t`` (G, 3) (a scan
    point x goes to R x + t) and the rotation's quaternion ``q`` (G, 4); with what
    :meth:`backward` needs."""

    R: np.ndarray
    t: np.ndarray
    q: np.ndarray
    _frame: PoseFrame
    _J_exp: np.ndarray

    def backward(self, g_R: np.ndarray, g_t: np.ndarray, g_q: np.ndarray) -> np.ndarray:
        """The loss' gradient in ``(w, v)`` (G, 6) from its gradient in ``R``, ``t`` and
        ``q`` (treated as independent, as the renderer sees them)."""
        f = self._frame
        # t = p + R_pose v - R s0
        g_R = g_R - g_t[:, :, None] * f.scan_origin[:, None, :]
        g_v = np.einsum("gji,gj->gi", f.R_pose, g_t)
        # R.flat[k] = q^T A_k q
        G = len(self.q)
        g_q = g_q + np.einsum("kij,gk,gj->gi", _ROTATION_SYM, g_R.reshape(G, 9), self.q)
        g_e = np.einsum("gji,gj->gi", f.compose, g_q)  # q = compose @ e
        g_w = np.einsum("gij,gi->gj", self._J_exp, g_e)
        return np.concatenate([g_w, g_v], axis=1)


def object_motion(frame: PoseFrame, w: np.ndarray, v: np.ndarray) -> ObjectMotion:
    """Each object's motion from its scan pose to ``pose · exp(w, v)``."""
    e, J = quat_exp(w)
    q = np.einsum("gij,gj->gi", frame.compose, e)
    R = np.einsum("kij,gi,gj->gk", ROTATION, q, q).reshape(-1, 3, 3)
    t = (
        frame.p_pose
        + np.einsum("gij,gj->gi", frame.R_pose, v)
        - np.einsum("gij,gj->gi", R, frame.scan_origin)
    )
    return ObjectMotion(R, t, q, frame, J)


class HostAdam:
    """Adam (as ``torch.optim.Adam``, no weight decay) on a small numpy array, with a
    learning rate per column decaying by ``gamma`` each step (``ExponentialLR``)."""

    def __init__(
        self,
        shape: tuple[int, ...],
        lr: np.ndarray,
        gamma: float = 1.0,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ) -> None:
        self.lr0 = np.asarray(lr, float)
        self.gamma = gamma
        self.b1, self.b2 = betas
        self.eps = eps
        self.m = np.zeros(shape)
        self.v = np.zeros(shape)
        self.steps = 0

    def step(self, x: np.ndarray, grad: np.ndarray) -> None:
        """One step on ``x`` in place."""
        b1, b2 = self.b1, self.b2
        lr = self.lr0 * self.gamma**self.steps
        self.steps += 1
        self.m = b1 * self.m + (1 - b1) * grad
        self.v = b2 * self.v + (1 - b2) * grad * grad
        bc1, bc2 = 1 - b1**self.steps, 1 - b2**self.steps
        x -= (lr / bc1) * self.m / (np.sqrt(self.v) / np.sqrt(bc2) + self.eps)
