"""Safety limits, the arm's own bounds, and the check every trajectory passes.

:class:`SafetyLimits` is what a mission may set: every number finite, ordered and
inside the arm's :class:`HardwareEnvelope`, so a mission can tighten a limit but never
switch it off (a NaN would make every comparison false). :func:`check_trajectory` is
the check behind :class:`~pogs_bt.motion.gate.SafetyGate`, the one gate every command
to an arm passes. A violation names the limit, the time into the motion and the value,
and is raised before anything is sent.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from pogs_bt.errors import PogsError

if TYPE_CHECKING:
    from pogs_bt.motion.kinematics import URKinematics, URModel


class SafetyViolation(PogsError):
    """A motion would break a safety limit; nothing of it was sent."""

    exit_code = 1

    def __init__(
        self, limit: str, t: float, value: float, bound: float, unit: str, detail: str = ""
    ) -> None:
        self.limit, self.t, self.value, self.bound = limit, t, value, bound
        what = detail or (
            f"{limit} would be {value:.4g} {unit} at t={t:.3f} s (limit {bound:.4g} {unit})"
        )
        super().__init__(f"safety: {what}; the robot did not move")

    @classmethod
    def non_finite(cls, what: str, t: float) -> SafetyViolation:
        """A sample that is NaN or infinite: no comparison can pass it as safe."""
        return cls(
            f"{what} (not finite)",
            t,
            math.nan,
            math.nan,
            "",
            detail=f"{what} is not a finite number at t={t:.3f} s",
        )


Vec3 = tuple[float, float, float]
Vec6 = tuple[float, float, float, float, float, float]

# Bounds that are not the arm's published figures but keep a setting plausible: a jerk
# of 1e9 is not a limit. Each is far above what a UR can do, far below absurd.
MAX_JOINT_JERK = 2000.0  # rad/s^3
MAX_TCP_ACCELERATION = 10.0  # m/s^2
MAX_TCP_JERK = 500.0  # m/s^3
MAX_TCP_ANGULAR_SPEED = math.pi  # rad/s
MAX_WORKSPACE_EXTENT = 5.0  # m from the base along any axis
MAX_CLEARANCE = 0.5  # m
MIN_BOX_SIZE = 0.01  # m: a workspace box thinner than this along an axis is a typo


@dataclass(frozen=True)
class HardwareEnvelope:
    """The arm's own bounds: joint range, joint speed and acceleration, TCP speed.

    No setting may exceed them; they come from the arm model (``URModel``), not from
    a mission."""

    joint_min: np.ndarray  # rad
    joint_max: np.ndarray  # rad
    max_joint_velocity: np.ndarray  # rad/s
    max_joint_acceleration: np.ndarray  # rad/s^2
    max_tcp_speed: float  # m/s

    @classmethod
    def of(cls, model: URModel) -> HardwareEnvelope:
        return cls(
            np.asarray(model.joint_min, float),
            np.asarray(model.joint_max, float),
            np.asarray(model.max_velocity, float),
            np.asarray(model.max_acceleration, float),
            float(model.max_tcp_speed),
        )

    def problems(self, limits: SafetyLimits) -> list[tuple[str, str]]:
        """``(field, message)`` for each limit outside this envelope (none: all inside)."""
        found: list[tuple[str, str]] = []

        def over(name: str, values: tuple[float, ...], bound: np.ndarray, unit: str) -> None:
            for j, (v, b) in enumerate(zip(values, bound, strict=True)):
                if v > b + 1e-12:
                    found.append((name, f"joint {j + 1}: {v:g} {unit} is above the arm's {b:g}"))
                    return

        over("max_joint_velocity", limits.max_joint_velocity, self.max_joint_velocity, "rad/s")
        over(
            "max_joint_acceleration",
            limits.max_joint_acceleration,
            self.max_joint_acceleration,
            "rad/s^2",
        )
        if limits.max_tcp_speed > self.max_tcp_speed + 1e-12:
            found.append(
                (
                    "max_tcp_speed",
                    f"{limits.max_tcp_speed:g} m/s is above the arm's rated "
                    f"{self.max_tcp_speed:g} m/s",
                )
            )
        for name, values in (("joint_min", limits.joint_min), ("joint_max", limits.joint_max)):
            if values is None:
                continue
            for j, v in enumerate(values):
                lo, hi = self.joint_min[j], self.joint_max[j]
                if not lo - 1e-12 <= v <= hi + 1e-12:
                    found.append(
                        (name, f"joint {j + 1}: {v:g} rad is outside the arm's [{lo:g}, {hi:g}]")
                    )
                    break
        return found


class SafetyLimits(BaseModel):
    """Limits checked on every command to the arm; defaults are well inside a UR5e's own.

    Every value is finite and bounded, so a mission can tighten a limit, never disable
    it. Frozen: nothing changes a limit after validation."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    joint_min: Vec6 | None = Field(
        None, description="Lower joint limits, rad (default: the arm's limits less 5 degrees)."
    )
    joint_max: Vec6 | None = Field(
        None, description="Upper joint limits, rad (default: the arm's limits less 5 degrees)."
    )
    max_joint_velocity: Vec6 = Field(
        (1.5,) * 6, description="Per-joint speed limit, rad/s (at most the arm's)."
    )
    max_joint_acceleration: Vec6 = Field(
        (4.0,) * 6, description="Per-joint acceleration limit, rad/s^2 (at most the arm's)."
    )
    max_joint_jerk: Vec6 = Field((40.0,) * 6, description="Per-joint jerk for planning, rad/s^3.")
    max_tcp_speed: float = Field(
        0.5, gt=0, description="TCP speed limit, m/s (at most the arm's rated speed)."
    )
    max_tcp_acceleration: float = Field(
        1.5, gt=0, le=MAX_TCP_ACCELERATION, description="Linear-move TCP acceleration, m/s^2."
    )
    max_tcp_jerk: float = Field(
        15.0, gt=0, le=MAX_TCP_JERK, description="Linear-move TCP jerk, m/s^3."
    )
    max_tcp_angular_speed: float = Field(
        1.0, gt=0, le=MAX_TCP_ANGULAR_SPEED, description="Linear-move TCP turn rate, rad/s."
    )
    workspace_min: Vec3 = Field(
        (-1.0, -1.0, -0.05), description="TCP workspace box, lower corner, m (base frame)."
    )
    workspace_max: Vec3 = Field(
        (1.0, 1.0, 1.2), description="TCP workspace box, upper corner, m (base frame)."
    )
    table_z: float = Field(
        0.0, ge=-2.0, le=2.0, description="Height of the table top in the base frame, m."
    )
    table_clearance: float = Field(
        0.003,
        ge=0,
        le=MAX_CLEARANCE,
        description="The TCP and finger tips stay this far above the table, m.",
    )
    payload_clearance: float = Field(
        0.0,
        ge=0,
        le=MAX_CLEARANCE,
        description="A held object's lowest point stays this far above the table, m (0: it "
        "may rest on it; only a motion planned into contact goes lower).",
    )
    tolerance: float = Field(
        1e-6,
        ge=0,
        le=1e-3,
        description="Relative slack for numerical noise in the checks (at most 0.1%).",
    )

    @model_validator(mode="after")
    def _ordered_and_bounded(self) -> SafetyLimits:
        for name in ("max_joint_velocity", "max_joint_acceleration", "max_joint_jerk"):
            values = getattr(self, name)
            if any(v <= 0 for v in values):
                raise ValueError(f"{name}: every joint's limit must be positive, got {values}")
        if any(v > MAX_JOINT_JERK for v in self.max_joint_jerk):
            raise ValueError(f"max_joint_jerk: at most {MAX_JOINT_JERK:g} rad/s^3 per joint")
        for name in ("workspace_min", "workspace_max"):
            if any(abs(v) > MAX_WORKSPACE_EXTENT for v in getattr(self, name)):
                raise ValueError(f"{name}: each coordinate within ±{MAX_WORKSPACE_EXTENT:g} m")
        for axis, lo, hi in zip("xyz", self.workspace_min, self.workspace_max, strict=True):
            if hi - lo < MIN_BOX_SIZE:
                raise ValueError(
                    f"workspace box: {axis} from {lo:g} to {hi:g} m is empty or thinner than "
                    f"{MIN_BOX_SIZE * 100:g} cm (workspace_min must be below workspace_max)"
                )
        if self.joint_min is not None and self.joint_max is not None:
            for j, (lo, hi) in enumerate(zip(self.joint_min, self.joint_max, strict=True)):
                if lo >= hi:
                    raise ValueError(
                        f"joint {j + 1}: joint_min {lo:g} is not below joint_max {hi:g}"
                    )
        return self

    def joint_bounds(self, hw_min: np.ndarray, hw_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The joint range to plan in: these limits, never wider than the arm's own."""
        margin = math.radians(5.0)
        lo = np.asarray(self.joint_min) if self.joint_min is not None else hw_min + margin
        hi = np.asarray(self.joint_max) if self.joint_max is not None else hw_max - margin
        return np.maximum(lo, hw_min), np.minimum(hi, hw_max)


class Payload:
    """What the gripper holds, as the safety check sees it: the object's hull points in
    the TCP frame (m), or nothing. One instance is shared by a planner, its scaled
    copies and the robot's gate, so a grasp that closes on an object changes what every
    later command is checked against, including the lift of the grasp that was planned
    before the close."""

    def __init__(self) -> None:
        self.name: str | None = None
        self.points_tcp: np.ndarray | None = None

    def hold(self, name: str, points_tcp: np.ndarray) -> None:
        """Hold ``name``; ``points_tcp`` (N, 3) are reduced to their convex hull's
        vertices (the lowest point of a rigid body in any pose is one of them)."""
        pts = np.asarray(points_tcp, float).reshape(-1, 3)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if len(pts) >= 8:
            from scipy.spatial import ConvexHull, QhullError

            with contextlib.suppress(QhullError):  # flat or degenerate: every point is kept
                pts = pts[ConvexHull(pts).vertices]
        self.name, self.points_tcp = name, pts

    def release(self) -> None:
        self.name, self.points_tcp = None, None

    def __bool__(self) -> bool:
        return self.points_tcp is not None and len(self.points_tcp) > 0


def keepout_heights(
    T_base_tcp: np.ndarray, finger_half_width: float
) -> list[tuple[str, np.ndarray]]:
    """The heights (m, base frame) the table keep-out applies to, per sample of
    ``T_base_tcp`` (N, 4, 4): the TCP and the two finger tips."""
    p = T_base_tcp[:, :3, 3]
    y_axis = T_base_tcp[:, :3, 1]
    return [
        ("TCP", p[:, 2]),
        ("finger tip A", p[:, 2] + finger_half_width * y_axis[:, 2]),
        ("finger tip B", p[:, 2] - finger_half_width * y_axis[:, 2]),
    ]


def payload_low(T_base_tcp: np.ndarray, payload: Payload) -> np.ndarray:
    """The held object's lowest point (m, base frame) per sample of ``T_base_tcp``."""
    assert payload.points_tcp is not None
    return np.min(T_base_tcp[:, 2, :3] @ payload.points_tcp.T, axis=1) + T_base_tcp[:, 2, 3]


def check_finite(traj, what: str = "trajectory") -> None:
    """:class:`SafetyViolation` for the first sample with a NaN or infinite value."""
    for name, arr in (
        ("time", traj.t),
        ("joints", traj.q),
        ("joint velocity", traj.qd),
        ("joint acceleration", traj.qdd),
    ):
        bad = ~np.isfinite(np.asarray(arr, float))
        if bad.any():
            i = int(np.flatnonzero(bad.reshape(len(bad), -1).any(axis=1))[0])
            t = float(traj.t[i]) if np.isfinite(traj.t[i]) else float(i)
            raise SafetyViolation.non_finite(f"{what} {name} sample {i}", t)


# --- the checks every command is made of ------------------------------------------------
# Each appends (sample index, violation) to ``found``; the caller raises the earliest.
Found = list[tuple[int, SafetyViolation]]


def _first(mask: np.ndarray) -> int | None:
    """The index of the first true sample of a 1-D mask, or None."""
    i = int(np.argmax(mask))  # the first true one, or 0 when none is
    return i if mask[i] else None


def limit_rates(
    found: Found, qd: np.ndarray, qdd: np.ndarray, t: np.ndarray, limits: SafetyLimits
) -> None:
    """Declared joint velocities and accelerations (N, 6) within their limits."""
    tol = 1.0 + limits.tolerance
    for name, arr, bound, unit in (
        ("joint velocity", np.abs(qd), np.asarray(limits.max_joint_velocity), "rad/s"),
        ("joint acceleration", np.abs(qdd), np.asarray(limits.max_joint_acceleration), "rad/s^2"),
    ):
        over = arr > bound * tol + 1e-9
        i = _first(over.any(axis=1))
        if i is not None:
            j = int(np.argmax(over[i]))
            found.append(
                (i, SafetyViolation(f"{name} of joint {j + 1}", t[i], arr[i, j], bound[j], unit))
            )


def limit_steps(
    found: Found, q: np.ndarray, t: np.ndarray, limits: SafetyLimits, T: np.ndarray | None
) -> None:
    """What the positions sent do between samples (N >= 2): the joint speed and, given
    the TCP poses ``T``, the TCP speed, from the steps themselves (a controller is sent
    positions, not the velocities declared beside them)."""
    if len(t) < 2:
        return
    tol = 1.0 + limits.tolerance
    dt = np.diff(t)
    step = np.abs(np.diff(q, axis=0)) / dt[:, None]
    bound = np.asarray(limits.max_joint_velocity)
    over = step > bound * tol + 1e-6
    i = _first(over.any(axis=1))
    if i is not None:
        j = int(np.argmax(over[i]))
        found.append(
            (
                i + 1,
                SafetyViolation(
                    f"joint speed of joint {j + 1} (the step sent)",
                    t[i + 1],
                    step[i, j],
                    bound[j],
                    "rad/s",
                ),
            )
        )
    if T is not None:
        speed = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1) / dt
        i = _first(speed > limits.max_tcp_speed * tol + 1e-9)
        if i is not None:
            found.append(
                (
                    i + 1,
                    SafetyViolation("TCP speed", t[i + 1], speed[i], limits.max_tcp_speed, "m/s"),
                )
            )


