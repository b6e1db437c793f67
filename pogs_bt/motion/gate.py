"""The one safety gate every command to an arm passes, in the driver, as it is sent.

Planned moves, straight lines, guarded moves, streamed stops and each online servo
sample go through :class:`SafetyGate` in the robot driver itself (the simulator's
:class:`~pogs_bt.motion.robot.SimRobot` and the UR's
:class:`~pogs_bt.motion.ur_rtde_driver.URRobot` alike), after every planner and
behaviour, so no mission, override or NaN reaches the arm unchecked. The gate holds
its own copies of the limits and joint range, validated against the arm's
:class:`~pogs_bt.motion.safety.HardwareEnvelope` when it is made.

A servo sample is checked on its own (joint range, speed, acceleration, TCP speed,
workspace box, table keep-out for the TCP, the finger tips and a held object) and
with the arm's braking distance ahead of it: a sample is refused while stopping from
it would carry the arm into the keep-out, so the stop that follows a refusal ends
outside it.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydantic import ValidationError

from pogs_bt.errors import PogsError
from pogs_bt.motion.kinematics import URKinematics
from pogs_bt.motion.safety import (
    HardwareEnvelope,
    Payload,
    SafetyLimits,
    SafetyViolation,
    check_pose,
    check_trajectory,
    keepout_heights,
    payload_low,
)

# fractions of the braking distance checked ahead of a servo sample
BRAKING_FRACTIONS = (0.5, 1.0)


class UnsafeLimits(PogsError):
    """Limits that would not hold: non-finite, out of order or beyond the arm's own."""


