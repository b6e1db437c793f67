"""Motion behaviours: move_joints, move_to_pose, gripper, stop.

All are long-running: planning happens in ``initialise`` (fast, microseconds to a
few milliseconds), the motion runs as the robot's job, and halting the behaviour
stops the arm within its limits.
"""

from __future__ import annotations

from abc import abstractmethod
from typing import Any, Literal

import numpy as np
from py_trees.common import Status
from pydantic import Field

from pogs_bt.behaviors.base import JobBehaviour, NodeParams, OutputKey, PogsBehaviour
from pogs_bt.jobs import Job, JobFailed, JobState, SteppedJob
from pogs_bt.motion.config import pose_matrix
from pogs_bt.motion.safety import SafetyViolation
from pogs_bt.motion.trajectory import JointTrajectory, MotionPlanner, PlanningError
from pogs_bt.plugins import behavior


class _FailedJob(SteppedJob):
    """A job that fails at its first poll: planning failures end the behaviour cleanly."""

    def __init__(self, name: str, message: str) -> None:
        super().__init__(name)
        self.message = message

    def step(self, now: float) -> bool:
        raise JobFailed(self.message)


class _MotionBehaviour(JobBehaviour):
    def _planner(self, speed_scale: float | None) -> MotionPlanner:
        planner: MotionPlanner = self.rt.service("robot").planner
        return planner.scaled(speed_scale) if speed_scale else planner

    @abstractmethod
    def plan(self) -> JointTrajectory:
        """The checked trajectory for this activation; PlanningError when there is none."""

    def make_job(self) -> Job:
        robot = self.rt.service("robot")
        faults = robot.faults()
        if faults:
            return _FailedJob(self.type_name, "; ".join(faults))
        try:
            traj = self.plan()
            job = robot.execute(traj, name=self.type_name)
        except (PlanningError, SafetyViolation, JobFailed) as exc:
            self.emit("motion_rejected", reason=str(exc))
            return _FailedJob(self.type_name, str(exc))
        self.emit(
            "motion",
            motion=traj.kind,
            duration_s=round(traj.duration, 4),
            q_start=traj.q[0],
            q_goal=traj.q[-1],
        )
        return job


@behavior
class MoveJoints(_MotionBehaviour):
    type_name = "move_joints"
    services = ("robot",)
    summary = "Joint-space move (ruckig, within limits) to a named pose or joint values."

    class Params(NodeParams):
        pose: str | list[float] = Field(description="A robot.named_poses name, or 6 joints (rad).")
        speed_scale: float | None = Field(None, gt=0, le=1, description="Override the speed scale.")

    def plan(self) -> JointTrajectory:
        p = self.params()
        robot = self.rt.service("robot")
        settings = self.rt.service("robot_settings")
        if isinstance(p.pose, str):
            if p.pose not in settings.named_poses:
                raise PlanningError(
                    f"no named pose '{p.pose}'; robot.named_poses has "
                    f"{sorted(settings.named_poses)}"
                )
            goal = settings.pose(p.pose)
        else:
            if len(p.pose) != 6:
                raise PlanningError(f"pose needs 6 joint values, got {len(p.pose)}")
            goal = np.asarray(p.pose, float)
        return self._planner(p.speed_scale).joint_move(robot.state().q, goal)