def limit_places(
    found: Found,
    q: np.ndarray,
    T: np.ndarray,
    t: np.ndarray,
    kin: URKinematics,
    limits: SafetyLimits,
    finger_half_width: float,
    payload: Payload | None,
    from_start: bool,
    into_contact: bool = False,
    labels: list[str] | None = None,
) -> None:
    """Where the arm is at each sample: joint range, TCP in the workspace box, TCP,
    finger tips and a held object above the table keep-out. ``from_start``: sample 0 is
    where the arm already is, and from inside the keep-out band the others may back out,
    never go deeper (else the arm could not leave where a plan touching the floor put
    it); without it every sample must be clear. ``into_contact``: a force-guarded move
    planned past the believed surface (it stops on contact), whose held object may go as
    low as the last sample, never lower on the way. ``labels`` name what a sample is."""

    def what(name: str, i: int) -> str:
        return f"{name}{f' ({labels[i]})' if labels and labels[i] else ''}"

    lo, hi = kin.joint_min, kin.joint_max
    out = (q < lo - 1e-9) | (q > hi + 1e-9)
    i = _first(out.any(axis=1))
    if i is not None:
        j = int(np.argmax(out[i]))
        bound = lo[j] if q[i, j] < lo[j] else hi[j]
        found.append(
            (i, SafetyViolation(what(f"position of joint {j + 1}", i), t[i], q[i, j], bound, "rad"))
        )
    p = T[:, :3, 3]
    wmin, wmax = np.asarray(limits.workspace_min), np.asarray(limits.workspace_max)
    outside = (p < wmin - 1e-9) | (p > wmax + 1e-9)
    i = _first(outside.any(axis=1))
    if i is not None:
        axis = int(np.argmax(outside[i]))
        bound = wmin[axis] if p[i, axis] < wmin[axis] else wmax[axis]
        found.append(
            (
                i,
                SafetyViolation(
                    what(f"TCP {'xyz'[axis]} (workspace box)", i), t[i], p[i, axis], bound, "m"
                ),
            )
        )
    floor = limits.table_z + limits.table_clearance
    checks = [(name, z, floor, False) for name, z in keepout_heights(T, finger_half_width)]
    if payload:
        held = f"held {payload.name or 'object'}"
        checks.append(
            (held, payload_low(T, payload), limits.table_z + limits.payload_clearance, True)
        )
    for name, z, bound, is_payload in checks:
        allowed = min(bound, float(z[0])) if from_start else bound
        if is_payload and into_contact:
            allowed = min(allowed, float(z[-1]))
        i = _first(z < allowed - 1e-9)
        if i is not None:
            found.append(
                (
                    i,
                    SafetyViolation(
                        what(f"{name} height (table keep-out plane)", i), t[i], z[i], bound, "m"
                    ),
                )
            )


