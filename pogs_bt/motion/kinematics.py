"""UR5 / UR5e / UR10e kinematics from the published DH parameters.

Frames: ``base`` is the robot base (= world in pogs-bt), ``flange`` the tool
flange (DH frame 6), ``tcp`` the gripper's fingertip centre, ``camera`` the wrist
camera's optical frame (hand-eye). Transforms are 4x4 homogeneous matrices named
``T_a_b`` (pose of b in a), metres and radians.

Inverse kinematics is the closed form for the UR's offset-wrist geometry (three
parallel shoulder/elbow/wrist-1 axes): up to 8 solutions, 2 (shoulder) x 2
(wrist) x 2 (elbow). References: R. Keating, "UR5 inverse kinematics" (JHU, 2016);
K. P. Hawkins, "Analytic inverse kinematics for the Universal Robots" (2013).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class URModel:
    """DH parameters (standard convention) and hardware limits of one UR arm."""

    name: str
    d: tuple[float, ...]  # d1..d6, m
    a: tuple[float, ...]  # a1..a6, m (a2, a3 negative as published)
    alpha: tuple[float, ...]  # alpha1..alpha6, rad
    joint_min: tuple[float, ...]
    joint_max: tuple[float, ...]
    max_velocity: tuple[float, ...]  # rad/s, hardware
    reach: float  # m, nominal
    controller_hz: float  # RTDE rate
    # rad/s^2: the controller's joint acceleration bound (URSim's joint configuration, a_max)
    max_acceleration: tuple[float, ...] = (40.0,) * 6
    # m/s: the rated TCP speed of the datasheet; no setting may ask for more
    max_tcp_speed: float = 1.0


_ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)
# ur_description joint limits: every joint ±2π except the elbow, ±π (self-collision).
_LIM_MIN = (-TWO_PI, -TWO_PI, -math.pi, -TWO_PI, -TWO_PI, -TWO_PI)
_LIM_MAX = (TWO_PI, TWO_PI, math.pi, TWO_PI, TWO_PI, TWO_PI)

UR_MODELS: dict[str, URModel] = {
    "ur5": URModel(
        "ur5",
        d=(0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823),
        a=(0.0, -0.425, -0.39225, 0.0, 0.0, 0.0),
        alpha=_ALPHA,
        joint_min=_LIM_MIN,
        joint_max=_LIM_MAX,
        max_velocity=(math.pi,) * 3 + (TWO_PI,) * 3,
        reach=0.85,
        controller_hz=125.0,
    ),
    "ur5e": URModel(
        "ur5e",
        d=(0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996),
        a=(0.0, -0.425, -0.3922, 0.0, 0.0, 0.0),
        alpha=_ALPHA,
        joint_min=_LIM_MIN,
        joint_max=_LIM_MAX,
        max_velocity=(math.pi,) * 6,
        reach=0.85,
        controller_hz=500.0,
    ),
    "ur10e": URModel(
        "ur10e",
        d=(0.1807, 0.0, 0.0, 0.17415, 0.11985, 0.11655),
        a=(0.0, -0.6127, -0.57155, 0.0, 0.0, 0.0),
        alpha=_ALPHA,
        joint_min=_LIM_MIN,
        joint_max=_LIM_MAX,
        max_velocity=(2 * math.pi / 3, 2 * math.pi / 3) + (math.pi,) * 4,
        reach=1.3,
        controller_hz=500.0,
    ),
}


class UnreachableError(ValueError):
    """No joint configuration reaches the pose within the joint limits."""


def _dh(theta: np.ndarray, d: float, a: float, alpha: float) -> np.ndarray:
    """Batched standard-DH link transforms, shape (..., 4, 4)."""
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    T = np.zeros((*theta.shape, 4, 4))
    T[..., 0, 0] = ct
    T[..., 0, 1] = -st * ca
    T[..., 0, 2] = st * sa
    T[..., 0, 3] = a * ct
    T[..., 1, 0] = st
    T[..., 1, 1] = ct * ca
    T[..., 1, 2] = -ct * sa
    T[..., 1, 3] = a * st
    T[..., 2, 1] = sa
    T[..., 2, 2] = ca
    T[..., 2, 3] = d
    T[..., 3, 3] = 1.0
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transform(s) (..., 4, 4)."""
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def _wrap(angle: np.ndarray | float) -> np.ndarray:
    """Wrap to (-π, π]."""
    return -((-np.asarray(angle) + math.pi) % TWO_PI - math.pi)


