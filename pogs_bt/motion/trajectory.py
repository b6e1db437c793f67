"""Time-parameterised arm motion with ruckig: point-to-point, straight lines, servoing.

Trajectories are data (:class:`JointTrajectory`: sampled times, joints, velocities,
accelerations) so they can be checked, drawn and sent. :class:`MotionPlanner`
emits only trajectories that pass its :class:`~pogs_bt.motion.gate.SafetyGate` (the
robot driver checks them again as it sends them); when a limit that ruckig does not
know about (TCP speed) would be broken, it slows the motion down and plans again
rather than handing back something unsafe.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from ruckig import (
    InputParameter,
    OutputParameter,
    Result,
    Ruckig,
    RuckigError,
    Trajectory,
)

from pogs_bt.geometry import exp_so3, log_so3
from pogs_bt.motion.gate import SafetyGate, ruckig_retrying
from pogs_bt.motion.kinematics import UnreachableError, URKinematics
from pogs_bt.motion.safety import Payload, SafetyLimits, SafetyViolation


class PlanningError(ValueError):
    """No trajectory meets the request (unreachable, a configuration flip, ...)."""


@dataclass
class JointTrajectory:
    """Samples of a joint trajectory: t (N,), q/qd/qdd (N, 6). Starts at t = 0."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    kind: str = "joint"

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0]) if len(self.t) > 1 else 0.0

    @classmethod
    def from_ruckig(cls, traj: Trajectory, dt: float, kind: str = "stop") -> JointTrajectory:
        """A ruckig trajectory sampled every ``dt`` s."""
        t, q, qd, qdd = _sample_ruckig(traj, dt)
        return cls(t, q, qd, qdd, kind)

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Joints and velocities at time t (clamped to the ends), linear between samples."""
        if t <= 0.0:
            return self.q[0].copy(), self.qd[0].copy()
        if t >= self.t[-1]:
            return self.q[-1].copy(), np.zeros(6)
        i = int(np.searchsorted(self.t, t)) - 1
        i = max(0, min(i, len(self.t) - 2))
        w = (t - self.t[i]) / (self.t[i + 1] - self.t[i])
        return (1 - w) * self.q[i] + w * self.q[i + 1], (1 - w) * self.qd[i] + w * self.qd[i + 1]


def _sample_ruckig(
    traj: Trajectory, dt: float, time_scale: float = 1.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sample every ``dt`` s, slowed down by ``time_scale`` in (0, 1].

    Slowing a trajectory by s is exact time dilation (t' = t / s, v' = s v,
    a' = s^2 a, j' = s^3 j): the scaled motion stays within the scaled limits, and
    ruckig never sees the tiny limits that make its solver fail at low speed.
    """
    duration = traj.duration / time_scale
    n = max(2, math.ceil(duration / dt) + 1)
    t = np.linspace(0.0, duration, n)
    q = np.empty((n, traj.degrees_of_freedom))
    qd = np.empty_like(q)
    qdd = np.empty_like(q)
    for i, ti in enumerate(t):
        q[i], qd[i], qdd[i] = traj.at_time(float(ti * time_scale))
    return t, q, qd * time_scale, qdd * time_scale * time_scale


def _robust(call: Callable[[], Result], inp: InputParameter) -> Result:
    """:func:`~pogs_bt.motion.gate.ruckig_retrying`, its last error a PlanningError."""
    try:
        return ruckig_retrying(call, inp)
    except RuckigError as exc:
        raise PlanningError(f"ruckig rejected the motion: {exc}") from None


