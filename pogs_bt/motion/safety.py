"""Safety limits, and the check every trajectory passes before anything is sent.

A violation names the limit, the time into the trajectory and the value, and is
raised before the robot moves (the driver never sees an unchecked trajectory).
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pogs_bt.errors import PogsError


class SafetyViolation(PogsError):
    """A planned motion would break a safety limit; nothing was sent."""

    exit_code = 1

    def __init__(self, limit: str, t: float, value: float, bound: float, unit: str) -> None:
        self.limit, self.t, self.value, self.bound = limit, t, value, bound
        super().__init__(
            f"safety: {limit} would be {value:.4g} {unit} at t={t:.3f} s "
            f"(limit {bound:.4g} {unit}); "
            "the robot did not move"
        )


Vec6 = tuple[float, float, float, float, float, float]


class SafetyLimits(BaseModel):
    """Limits checked on every trajectory; defaults are well inside a UR5e's hardware limits."""

    model_config = ConfigDict(extra="forbid")

    joint_min: Vec6 | None = Field(
        None, description="Lower joint limits, rad (default: hardware limits less 5 degrees)."
    )
    joint_max: Vec6 | None = Field(None, description="Upper joint limits, rad.")
    max_joint_velocity: Vec6 = Field((1.5,) * 6, description="Per-joint speed limit, rad/s.")
    max_joint_acceleration: Vec6 = Field((4.0,) * 6, description="Per-joint limit, rad/s^2.")
    max_joint_jerk: Vec6 = Field((40.0,) * 6, description="Per-joint jerk for planning, rad/s^3.")
    max_tcp_speed: float = Field(0.5, gt=0, description="TCP speed limit, m/s.")
    max_tcp_acceleration: float = Field(1.5, gt=0, description="Linear-move TCP accel, m/s^2.")
    max_tcp_jerk: float = Field(15.0, gt=0, description="Linear-move TCP jerk, m/s^3.")
    max_tcp_angular_speed: float = Field(1.0, gt=0, description="Linear-move TCP rate, rad/s.")
    workspace_min: tuple[float, float, float] = Field(
        (-1.0, -1.0, -0.05), description="TCP workspace box lower corner, m (base frame)."
    )
    workspace_max: tuple[float, float, float] = Field(
        (1.0, 1.0, 1.2), description="TCP workspace box upper corner, m."
    )
    table_z: float = Field(0.0, description="Height of the table top in the base frame, m.")
    table_clearance: float = Field(
        0.003, ge=0, description="The TCP and finger tips stay this far above the table, m."
    )
    payload_clearance: float = Field(
        0.0,
        ge=0,
        description="A held object's lowest point stays this far above the table, m (0: it "
        "may rest on it; only a motion planned into contact goes lower).",
    )
    tolerance: float = Field(
        1e-6, ge=0, description="Relative slack for numerical noise in the checks."
    )

    def joint_bounds(self, hw_min: np.ndarray, hw_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        margin = math.radians(5.0)
        lo = np.asarray(self.joint_min) if self.joint_min is not None else hw_min + margin
        hi = np.asarray(self.joint_max) if self.joint_max is not None else hw_max - margin
        return np.maximum(lo, hw_min), np.minimum(hi, hw_max)


class Payload:
    """What the gripper holds, as the safety check sees it: the object's hull points in
    the TCP frame (m), or nothing. One instance is shared by a planner and its scaled
    copies, so a grasp that closes on an object changes what every later plan is checked
    against, including the lift of the grasp that was planned before the close."""

    def __init__(self) -> None:
        self.name: str | None = None
        self.points_tcp: np.ndarray | None = None

    def hold(self, name: str, points_tcp: np.ndarray) -> None:
        """Hold ``name``; ``points_tcp`` (N, 3) are reduced to their convex hull's
        vertices (the lowest point of a rigid body in any pose is one of them)."""
        pts = np.asarray(points_tcp, float).reshape(-1, 3)
        if len(pts) >= 8:
            from scipy.spatial import ConvexHull, QhullError

            with contextlib.suppress(QhullError):  # flat or degenerate: every point is kept
                pts = pts[ConvexHull(pts).vertices]
        self.name, self.points_tcp = name, pts

    def release(self) -> None:
        self.name, self.points_tcp = None, None

    def __bool__(self) -> bool:
        return self.points_tcp is not None and len(self.points_tcp) > 0


def check_trajectory(
    traj,
    kin,
    limits: SafetyLimits,
    finger_half_width: float = 0.0425,
    payload: Payload | None = None,
    into_contact: bool = False,
) -> None:
    """Raise :class:`SafetyViolation` for the earliest sample that breaks any limit.

    A held object (``payload``) stays above the table plane too: a joint move or a turn
    of the wrist can swing what hangs under the fingers through the table while the TCP
    and finger tips stay clear (a held iron went 2.6 cm in between two place candidates,
    see ``place``). ``into_contact`` is a force-guarded move planned past the believed
    surface (it stops on contact): its object may go as low as where the move ends,
    never lower on the way."""
    q, qd, qdd, t = traj.q, traj.qd, traj.qdd, traj.t
    tol = 1.0 + limits.tolerance
    found: list[tuple[int, SafetyViolation]] = []

    def first(mask: np.ndarray) -> int | None:
        hits = np.flatnonzero(mask)
        return int(hits[0]) if len(hits) else None

    for name, arr, bound, unit in (
        ("joint velocity", np.abs(qd), np.asarray(limits.max_joint_velocity), "rad/s"),
        ("joint acceleration", np.abs(qdd), np.asarray(limits.max_joint_acceleration), "rad/s^2"),
    ):
        over = arr > bound * tol + 1e-9
        i = first(over.any(axis=1))
        if i is not None:
            j = int(np.argmax(over[i]))
            found.append(
                (i, SafetyViolation(f"{name} of joint {j + 1}", t[i], arr[i, j], bound[j], unit))
            )
    lo, hi = kin.joint_min, kin.joint_max
    out = (q < lo - 1e-9) | (q > hi + 1e-9)
    i = first(out.any(axis=1))
    if i is not None:
        j = int(np.argmax(out[i]))
        bound = lo[j] if q[i, j] < lo[j] else hi[j]
        found.append(
            (i, SafetyViolation(f"position of joint {j + 1}", t[i], q[i, j], bound, "rad"))
        )

    T = kin.fk(q)
    p = T[:, :3, 3]
    if len(t) > 1:
        speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.maximum(np.diff(t), 1e-12)
        i = first(speed > limits.max_tcp_speed * tol + 1e-9)
        if i is not None:
            found.append(
                (
                    i + 1,
                    SafetyViolation("TCP speed", t[i + 1], speed[i], limits.max_tcp_speed, "m/s"),
                )
            )
    wmin, wmax = np.asarray(limits.workspace_min), np.asarray(limits.workspace_max)
    outside = (p < wmin - 1e-9) | (p > wmax + 1e-9)
    i = first(outside.any(axis=1))
    if i is not None:
        axis = int(np.argmax(outside[i]))
        bound = wmin[axis] if p[i, axis] < wmin[axis] else wmax[axis]
        found.append(
            (i, SafetyViolation(f"TCP {'xyz'[axis]} (workspace box)", t[i], p[i, axis], bound, "m"))
        )
    floor = limits.table_z + limits.table_clearance
    y_axis = T[:, :3, 1]
    for name, pts in (
        ("TCP", p),
        ("finger tip A", p + finger_half_width * y_axis),
        ("finger tip B", p - finger_half_width * y_axis),
    ):
        # a motion that starts inside the keep-out band (the arm settled a fraction of a
        # millimetre below a plan that touched the floor) may leave it, never go deeper:
        # otherwise the robot could not even back out of where it stands
        start = float(pts[0, 2])
        allowed = min(floor, start) if start < floor else floor
        i = first(pts[:, 2] < allowed - 1e-9)
        if i is not None:
            found.append(
                (
                    i,
                    SafetyViolation(
                        f"{name} height (table keep-out plane)", t[i], pts[i, 2], floor, "m"
                    ),
                )
            )
    if payload:
        pts = payload.points_tcp
        low = np.min(T[:, 2, :3] @ pts.T, axis=1) + p[:, 2]  # lowest held point per sample
        held_floor = limits.table_z + limits.payload_clearance
        allowed = min(held_floor, float(low[0]))  # may back out of where it already is
        if into_contact:
            allowed = min(allowed, float(low[-1]))
        i = first(low < allowed - 1e-9)
        if i is not None:
            found.append(
                (
                    i,
                    SafetyViolation(
                        f"held {payload.name or 'object'} height (table keep-out plane)",
                        t[i],
                        low[i],
                        held_floor,
                        "m",
                    ),
                )
            )
    if found:
        raise min(found, key=lambda item: item[0])[1]