class SafetyGate:
    """Checks every command before it leaves the process; raises :class:`SafetyViolation`.

    ``kin`` gives forward kinematics and the planning joint range (already within the
    arm's), ``finger_half_width`` (m) places the finger tips, ``payload`` is what the
    gripper holds (shared with the planners, so a grasp changes what is checked)."""

    def __init__(
        self,
        kin: URKinematics,
        limits: SafetyLimits,
        finger_half_width: float,
        payload: Payload | None = None,
    ) -> None:
        try:  # a model_copy(update=...) skips validation: validate what is held here
            limits = SafetyLimits.model_validate(limits.model_dump())
        except ValidationError as exc:
            raise UnsafeLimits(f"safety limits rejected: {_first_error(exc)}") from None
        envelope = HardwareEnvelope.of(kin.model)
        problems = envelope.problems(limits)
        if problems:
            name, why = problems[0]
            raise UnsafeLimits(f"safety limits rejected: {name}: {why}")
        lo = np.array(kin.joint_min, float)
        hi = np.array(kin.joint_max, float)
        if not (
            np.all(np.isfinite(lo))
            and np.all(np.isfinite(hi))
            and np.all(lo >= envelope.joint_min - 1e-12)
            and np.all(hi <= envelope.joint_max + 1e-12)
            and np.all(lo < hi)
        ):
            raise UnsafeLimits(
                f"joint range {lo.round(3).tolist()}..{hi.round(3).tolist()} rad is not inside "
                f"the {kin.model.name}'s own"
            )
        if not 0.0 <= finger_half_width < 0.2 or not np.isfinite(finger_half_width):
            raise UnsafeLimits(f"finger half width {finger_half_width} m is not plausible")
        self.kin = dataclasses.replace(kin, joint_min=lo, joint_max=hi)
        self.limits = limits
        self.finger_half_width = float(finger_half_width)
        self.payload = payload if payload is not None else Payload()
        self._v = np.asarray(limits.max_joint_velocity, float)
        self._a = np.asarray(limits.max_joint_acceleration, float)
        self._j = np.asarray(limits.max_joint_jerk, float)
        self._tol = 1.0 + limits.tolerance
        self._floor = limits.table_z + limits.table_clearance
        self._held_floor = limits.table_z + limits.payload_clearance
        self._wmin = np.asarray(limits.workspace_min, float)
        self._wmax = np.asarray(limits.workspace_max, float)

    # --- trajectories --------------------------------------------------------------------
    def check_trajectory(self, traj, into_contact: bool = False) -> None:
        """A planned, linear or guarded move, or a stream resampled for the controller."""
        check_trajectory(
            traj, self.kin, self.limits, self.finger_half_width, self.payload, into_contact
        )

    def check_pose(self, q: np.ndarray) -> None:
        """A configuration the arm may stand at (see :func:`check_pose`)."""
        check_pose(q, self.kin, self.limits, self.finger_half_width, self.payload)

    # --- servoing ------------------------------------------------------------------------
    def check_target(self, q_target: np.ndarray) -> np.ndarray:
        """A servo target: six finite joint values (it is clipped to the joint range and
        then followed within the limits, each sample checked by :meth:`check_servo_step`)."""
        q = np.asarray(q_target, dtype=float).reshape(-1)
        if q.shape != (6,):
            raise SafetyViolation(
                "servo target",
                0.0,
                0.0,
                0.0,
                "",
                detail=f"a servo target needs 6 joints, got {q.size}",
            )
        if not np.all(np.isfinite(q)):
            raise SafetyViolation.non_finite("servo target", 0.0)
        return q

    @property
    def stop_deceleration(self) -> float:
        """rad/s^2: the deceleration a stop is assumed (and, on the UR, asked) to brake at,
        every joint: the least of the joints' acceleration limits."""
        return float(np.min(self._a))

    def braking_distance(self, qd: np.ndarray) -> tuple[np.ndarray, float]:
        """Per-joint displacement (rad, signed) and time (s) to brake from ``qd`` at
        :attr:`stop_deceleration` with the jerk limits, each joint on its own. The
        simulator's stop brakes each joint at its own limit, no less; the UR's stop
        is asked for this deceleration."""
        a = self.stop_deceleration
        speed = np.abs(qd)
        d = speed * (speed / (2.0 * a) + a / (2.0 * self._j))
        t = float(np.max(speed / a + a / self._j)) if np.any(speed > 0) else 0.0
        return np.sign(qd) * d, t

    def check_servo_step(
        self,
        q_prev: np.ndarray,
        q: np.ndarray,
        qd: np.ndarray,
        qdd: np.ndarray,
        dt: float,
        t: float = 0.0,
    ) -> None:
        """One online sample ``q`` (rad), with its velocity and acceleration, ``dt`` (s)
        after the last sample sent, ``q_prev``; ``t`` is when, for the message."""
        for name, arr in (("joints", q), ("joint velocity", qd), ("joint acceleration", qdd)):
            if not np.all(np.isfinite(arr)):
                raise SafetyViolation.non_finite(f"servo sample {name}", t)
        over = np.abs(qd) > self._v * self._tol + 1e-9
        if over.any():
            j = int(np.argmax(over))
            raise SafetyViolation(
                f"joint velocity of joint {j + 1}", t, abs(qd[j]), self._v[j], "rad/s"
            )
        over = np.abs(qdd) > self._a * self._tol + 1e-9
        if over.any():
            j = int(np.argmax(over))
            raise SafetyViolation(
                f"joint acceleration of joint {j + 1}", t, abs(qdd[j]), self._a[j], "rad/s^2"
            )
        brake, t_brake = self.braking_distance(qd)
        qs = np.stack([q_prev, q, *(q + f * brake for f in BRAKING_FRACTIONS)])
        lo, hi = self.kin.joint_min, self.kin.joint_max
        for k, when in ((1, "at"), (len(qs) - 1, "braking from")):
            out = (qs[k] < lo - 1e-9) | (qs[k] > hi + 1e-9)
            if out.any():
                j = int(np.argmax(out))
                bound = lo[j] if qs[k, j] < lo[j] else hi[j]
                raise SafetyViolation(
                    f"position of joint {j + 1} ({when} the servo sample)",
                    t,
                    qs[k, j],
                    bound,
                    "rad",
                )
        T = self.kin.fk(qs)
        p = T[:, :3, 3]
        speed = float(np.linalg.norm(p[1] - p[0])) / max(dt, 1e-9)
        if speed > self.limits.max_tcp_speed * self._tol + 1e-9:
            raise SafetyViolation("TCP speed", t, speed, self.limits.max_tcp_speed, "m/s")
        ahead = p[1:]
        outside = (ahead < self._wmin - 1e-9) | (ahead > self._wmax + 1e-9)
        if outside.any():
            k, axis = np.argwhere(outside)[0]
            bound = self._wmin[axis] if ahead[k, axis] < self._wmin[axis] else self._wmax[axis]
            raise SafetyViolation(
                f"TCP {'xyz'[axis]} (workspace box{', braking' if k else ''})",
                t + (t_brake if k else 0.0),
                ahead[k, axis],
                bound,
                "m",
            )
        heights = keepout_heights(T, self.finger_half_width)
        checks = [(name, z, self._floor) for name, z in heights]
        if self.payload:
            name = f"held {self.payload.name or 'object'}"
            checks.append((name, payload_low(T, self.payload), self._held_floor))
        for name, z, floor in checks:
            # from inside the keep-out band the arm may back out, never go deeper
            allowed = min(floor, float(z[0]))
            low = z[1:] < allowed - 1e-9
            if low.any():
                k = int(np.argmax(low))
                raise SafetyViolation(
                    f"{name} height (table keep-out plane{', braking' if k else ''})",
                    t + (t_brake if k else 0.0),
                    z[1 + k],
                    floor,
                    "m",
                )


def _first_error(exc: ValidationError) -> str:
    err = exc.errors()[0]
    where = ".".join(str(p) for p in err["loc"])
    return f"{where}: {err['msg']}" if where else err["msg"]