def raise_earliest(found: Found) -> None:
    if found:
        raise min(found, key=lambda item: item[0])[1]


def check_pose(
    q: np.ndarray,
    kin: URKinematics,
    limits: SafetyLimits,
    finger_half_width: float = 0.0425,
    payload: Payload | None = None,
) -> None:
    """Raise :class:`SafetyViolation` unless the arm may stand at ``q``: finite, in the
    joint range, the TCP in the workspace box, the TCP, finger tips and a held object
    above the keep-out. Stricter than a motionless trajectory, which may start inside
    the keep-out band to back out of it: this is where a motion may start or end."""
    q = np.asarray(q, float)
    if q.shape != (6,) or not np.all(np.isfinite(q)):
        raise SafetyViolation.non_finite("joint configuration", 0.0)
    found: Found = []
    limit_places(
        found,
        q[None],
        kin.fk(q[None]),
        np.zeros(1),
        kin,
        limits,
        finger_half_width,
        payload,
        from_start=False,
    )
    raise_earliest(found)


def check_trajectory(
    traj,
    kin: URKinematics,
    limits: SafetyLimits,
    finger_half_width: float = 0.0425,
    payload: Payload | None = None,
    into_contact: bool = False,
) -> None:
    """Raise :class:`SafetyViolation` for the earliest sample that breaks any limit.

    Checked: every value finite, time increasing, the declared joint velocities and
    accelerations, the joint and TCP speeds of the steps between samples, the joint
    range, the workspace box, and the table keep-out for the TCP, the finger tips and a
    held object (``payload``): a joint move or a turn of the wrist can swing what hangs
    under the fingers through the table while the TCP and finger tips stay clear
    (``into_contact``: see :func:`limit_places`)."""
    check_finite(traj)
    q, qd, qdd, t = traj.q, traj.qd, traj.qdd, np.asarray(traj.t, float)
    if len(t) == 0:
        raise SafetyViolation("trajectory", 0.0, 0.0, 0.0, "", detail="the trajectory is empty")
    if len(t) > 1 and np.any(np.diff(t) <= 0):
        i = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise SafetyViolation(
            "sample time", float(t[i]), 0.0, 0.0, "", detail=f"sample {i}'s time does not increase"
        )
    found: Found = []
    limit_rates(found, qd, qdd, t, limits)
    T = kin.fk(q)
    limit_steps(found, q, t, limits, T)
    limit_places(found, q, T, t, kin, limits, finger_half_width, payload, True, into_contact)
    raise_earliest(found)