def _ruckig_offline(
    q0: np.ndarray,
    q1: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    j: np.ndarray,
    v0: np.ndarray | None = None,
    a0: np.ndarray | None = None,
) -> Trajectory:
    dofs = len(q0)
    otg = Ruckig(dofs)
    inp = InputParameter(dofs)
    inp.current_position = list(map(float, q0))
    inp.current_velocity = list(map(float, v0)) if v0 is not None else [0.0] * dofs
    inp.current_acceleration = list(map(float, a0)) if a0 is not None else [0.0] * dofs
    inp.target_position = list(map(float, q1))
    inp.max_velocity = list(map(float, v))
    inp.max_acceleration = list(map(float, a))
    inp.max_jerk = list(map(float, j))
    traj = Trajectory(dofs)
    result = _robust(lambda: otg.calculate(inp, traj), inp)
    if result not in (Result.Working, Result.Finished):
        raise PlanningError(f"ruckig could not plan the motion: {result}")
    return traj


class MotionPlanner:
    """Plans arm motions within safety limits, scaled by ``speed_scale`` in (0, 1].

    Every trajectory it returns has passed its :class:`SafetyGate` (``gate``: made from
    ``limits`` when not given; :meth:`scaled` copies share it, and with it the held
    payload)."""

    def __init__(
        self,
        kin: URKinematics,
        limits: SafetyLimits,
        speed_scale: float = 1.0,
        sample_dt: float | None = None,
        finger_half_width: float = 0.0425,
        max_replans: int = 8,
        payload: Payload | None = None,
        gate: SafetyGate | None = None,
    ) -> None:
        if not 0.0 < speed_scale <= 1.0:
            raise ValueError("speed_scale must be in (0, 1]")
        self.dt = sample_dt or 1.0 / kin.model.controller_hz
        if not 1e-4 <= self.dt <= 0.1:
            raise ValueError(f"sample period {self.dt:g} s is outside [0.0001, 0.1] s")
        self.gate = gate or SafetyGate(kin, limits, finger_half_width, payload)
        self.kin = kin
        self.limits = self.gate.limits
        self.speed_scale = speed_scale
        self.finger_half_width = finger_half_width
        self.max_replans = max_replans
        self.payload = self.gate.payload  # shared by scaled() and the robot's gate
        limits = self.limits
        self.v = np.minimum(
            np.asarray(limits.max_joint_velocity), np.asarray(kin.model.max_velocity)
        )
        self.a = np.asarray(limits.max_joint_acceleration, float)
        self.j = np.asarray(limits.max_joint_jerk, float)

    def scaled(self, speed_scale: float) -> MotionPlanner:
        """The same planner at another speed scale (e.g. a slow approach)."""
        return MotionPlanner(
            self.kin,
            self.limits,
            speed_scale,
            self.dt,
            self.finger_half_width,
            self.max_replans,
            gate=self.gate,
        )

    def check(self, traj: JointTrajectory, into_contact: bool = False) -> JointTrajectory:
        """The trajectory, once it has passed the gate (else :class:`SafetyViolation`)."""
        self.gate.check_trajectory(traj, into_contact)
        return traj

    def _online_limits(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = self.speed_scale
        return self.v * s, self.a * s, self.j * s

    def _hold(self, q: np.ndarray, kind: str) -> JointTrajectory:
        """A motionless two-sample trajectory: the target is where the arm already is."""
        return JointTrajectory(
            np.array([0.0, self.dt]), np.stack([q, q]), np.zeros((2, 6)), np.zeros((2, 6)), kind
        )

    def _tcp_speed(self, q: np.ndarray, t: np.ndarray) -> float:
        if len(t) < 2:
            return 0.0
        p = self.kin.fk(q)[:, :3, 3]
        dt = np.maximum(np.diff(t), 1e-12)
        return float(np.max(np.linalg.norm(np.diff(p, axis=0), axis=1) / dt))

    # --- point to point ---------------------------------------------------------------
    def joint_move(self, q0: np.ndarray, q1: np.ndarray) -> JointTrajectory:
        """Joint-space move between two configurations, time-optimal under the limits."""
        q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
        if not self.kin.within_limits(q1):
            raise PlanningError(
                f"target joints {np.round(q1, 3).tolist()} are outside the joint limits"
            )
        if np.max(np.abs(q1 - q0)) < 1e-9:
            return self.check(self._hold(q0, "joint"))
        traj = _ruckig_offline(q0, q1, self.v, self.a, self.j)
        scale = self.speed_scale
        for _ in range(self.max_replans):
            t, q, qd, qdd = _sample_ruckig(traj, self.dt, scale)
            tcp = self._tcp_speed(q, t)
            if tcp <= self.limits.max_tcp_speed * 0.999:
                return self.check(JointTrajectory(t, q, qd, qdd, "joint"))
            scale *= 0.98 * self.limits.max_tcp_speed / tcp
        raise PlanningError("could not slow the move below the TCP speed limit")

    def pose_move(self, q0: np.ndarray, T_base_tcp: np.ndarray) -> JointTrajectory:
        """Joint-space move to the IK solution nearest the current joints."""
        try:
            q1 = self.kin.ik_nearest(T_base_tcp, q0)
        except UnreachableError as exc:
            raise PlanningError(str(exc)) from None
        return self.joint_move(q0, q1)

    # --- straight lines ---------------------------------------------------------------
    def linear_move(
        self,
        q0: np.ndarray,
        T_goal: np.ndarray,
        knot_spacing: float = 0.002,
        into_contact: bool = False,
    ) -> JointTrajectory:
        """Straight TCP line (and slerped orientation) from the current pose to ``T_goal``.

        The path s in [0, 1] is timed with ruckig under TCP linear/angular limits; joints
        come from IK at knots every ``knot_spacing`` m (or 0.5 degree), each nearest the
        previous, so the arm never flips configuration on the way. ``into_contact``: a
        force-guarded move planned past the surface (see
        :func:`~pogs_bt.motion.safety.check_trajectory`).
        """
        q0 = np.asarray(q0, float)
        T0 = self.kin.fk(q0)
        p0, p1 = T0[:3, 3], np.asarray(T_goal)[:3, 3]
        R0, R1 = T0[:3, :3], np.asarray(T_goal)[:3, :3]
        length = float(np.linalg.norm(p1 - p0))
        rotvec = log_so3(R0.T @ R1)
        angle = float(np.linalg.norm(rotvec))
        if length < 1e-7 and angle < 1e-7:
            return self.check(self._hold(q0, "linear"), into_contact)
        n_knots = int(
            max(2, math.ceil(length / knot_spacing), math.ceil(angle / math.radians(0.5)))
        )
        s_knots = np.linspace(0.0, 1.0, n_knots + 1)
        q_knots = np.empty((len(s_knots), 6))
        q_knots[0] = q0
        for i, s in enumerate(s_knots[1:], start=1):
            T = np.eye(4)
            T[:3, :3] = R0 @ exp_so3(rotvec * s)
            T[:3, 3] = p0 + s * (p1 - p0)
            sols = self.kin.ik(T, q_knots[i - 1])
            if len(sols) == 0:
                raise PlanningError(
                    f"linear move leaves the reachable workspace at {s * 100:.0f}% of the path "
                    f"(TCP at {np.round(T[:3, 3], 3).tolist()} m)"
                )
            q_knots[i] = sols[0]
        jumps = np.max(np.abs(np.diff(q_knots, axis=0)), axis=1)
        step_bound = max(0.15, 40 * (knot_spacing / max(length, 1e-9) if length else 0.0))
        if np.any(jumps > step_bound):
            k = int(np.argmax(jumps))
            raise PlanningError(
                "linear move passes a singularity or configuration flip at "
                f"{s_knots[k] * 100:.0f}% "
                f"of the path (joint step {jumps[k]:.2f} rad between knots)"
            )
        lim_v = min(
            self.limits.max_tcp_speed * 0.98 / max(length, 1e-9),
            self.limits.max_tcp_angular_speed / max(angle, 1e-9),
        )
        lim_a = min(
            self.limits.max_tcp_acceleration / max(length, 1e-9),
            2.0 * self.limits.max_tcp_angular_speed / max(angle, 1e-9),
        )
        lim_j = min(
            self.limits.max_tcp_jerk / max(length, 1e-9),
            20.0 * self.limits.max_tcp_angular_speed / max(angle, 1e-9),
        )
        traj = _ruckig_offline(
            np.zeros(1), np.ones(1), np.array([lim_v]), np.array([lim_a]), np.array([lim_j])
        )
        mid = s_knots[1:] - 0.5 / n_knots  # where each segment's dq/ds applies
        dq_ds_knots = np.diff(q_knots, axis=0) * n_knots
        scale = self.speed_scale
        for _ in range(self.max_replans):
            t, sp, sv, _ = _sample_ruckig(traj, self.dt, scale)
            sp, sv = np.clip(sp[:, 0], 0.0, 1.0), sv[:, 0]
            q = np.stack([np.interp(sp, s_knots, q_knots[:, j]) for j in range(6)], axis=1)
            dq_ds = np.stack([np.interp(sp, mid, dq_ds_knots[:, j]) for j in range(6)], axis=1)
            qd = dq_ds * sv[:, None]
            qdd = np.gradient(qd, t, axis=0)
            ratio = max(
                float(np.max(np.abs(qd) / self.v)),
                float(np.sqrt(np.max(np.abs(qdd) / self.a))),
                self._tcp_speed(q, t) / self.limits.max_tcp_speed,
            )
            if ratio <= 0.999:
                return self.check(JointTrajectory(t, q, qd, qdd, "linear"), into_contact)
            scale *= 0.97 / ratio
        raise PlanningError("could not time the linear move within the joint limits")

    def linear_offset(
        self, q0: np.ndarray, offset: np.ndarray, in_tool: bool = False
    ) -> JointTrajectory:
        """Straight move by ``offset`` (m) in the base frame, or along the TCP's own axes."""
        T0 = self.kin.fk(np.asarray(q0, float))
        T1 = T0.copy()
        T1[:3, 3] += (T0[:3, :3] @ np.asarray(offset)) if in_tool else np.asarray(offset)
        return self.linear_move(q0, T1)

    # --- stopping ---------------------------------------------------------------------
    def stop_from(
        self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray | None = None
    ) -> JointTrajectory:
        """Decelerate to rest within the acceleration and jerk limits (not scaled down),
        each joint as fast as it can (not synchronised): the shortest stop, and the one
        the gate checks a servo sample's stop with (:meth:`SafetyGate.stop_trajectory`)."""
        return JointTrajectory.from_ruckig(self.gate.stop_trajectory(q, qd, qdd), self.dt)


class OnlineServo:
    """Per-cycle ruckig toward a target that may change every cycle (servoing).

    ``step(target_q)`` returns the next (q, qd, qdd) one control period later, always
    within the velocity, acceleration and jerk limits, whatever the target does. Ruckig
    knows joint limits only, so the joint speed limit is scaled down where heading for
    the target at full joint speed could move the TCP faster than ``tcp_speed_margin``
    of its limit, and each cycle the joints brake where the TCP could pass that margin
    (a bound from the joints' lever arms, so joints that cancel each other's motion and
    then brake apart cannot push it over; the gate refuses a sample over the limit).
    """

    tcp_speed_margin = 0.8  # of the TCP speed limit, what the servo aims to stay under
    rescale_every = 10  # cycles between speed scales for one target (it varies slowly)
    arms_every = 5  # cycles between the joints' lever arms (within the margin meanwhile)

    def __init__(self, planner: MotionPlanner, q: np.ndarray, dt: float | None = None) -> None:
        self.dt = dt or planner.dt
        self.planner = planner
        self.otg = Ruckig(6, self.dt)
        self.inp = InputParameter(6)
        self.out = OutputParameter(6)
        v, a, j = planner._online_limits()
        self._v = np.asarray(v, float)
        self._v_cruise = self._v.copy()
        self._j = np.asarray(j, float)
        self._arms: np.ndarray | None = None
        self._cycle = 0
        self._scaled_for: np.ndarray | None = None
        self.inp.max_velocity, self.inp.max_acceleration, self.inp.max_jerk = (
            list(map(float, v)),
            list(map(float, a)),
            list(map(float, j)),
        )
        self.reset(q)

    def reset(self, q: np.ndarray, qd: np.ndarray | None = None) -> None:
        self.inp.current_position = list(map(float, q))
        self.inp.current_velocity = list(map(float, qd)) if qd is not None else [0.0] * 6
        self.inp.current_acceleration = [0.0] * 6

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (
            np.array(self.inp.current_position),
            np.array(self.inp.current_velocity),
            np.array(self.inp.current_acceleration),
        )

    def speed_scale_for(self, q: np.ndarray, target: np.ndarray) -> float:
        """The joint speed scale in (0, 1] that keeps the TCP under the margin on the way
        from ``q`` to ``target`` (rad): time-synchronised joints cruise with velocities
        in proportion to their distances, the slowest at its limit, and the TCP speed is
        bounded by their speeds weighted with the joints' lever arms (whatever the joints
        do together, braking one before another included)."""
        d = target - q
        cruise_time = float(np.max(np.abs(d) / self._v))
        if cruise_time < 1e-9:
            return 1.0
        bound = float(self.planner.kin.tcp_lever_arms(q) @ np.abs(d / cruise_time))
        allowed = self.tcp_speed_margin * self.planner.limits.max_tcp_speed
        return 1.0 if bound <= allowed else allowed / bound

    def _brake_if_fast(self, v_max: np.ndarray) -> np.ndarray:
        """The joint speed limits for this cycle: ``v_max``, or lower where the TCP speed
        bound (lever arms times joint speeds) would pass the margin. With jerk limits an
        acceleration takes time to reverse, the joints speeding up by ``qdd^2 / (2 j)``
        first: the bound is judged at that peak. Braking any joint lowers the bound, so
        the joints may brake each at its own pace (as ruckig does) and the TCP still
        stays under it."""
        q, qd, qdd = (np.asarray(x, float) for x in self.state)
        growing = np.sign(qdd) == np.sign(qd)
        v_peak = np.abs(qd) + np.where(growing, qdd**2 / (2.0 * self._j), 0.0)
        if self._arms is None or self._cycle % self.arms_every == 0:
            self._arms = self.planner.kin.tcp_lever_arms(q)  # they change slowly with q
        bound = float(self._arms @ v_peak)
        allowed = self.tcp_speed_margin * self.planner.limits.max_tcp_speed
        if bound <= allowed:
            return v_max
        return np.minimum(v_max, np.maximum(np.abs(qd) * (allowed / bound), 1e-3))

    def step(self, target_q: np.ndarray, target_qd: np.ndarray | None = None):
        """The next sample toward ``target_q`` (six finite joints, else
        :class:`SafetyViolation`; clipped to the joint range)."""
        gate = self.planner.gate
        target = np.clip(gate.check_target(target_q), gate.kin.joint_min, gate.kin.joint_max)
        if target_qd is not None and not np.all(np.isfinite(target_qd)):
            raise SafetyViolation.non_finite("servo target velocity", 0.0)
        self._cycle += 1
        if self._cycle >= self.rescale_every or not np.array_equal(target, self._scaled_for):
            q = np.asarray(self.inp.current_position, float)
            self._v_cruise = self._v * self.speed_scale_for(q, target)
            self._cycle, self._scaled_for = 0, target
        self.inp.max_velocity = list(map(float, self._brake_if_fast(self._v_cruise)))
        self.inp.target_position = list(map(float, target))
        self.inp.target_velocity = (
            list(map(float, target_qd)) if target_qd is not None else [0.0] * 6
        )
        result = _robust(lambda: self.otg.update(self.inp, self.out), self.inp)
        if result not in (Result.Working, Result.Finished):
            raise PlanningError(f"online ruckig failed: {result}")
        self.out.pass_to_input(self.inp)
        return self.state


__all__ = ["JointTrajectory", "MotionPlanner", "OnlineServo", "PlanningError", "SafetyViolation"]