@behavior
class MoveToPose(_MotionBehaviour):
    type_name = "move_to_pose"
    services = ("robot",)
    summary = "Move the TCP to a pose (joint-space or straight line), absolute or as an offset."

    class Params(NodeParams):
        xyz: list[float] | None = Field(
            None, description="TCP position, m (or offset with relative)."
        )
        rpy: list[float] | None = Field(
            None, description="TCP roll-pitch-yaw, rad (default: keep)."
        )
        target: Any = Field(None, description="A 4x4 T_base_tcp (e.g. from the blackboard).")
        mode: Literal["joint", "linear"] = Field("linear", description="Joint-space or straight.")
        relative: bool = Field(False, description="xyz is an offset from the current TCP.")
        frame: Literal["base", "tool"] = Field("base", description="Frame of a relative offset.")
        speed_scale: float | None = Field(None, gt=0, le=1, description="Override the speed scale.")

    def plan(self) -> JointTrajectory:
        p = self.params()
        robot = self.rt.service("robot")
        planner = self._planner(p.speed_scale)
        q0 = robot.state().q
        T0 = robot.kin.fk(q0)
        if p.target is not None:
            T = np.asarray(p.target, float)
            if T.shape != (4, 4):
                raise PlanningError(f"target must be a 4x4 pose, got shape {T.shape}")
        elif p.xyz is not None:
            if len(p.xyz) != 3 or (p.rpy is not None and len(p.rpy) != 3):
                raise PlanningError("xyz and rpy take 3 values each")
            T = T0.copy()
            if p.relative:
                offset = np.asarray(p.xyz, float)
                T[:3, 3] += T0[:3, :3] @ offset if p.frame == "tool" else offset
            else:
                T[:3, 3] = p.xyz
            if p.rpy is not None:
                T[:3, :3] = pose_matrix((0, 0, 0), tuple(p.rpy))[:3, :3]
        else:
            raise PlanningError("move_to_pose needs xyz (with optional rpy) or target")
        if p.mode == "linear":
            return planner.linear_move(q0, T)
        return planner.pose_move(q0, T)


class _GripperJob(SteppedJob):
    """Wraps the gripper's own job and checks what it holds at the end."""

    def __init__(self, inner: Job, gripper: Any, expect: str) -> None:
        super().__init__(inner.name)
        self.inner, self.gripper, self.expect = inner, gripper, expect

    def start(self) -> None:
        super().start()
        self.inner.start()

    def step(self, now: float) -> bool:
        state = self.inner.poll_at(now) if isinstance(self.inner, SteppedJob) else self.inner.poll()
        if state is JobState.FAILED:
            raise JobFailed(self.inner.message)
        if not state.done:
            return False
        holding = self.gripper.object_detected()
        self.result = holding
        if self.expect == "object" and not holding:
            raise JobFailed(f"gripper closed to {self.gripper.width() * 1000:.1f} mm: nothing held")
        if self.expect == "empty" and holding:
            raise JobFailed("gripper is holding something")
        self.message = (
            "holding an object" if holding else f"width {self.gripper.width() * 1000:.1f} mm"
        )
        return True

    def cancel(self) -> None:
        self.inner.cancel()
        super().cancel()


def robot_planner(rt: Any) -> Any:
    """The robot's planner (a service, or the world's); None in a world without a robot."""
    robot = rt.services.get("robot") or getattr(rt.world, "robot", None)
    return getattr(robot, "planner", None)


def drop_payload(rt: Any) -> None:
    """The gripper opens: the safety check plans without a held object from now on."""
    planner = robot_planner(rt)
    if planner is not None:
        planner.payload.release()


@behavior
class GripperAction(JobBehaviour):
    type_name = "gripper"
    services = ("gripper",)
    summary = "Open or close the gripper; optionally require that it holds (or not) an object."

    class Params(NodeParams):
        action: Literal["open", "close"] = Field(description="open or close.")
        speed: float | None = Field(None, gt=0, description="Finger speed, m/s.")
        force: float | None = Field(None, ge=0, le=1, description="Grip force, 0..1.")
        expect: Literal["any", "object", "empty"] = Field(
            "any", description="close: fail unless an object (or nothing) is held."
        )
        holding: OutputKey = Field("gripper_holding", description="Written: whether it holds.")

    def make_job(self) -> Job:
        p = self.params()
        gripper = self.rt.service("gripper")
        if p.action == "open":  # nothing carried under the fingers any more
            drop_payload(self.rt)
        inner = (
            gripper.open(p.speed, p.force)
            if p.action == "open"
            else gripper.close(p.speed, p.force)
        )
        self.emit("gripper", action=p.action)
        return _GripperJob(inner, gripper, p.expect)

    def on_success(self, result: Any) -> Status:
        self.write("holding", bool(result))
        return Status.SUCCESS


@behavior
class Stop(PogsBehaviour):
    type_name = "stop"
    summary = "Stop the arm (decelerate within limits); succeeds once it is at rest."

    def initialise(self) -> None:
        self.rt.service("robot").stop()
        self.emit("stop")

    def update(self) -> Status:
        moving = self.rt.service("robot").state().moving
        self.feedback_message = "decelerating" if moving else "at rest"
        return Status.RUNNING if moving else Status.SUCCESS