@dataclass
class URKinematics:
    """Forward and inverse kinematics of one arm with its TCP and camera mount."""

    model: URModel
    T_flange_tcp: np.ndarray = field(default_factory=lambda: np.eye(4))
    T_flange_camera: np.ndarray = field(default_factory=lambda: np.eye(4))
    joint_min: np.ndarray | None = None
    joint_max: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.joint_min = np.asarray(
            self.model.joint_min if self.joint_min is None else self.joint_min, float
        )
        self.joint_max = np.asarray(
            self.model.joint_max if self.joint_max is None else self.joint_max, float
        )
        self.T_tcp_flange = invert(self.T_flange_tcp)
        m = self.model
        self._d, self._a = np.asarray(m.d, float), np.asarray(m.a, float)
        self._ca = np.array([math.cos(x) for x in m.alpha])
        self._sa = np.array([math.sin(x) for x in m.alpha])

    def _links(self, q: np.ndarray) -> np.ndarray:
        """The six DH link transforms for joints q (..., 6), shape (..., 6, 4, 4): the
        same numbers as :func:`_dh` per joint, built in one pass (the safety gate runs
        forward kinematics every servo cycle)."""
        ct, st = np.cos(q), np.sin(q)
        ca, sa = self._ca, self._sa
        T = np.zeros((*q.shape, 4, 4))
        T[..., 0, 0] = ct
        T[..., 0, 1] = -st * ca
        T[..., 0, 2] = st * sa
        T[..., 0, 3] = self._a * ct
        T[..., 1, 0] = st
        T[..., 1, 1] = ct * ca
        T[..., 1, 2] = -ct * sa
        T[..., 1, 3] = self._a * st
        T[..., 2, 1] = sa
        T[..., 2, 2] = ca
        T[..., 2, 3] = self._d
        T[..., 3, 3] = 1.0
        return T

    @classmethod
    def named(cls, name: str, **kwargs: object) -> URKinematics:
        key = name.lower().replace("-", "").replace("_", "")
        if key not in UR_MODELS:
            raise KeyError(f"unknown robot model '{name}'; known: {', '.join(UR_MODELS)}")
        return cls(UR_MODELS[key], **kwargs)  # type: ignore[arg-type]

    # --- forward ------------------------------------------------------------------------
    def link_frames(self, q: np.ndarray) -> np.ndarray:
        """T_base_link_i for i = 1..6, shape (..., 6, 4, 4)."""
        links = self._links(np.asarray(q, float))
        frames = []
        T = np.broadcast_to(np.eye(4), (*links.shape[:-3], 4, 4))
        for i in range(6):
            T = T @ links[..., i, :, :]
            frames.append(T)
        return np.stack(frames, axis=-3)

    def fk_flange(self, q: np.ndarray) -> np.ndarray:
        """T_base_flange for joints q (..., 6)."""
        links = self._links(np.asarray(q, float))
        T = links[..., 0, :, :]
        for i in range(1, 6):
            T = T @ links[..., i, :, :]
        return T

    def fk(self, q: np.ndarray) -> np.ndarray:
        """T_base_tcp for joints q (..., 6)."""
        return self.fk_flange(q) @ self.T_flange_tcp

    def tcp_lever_arms(self, q: np.ndarray) -> np.ndarray:
        """m per rad/s: how fast the TCP moves per unit speed of each joint alone at ``q``
        (6,), the norms of the positional Jacobian's columns. Their sum weighted by the
        joint speeds bounds the TCP speed whatever the joints do together."""
        frames = self.link_frames(np.asarray(q, float))
        p_tcp = (frames[5] @ self.T_flange_tcp)[:3, 3]
        axes = np.vstack([[0.0, 0.0, 1.0], frames[:5, :3, 2]])  # joint i turns about z_{i-1}
        origins = np.vstack([[0.0, 0.0, 0.0], frames[:5, :3, 3]])
        return np.linalg.norm(np.cross(axes, p_tcp - origins), axis=1)

    def fk_camera(self, q: np.ndarray) -> np.ndarray:
        """T_base_camera: the wrist camera's pose (robot FK times the hand-eye transform)."""
        return self.fk_flange(q) @ self.T_flange_camera

    # --- inverse ------------------------------------------------------------------------
    def ik_flange(self, T_base_flange: np.ndarray, q6_default: float = 0.0) -> np.ndarray:
        """All (up to 8) joint solutions in (-π, π] reaching a flange pose; shape (n, 6).

        At the wrist singularity (sin q5 = 0) q6 is free; it is set to ``q6_default``.
        """
        m = self.model
        d1, d4, d5, d6 = m.d[0], m.d[3], m.d[4], m.d[5]
        a2, a3 = m.a[1], m.a[2]
        T = np.asarray(T_base_flange, float)
        p06 = T[:3, 3]
        p05 = p06 - d6 * T[:3, 2]
        r_xy = math.hypot(p05[0], p05[1])
        if r_xy < abs(d4) - 1e-12:
            return np.zeros((0, 6))
        sols: list[list[float]] = []
        phi1 = math.atan2(p05[1], p05[0])
        phi2 = math.acos(max(-1.0, min(1.0, d4 / r_xy)))
        for s_shoulder in (1.0, -1.0):
            q1 = phi1 + s_shoulder * phi2 + math.pi / 2
            s1, c1 = math.sin(q1), math.cos(q1)
            c5 = (p06[0] * s1 - p06[1] * c1 - d4) / d6
            if abs(c5) > 1.0 + 1e-9:
                continue
            c5 = max(-1.0, min(1.0, c5))
            for s_wrist in (1.0, -1.0):
                q5 = s_wrist * math.acos(c5)
                s5 = math.sin(q5)
                # R_1_6 = Rz(q2+q3+q4) Ry(-q5) Rz(q6): its last row is (s5 c6, -s5 s6, c5).
                T01 = _dh(np.array(q1), d1, 0.0, m.alpha[0])
                T16 = invert(T01) @ T
                q6 = q6_default if abs(s5) < 1e-10 else math.atan2(-T16[2, 1] / s5, T16[2, 0] / s5)
                T45 = _dh(np.array(q5), d5, 0.0, m.alpha[4])
                T56 = _dh(np.array(q6), d6, 0.0, m.alpha[5])
                T14 = T16 @ invert(T45 @ T56)
                p14x, p14y = T14[0, 3], T14[1, 3]
                # Joints 2-4 are parallel to z1: the 2R chain (a2, a3) lies in x1-y1.
                r2 = p14x * p14x + p14y * p14y
                c3 = (r2 - a2 * a2 - a3 * a3) / (2.0 * a2 * a3)
                if abs(c3) > 1.0 + 1e-9:
                    continue
                c3 = max(-1.0, min(1.0, c3))
                for s_elbow in (1.0, -1.0):
                    q3 = s_elbow * math.acos(c3)
                    q2 = math.atan2(p14y, p14x) - math.atan2(
                        a3 * math.sin(q3), a2 + a3 * math.cos(q3)
                    )
                    T12 = _dh(np.array(q2), 0.0, a2, m.alpha[1])
                    T23 = _dh(np.array(q3), 0.0, a3, m.alpha[2])
                    T34 = invert(T12 @ T23) @ T14
                    q4 = math.atan2(T34[1, 0], T34[0, 0])
                    sols.append([q1, q2, q3, q4, q5, q6])
        if not sols:
            return np.zeros((0, 6))
        return _wrap(np.array(sols))

    def ik(
        self,
        T_base_tcp: np.ndarray,
        q_near: np.ndarray | None = None,
        tol: float = 1e-6,
    ) -> np.ndarray:
        """All valid solutions for a TCP pose, each within the joint limits; shape (n, 6).

        Every angle is moved by multiples of 2π to the equivalent nearest ``q_near``
        (or zero) that lies within the limits; solutions that cannot be brought within
        them, or that do not reproduce the pose to ``tol``, are dropped. Sorted by
        distance to ``q_near``.
        """
        T_base_flange = np.asarray(T_base_tcp, float) @ self.T_tcp_flange
        ref = np.zeros(6) if q_near is None else np.asarray(q_near, float)
        raw = self.ik_flange(T_base_flange, q6_default=float(ref[5]))
        if len(raw) == 0:
            return raw
        # Nearest 2π-equivalent of each angle to the reference, then into the limits.
        sols = ref + _wrap(raw - ref)
        sols = np.where(sols > self.joint_max, sols - TWO_PI, sols)
        sols = np.where(sols < self.joint_min, sols + TWO_PI, sols)
        inside = np.all((sols >= self.joint_min - 1e-12) & (sols <= self.joint_max + 1e-12), axis=1)
        sols = sols[inside]
        if len(sols) == 0:
            return sols
        T_check = self.fk_flange(sols)
        dt, dr = pose_errors(T_check, T_base_flange)
        sols = sols[(dt <= tol) & (dr <= tol)]
        order = np.argsort(np.linalg.norm(sols - ref, axis=1))
        return _dedupe(sols[order])

    def ik_nearest(self, T_base_tcp: np.ndarray, q_near: np.ndarray) -> np.ndarray:
        """The solution nearest the current joints, or :class:`UnreachableError`."""
        sols = self.ik(T_base_tcp, q_near)
        if len(sols) == 0:
            p = np.asarray(T_base_tcp)[:3, 3]
            raise UnreachableError(
                f"{self.model.name}: no IK solution within joint limits for TCP at "
                f"({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m (base frame; reach "
                f"{self.model.reach:.2f} m)"
            )
        return sols[0]

    def within_limits(self, q: np.ndarray) -> bool:
        q = np.asarray(q)
        return bool(np.all(q >= self.joint_min) and np.all(q <= self.joint_max))


def _dedupe(sols: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    keep: list[np.ndarray] = []
    for q in sols:
        if all(np.max(np.abs(q - k)) > eps for k in keep):
            keep.append(q)
    return np.array(keep)


def pose_errors(T_a: np.ndarray, T_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translation (m) and rotation (rad) errors between pose batches, precise near zero.

    The angle comes from atan2(|axis part|, cos part) of R_a^T R_b rather than
    acos(trace), which loses half the digits for small angles.
    """
    dt = np.linalg.norm(T_a[..., :3, 3] - T_b[..., :3, 3], axis=-1)
    R = np.swapaxes(T_a[..., :3, :3], -1, -2) @ T_b[..., :3, :3]
    v = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        axis=-1,
    )
    sin_part = 0.5 * np.linalg.norm(v, axis=-1)
    cos_part = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    return dt, np.arctan2(sin_part, cos_part)


def pose_error(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """(translation error m, rotation error rad) between two poses."""
    dt, dr = pose_errors(np.asarray(T_a), np.asarray(T_b))
    return float(dt), float(dr)
