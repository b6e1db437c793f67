"""The robot interface and the simulated arm.

A :class:`Robot` reads its state, executes checked trajectories as cancellable
jobs, stops within its limits, streams servo targets and reports faults. Every
command passes the robot's own :class:`~pogs_bt.motion.gate.SafetyGate` as it is
sent: a trajectory before it starts, each servo sample before it is applied. The
simulator's :class:`SimRobot` integrates on the simulated clock; the real one
(:mod:`pogs_bt.motion.ur_rtde_driver`) streams to the controller.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pogs_bt.clock import SimClock
from pogs_bt.errors import PogsError
from pogs_bt.jobs import Job, JobFailed, SteppedJob
from pogs_bt.motion.gate import SafetyGate
from pogs_bt.motion.kinematics import URKinematics
from pogs_bt.motion.safety import SafetyViolation
from pogs_bt.motion.trajectory import JointTrajectory, MotionPlanner, OnlineServo, PlanningError


@dataclass(frozen=True)
class RobotState:
    t: float
    q: np.ndarray
    qd: np.ndarray
    T_base_tcp: np.ndarray
    moving: bool


class Robot(ABC):
    """What behaviours need of an arm, real or simulated."""

    kin: URKinematics
    planner: MotionPlanner
    gate: SafetyGate
    # why the last servo session ended on its own (a refused sample, a fault); raised by
    # the next servo() call, so the servoing behaviour fails with the reason
    servo_error: PogsError | None = None

    @abstractmethod
    def state(self) -> RobotState: ...

    @abstractmethod
    def execute(
        self, traj: JointTrajectory, name: str = "move", stop_at_force: float | None = None
    ) -> Job:
        """A job that runs the (already safety-checked) trajectory; cancel = stop.

        ``stop_at_force`` (N) makes it a guarded move: once the force measured at the
        TCP exceeds it, the arm decelerates to rest within its limits and the job
        succeeds early (its ``result["contact"]`` says so, ``result["q_contact"]`` is
        where the contact began). For setting an object down
        on a surface whose height is known to a centimetre or two: lowering to the
        believed height pushes an object believed 2 cm too high 2 cm into the table."""

    @abstractmethod
    def stop(self) -> None:
        """Decelerate to rest within the limits, whatever is running."""

    @abstractmethod
    def servo(self, q_target: np.ndarray) -> None:
        """Set the servo target; the arm tracks it with online ruckig every control cycle,
        each sample checked by the gate. Raises :class:`SafetyViolation` for a target that
        is not six finite joints, and the reason the previous servo session stopped on
        its own (a sample the gate refused, a fault), once."""

    @abstractmethod
    def end_servo(self) -> None: ...

    def _servo_target(self, q_target: np.ndarray) -> np.ndarray:
        """What :meth:`servo` does first on every robot: raise why the last session
        stopped on its own (once), refuse (and stop for) a target that is not six finite
        joints, and hand back the target as checked."""
        if self.servo_error is not None:
            error, self.servo_error = self.servo_error, None
            raise error
        try:
            return self.gate.check_target(q_target)
        except SafetyViolation:
            self.end_servo()
            raise

    @abstractmethod
    def faults(self) -> list[str]:
        """Conditions that forbid motion now (protective stop, e-stop, disconnected ...)."""


class TrajectoryJob(SteppedJob):
    """Completes when the robot has finished the trajectory it was given."""

    def __init__(
        self, robot: SimRobot, traj: JointTrajectory, name: str, stop_at_force: float | None
    ) -> None:
        super().__init__(name)
        self.robot = robot
        self.traj = traj
        self.token = -1
        self.stop_at_force = stop_at_force

    def start(self) -> None:
        super().start()
        self.token = self.robot._begin(self.traj, self.stop_at_force)
        self.message = f"{self.traj.kind} move, {self.traj.duration:.2f} s"

    def step(self, now: float) -> bool:
        faults = self.robot.faults()
        if faults:
            raise JobFailed("; ".join(faults))
        if self.robot._active_token != self.token:
            raise JobFailed("motion was superseded by another command")
        elapsed = now - self.robot._traj_start
        if self.traj.duration > 0:
            self.progress = min(1.0, elapsed / self.traj.duration)
        if self.robot._traj is not None:
            return False
        touched = self.robot._contact_token == self.token
        self.result = {"contact": touched}
        if touched:  # where the contact began (the arm stops a little further on)
            self.result["q_contact"] = self.robot._contact_q.copy()
        return True

    def cancel(self) -> None:
        if not self.state.done and self.robot._active_token == self.token:
            self.robot.stop()
        super().cancel()


class SimRobot(Robot):
    """A kinematic UR on the simulated clock: trajectories are followed exactly."""

    def __init__(self, kin: URKinematics, planner: MotionPlanner, clock: SimClock, q0: np.ndarray):
        self.kin = kin
        self.planner = planner
        self.gate = planner.gate
        self.clock = clock
        self.q = np.asarray(q0, float).copy()
        self.qd = np.zeros(6)
        self.qdd = np.zeros(6)  # while servoing (the stop after a refusal starts from it)
        self._traj: JointTrajectory | None = None
        self._traj_start = 0.0
        self._active_token = 0
        self._servo: OnlineServo | None = None
        self._servo_goal: np.ndarray | None = None
        self._servo_accum = 0.0
        self.injected_faults: list[str] = []
        # the force at the TCP (N), what a wrist force sensor or the UR's own estimate
        # reads; the simulated world sets it (contact of a held object with what is under
        # it). None: no sensor, and guarded moves run to their end.
        self.force_sensor: Callable[[], float] | None = None
        self._guard: float | None = None
        self._contact_token = -1
        self._contact_q = np.zeros(6)
        clock.add_stepper(self._step)

    # --- Robot --------------------------------------------------------------------------
    def state(self) -> RobotState:
        return RobotState(
            self.clock.now(),
            self.q.copy(),
            self.qd.copy(),
            self.kin.fk(self.q),
            self._traj is not None or self._servo is not None,
        )

    def execute(
        self, traj: JointTrajectory, name: str = "move", stop_at_force: float | None = None
    ) -> TrajectoryJob:
        if np.max(np.abs(traj.q[0] - self.q)) > 1e-3:
            raise JobFailed(
                f"{name}: trajectory starts {np.max(np.abs(traj.q[0] - self.q)):.3f} rad "
                "away from the current joints; plan from the current state"
            )
        # checked again as sent: a force-guarded move may be planned into contact
        self.gate.check_trajectory(traj, into_contact=stop_at_force is not None)
        self.servo_error = None
        return TrajectoryJob(self, traj, name, stop_at_force)

    def stop(self) -> None:
        servoing, self._servo = self._servo is not None, None
        if self._traj is None and not np.any(np.abs(self.qd) > 1e-9):
            return
        stop = self.planner.stop_from(self.q, self.qd, self.qdd if servoing else None)
        self.qdd = np.zeros(6)
        self._begin(stop)

    def servo(self, q_target: np.ndarray) -> None:
        target = self._servo_target(q_target)
        if self._servo is None:
            self._traj = None
            self._servo = OnlineServo(self.planner, self.q)
            self._servo.reset(self.q, self.qd)
            self._servo_accum = 0.0
            self._active_token += 1
        self._servo_goal = target

    def end_servo(self) -> None:
        if self._servo is not None:
            self.stop()

    def faults(self) -> list[str]:
        return list(self.injected_faults)

    # --- integration --------------------------------------------------------------------
    def _begin(self, traj: JointTrajectory, stop_at_force: float | None = None) -> int:
        self._servo = None
        self._traj = traj
        self._traj_start = self.clock.now()
        self._guard = stop_at_force
        self._active_token += 1
        return self._active_token

    def _step(self, t0: float, t1: float) -> None:
        if self._traj is not None:
            elapsed = t1 - self._traj_start
            self.q, self.qd = self._traj.at(elapsed)
            if elapsed >= self._traj.duration:
                self.q, self.qd = self._traj.q[-1].copy(), np.zeros(6)
                self._traj = None
            elif (
                self._guard is not None
                and self.force_sensor is not None
                and self.force_sensor() > self._guard
            ):
                # contact: the same job decelerates to rest (not superseded)
                self._guard, self._contact_token = None, self._active_token
                self._contact_q = self.q.copy()
                self._traj = self.planner.stop_from(self.q, self.qd)
                self._traj_start = t1
        elif self._servo is not None and self._servo_goal is not None:
            self._servo_accum += t1 - t0
            while self._servo is not None and self._servo_accum >= self._servo.dt - 1e-12:
                self._servo_accum -= self._servo.dt
                try:
                    q, qd, qdd = self._servo.step(self._servo_goal)
                    self.gate.check_servo_step(self.q, q, qd, qdd, self._servo.dt, t1)
                except (SafetyViolation, PlanningError) as exc:
                    # refused: the arm brakes from the last sample it was given, from the
                    # start of the period that sample would have filled
                    self.servo_error = (
                        exc if isinstance(exc, SafetyViolation) else PogsError(f"servo: {exc}")
                    )
                    dt = self._servo.dt
                    self._begin(self.planner.stop_from(self.q, self.qd, self.qdd))
                    self._traj_start = t1 - dt
                    assert self._traj is not None
                    self.q, self.qd = self._traj.at(dt)
                    self.qdd = np.zeros(6)
                    return
                self.q, self.qd, self.qdd = q, qd, qdd
