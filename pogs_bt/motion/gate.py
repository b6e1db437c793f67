"""The one safety gate every command to an arm passes, in the driver, as it is sent.

Planned moves, straight lines, guarded moves, streamed stops and each online servo
sample go through :class:`SafetyGate` in the robot driver itself (the simulator's
:class:`~pogs_bt.motion.robot.SimRobot` and the UR's
:class:`~pogs_bt.motion.ur_rtde_driver.URRobot` alike), after every planner and
behaviour, so no mission, override or NaN reaches the arm unchecked. The gate holds
its own copies of the limits and joint range, validated against the arm's
:class:`~pogs_bt.motion.safety.HardwareEnvelope` when it is made.

Positions are what a controller is sent, so the joint and TCP speeds are checked from
the steps between the positions sent as well as from the velocities declared beside
them. A servo sample is checked on its own (joint range, speeds, acceleration, TCP
speed, workspace box, table keep-out for the TCP, the finger tips and a held object)
and with the stop that would follow it: a sample is refused while stopping from it
(:meth:`SafetyGate.stop_trajectory`, each joint at its acceleration and jerk limits,
from the acceleration it has) would carry the arm out of the joint range or the box or
into the keep-out, so the stop that follows a refusal ends outside them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from pydantic import ValidationError
from ruckig import (
    ControlInterface,
    InputParameter,
    Result,
    Ruckig,
    RuckigError,
    Synchronization,
    Trajectory,
)

from pogs_bt.errors import PogsError
from pogs_bt.motion.kinematics import URKinematics
from pogs_bt.motion.safety import (
    Found,
    HardwareEnvelope,
    Payload,
    SafetyLimits,
    SafetyViolation,
    check_pose,
    check_trajectory,
    limit_places,
    limit_rates,
    limit_steps,
    raise_earliest,
)

# where along a stop (fractions of its duration) the servo check looks at the arm
STOP_FRACTIONS = (0.5, 1.0)


class UnsafeLimits(PogsError):
    """Limits that would not hold: non-finite, out of order or beyond the arm's own."""


class SafetyGate:
    """Checks every command before it leaves the process; raises :class:`SafetyViolation`.

    ``kin`` gives forward kinematics and a joint range (intersected with the limits' own
    and the arm's), ``finger_half_width`` (m) places the finger tips, ``payload`` is what
    the gripper holds (shared with the planners, so a grasp changes what is checked)."""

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
        lo, hi = np.array(kin.joint_min, float), np.array(kin.joint_max, float)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise UnsafeLimits(f"joint range {lo.tolist()}..{hi.tolist()} rad is not finite")
        own_lo, own_hi = limits.joint_bounds(envelope.joint_min, envelope.joint_max)
        lo, hi = np.maximum(lo, own_lo), np.minimum(hi, own_hi)
        if not np.all(lo < hi):
            raise UnsafeLimits(
                f"joint range {lo.round(3).tolist()}..{hi.round(3).tolist()} rad is empty"
            )
        if not np.isfinite(finger_half_width) or not 0.0 <= finger_half_width < 0.2:
            raise UnsafeLimits(f"finger half width {finger_half_width} m is not plausible")
        self.kin = dataclasses.replace(kin, joint_min=lo, joint_max=hi)
        self.limits = limits
        self.finger_half_width = float(finger_half_width)
        self.payload = payload if payload is not None else Payload()
        self._stop = _StopPlanner(
            np.asarray(limits.max_joint_velocity, float),
            np.asarray(limits.max_joint_acceleration, float),
            np.asarray(limits.max_joint_jerk, float),
        )

    @property
    def stop_deceleration(self) -> float:
        """rad/s^2: the deceleration the UR's own stop is asked for, every joint: the
        least of the joints' acceleration limits (no gentler than the stop checked)."""
        return float(np.min(self.limits.max_joint_acceleration))

    # --- where the arm may be ------------------------------------------------------------
    def check_pose(self, q: np.ndarray) -> None:
        """A configuration the arm may stand at (see :func:`check_pose`)."""
        check_pose(q, self.kin, self.limits, self.finger_half_width, self.payload)

    def check_start(self, q_measured: np.ndarray, q_first: np.ndarray, dt: float) -> None:
        """A motion's first sample may follow where the arm is (``q_measured``) within one
        control period ``dt`` (s) at the joint speed limits."""
        gap = np.abs(np.asarray(q_first, float) - np.asarray(q_measured, float))
        bound = np.asarray(self.limits.max_joint_velocity) * dt
        if not np.all(np.isfinite(gap)) or np.any(gap > bound + 1e-9):
            j = int(np.argmax(gap - bound))
            raise SafetyViolation(
                f"first sample of joint {j + 1} from the arm's position",
                0.0,
                float(gap[j]),
                float(bound[j]),
                "rad",
            )

    # --- trajectories --------------------------------------------------------------------
    def check_trajectory(self, traj, into_contact: bool = False) -> None:
        """A planned, linear or guarded move, or a stream resampled for the controller."""
        check_trajectory(
            traj, self.kin, self.limits, self.finger_half_width, self.payload, into_contact
        )

    def stop_trajectory(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray | None) -> Trajectory:
        """Ruckig's stop from (q, qd, qdd): each joint to rest as fast as its acceleration
        and jerk limits let it, unsynchronised (the shortest stop): what the simulator's
        arm does after a refusal, and what the servo check looks ahead along."""
        return self._stop.plan(q, qd, qdd)

    # --- servoing ------------------------------------------------------------------------
    def check_target(self, q_target: np.ndarray) -> np.ndarray:
        """A servo target: six finite joint values (the servo then clips it to the joint
        range and follows it within the limits, each sample checked by
        :meth:`check_servo_step`)."""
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
        found: Found = []
        limit_rates(found, qd[None], qdd[None], np.array([t]), self.limits)
        raise_earliest(found)
        stop = self.stop_trajectory(q, qd, qdd)
        ahead = [stop.at_time(f * stop.duration)[0] for f in STOP_FRACTIONS]
        qs = np.vstack([q_prev, q, *ahead])
        times = np.array([t - dt, t, *(t + f * stop.duration for f in STOP_FRACTIONS)])
        T = self.kin.fk(qs)
        limit_steps(found, qs[:2], times[:2], self.limits, T[:2])
        labels = ["", "", *("stopping from the servo sample" for _ in STOP_FRACTIONS)]
        limit_places(
            found,
            qs,
            T,
            times,
            self.kin,
            self.limits,
            self.finger_half_width,
            self.payload,
            from_start=True,
            labels=labels,
        )
        raise_earliest(found)


def ruckig_retrying(call: Callable[[], Result], inp: InputParameter) -> Result:
    """Run a ruckig call; on its rare failures at exact profile boundaries (an error or
    an error result; a distance of exactly 2a^3/j^2 is one in ruckig 0.19) retry with the
    jerk limit lowered by a part in a million, three tries in all. The last try's result,
    or its :class:`ruckig.RuckigError`."""
    for attempt in range(3):
        try:
            result = call()
        except RuckigError:
            if attempt == 2:
                raise
        else:
            if result in (Result.Working, Result.Finished) or attempt == 2:
                return result
        inp.max_jerk = [j * (1.0 - 1e-6) for j in inp.max_jerk]
    raise AssertionError("unreachable")


class _StopPlanner:
    """Ruckig in velocity control to rest, kept between calls (the servo asks every cycle)."""

    def __init__(self, v: np.ndarray, a: np.ndarray, j: np.ndarray) -> None:
        self.otg = Ruckig(6)
        self.inp = InputParameter(6)
        self.inp.control_interface = ControlInterface.Velocity
        self.inp.synchronization = Synchronization.No
        self.inp.max_velocity = list(map(float, v))
        self.inp.max_acceleration = list(map(float, a))
        self.inp.max_jerk = list(map(float, j))
        self.inp.target_velocity = [0.0] * 6
        self.inp.target_acceleration = [0.0] * 6
        self._jerk = list(map(float, j))

    def plan(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray | None) -> Trajectory:
        self.inp.max_jerk = self._jerk
        self.inp.current_position = list(map(float, q))
        self.inp.current_velocity = list(map(float, qd))
        self.inp.current_acceleration = list(map(float, qdd)) if qdd is not None else [0.0] * 6
        traj = Trajectory(6)
        try:
            result = ruckig_retrying(lambda: self.otg.calculate(self.inp, traj), self.inp)
        except RuckigError:
            result = Result.Error
        if result in (Result.Working, Result.Finished):
            return traj
        raise SafetyViolation(
            "stop", 0.0, 0.0, 0.0, "", detail=f"no stop can be planned from this state ({result})"
        )


def _first_error(exc: ValidationError) -> str:
    err = exc.errors()[0]
    where = ".".join(str(p) for p in err["loc"])
    return f"{where}: {err['msg']}" if where else err["msg"]
