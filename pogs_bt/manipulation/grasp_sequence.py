"""One grasp of one object, run as a job: the candidates of a :class:`GraspPlan` tried in
turn, with the wrist camera's look before the first close.

Each candidate: open, (the look), move to the pre-grasp, approach in a straight line,
close, check the gripper holds something, lift; a failed step opens and backs out and
the next candidate starts. The look corrects the object's pose from the wrist camera:
within ``max_correction`` / ``max_turn_deg`` of the grasp it was planned for, the grasps
move with it (or are planned again on what it saw); beyond, the grasps are planned
there and the camera looks again from above the new place (``relooks`` times) before
the grasp ends so that a retry plans on it. :class:`GraspState` is everything the
sequence learns on the way; the ``grasp`` behaviour reads it to record and refute.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pogs_bt.geometry import pose_error
from pogs_bt.jobs import Job, JobFailed
from pogs_bt.manipulation.grasping import GraspPlan, GraspPlanner, grasp_shift, same_grip_nearest
from pogs_bt.manipulation.steps import Check, Step, StepsJob, offset_pose


@dataclass(frozen=True)
class SequenceSettings:
    """How a grasp moves and when it gives up: pre-grasp and lift distances (m), the look's
    camera-to-object distance (m), the largest correction a grasp may be moved by (m,
    deg), closes on air before the rest of the plan is abandoned, looks again, and
    whether the grasps are planned again on a look's pose."""

    pre_grasp: float
    lift: float
    look_distance: float
    max_correction: float
    max_turn_deg: float
    max_empty_closes: int
    relooks: int
    replan_after_look: bool


@dataclass
class GraspState:
    """What one grasp has learnt: the pose its grasps are aimed at (``planned_on``, the
    object's ``T_world_obj``), the chosen grasps (grasp, ``T_world_tcp``), the look's
    ``correction`` of the object (world frame) and whether it was taken, and why the rest
    of the plan is not worth trying (closes on air, a look that missed or saw it far)."""

    planned_on: np.ndarray
    chosen: list[tuple[Any, np.ndarray]]
    relooks_left: int
    correction: np.ndarray = field(default_factory=lambda: np.eye(4))
    empty_closes: int = 0
    look_missed: bool = False  # the look did not find the object where it was tracked
    replan: str | None = None  # the look found it away from the grasps' plan
    look_grip: np.ndarray | None = None  # the TCP pose planned when the look ran
    looked: bool = False
    look_used: bool = False  # the look's pose was taken (the grasps moved or replanned)

    def grip(self, k: int) -> np.ndarray:
        """Candidate ``k``'s TCP pose now: as planned, moved with the look's correction
        (the fingers turned half round where that turns the wrist less)."""
        planned = self.chosen[k][1]
        return same_grip_nearest(self.correction @ planned, planned)

    @property
    def look_corrected(self) -> bool:
        """Was the wrist look's pose taken (the grasps moved with it or planned on it)?"""
        return self.looked and self.look_used

    def aimed_at(self) -> np.ndarray:
        """The object pose the grasps are aimed at now (as planned, moved by the look)."""
        return self.correction @ self.planned_on

    def abandon(self, max_empty_closes: int) -> str | None:
        """Why no candidate planned on this pose is worth trying now, or None."""
        if self.look_missed:
            return "the wrist camera did not see it there"
        if self.empty_closes >= max_empty_closes:
            return f"{self.empty_closes} candidates closed on air: the pose is off"
        return self.replan


@dataclass
class GraspHooks:
    """What the sequence asks of the behaviour around it: open the gripper (a job; the
    payload is dropped), note the object held with the TCP at ``T_world_tcp``, tell the
    tracker the object is not where it was aimed at, record a domain event, and a seed
    for each plan."""

    open_gripper: Callable[[], Job]
    record_held: Callable[[np.ndarray], None]
    refute: Callable[[str], None]
    emit: Callable[..., Any]
    seed: Callable[[], int]


def settings_of(kind: type[Any], params: Any) -> Any:
    """A settings dataclass filled from the attributes of the same names on ``params``
    (a behaviour's parameters)."""
    return kind(**{f.name: getattr(params, f.name) for f in dataclasses.fields(kind)})


@dataclass
class WristLook:
    """The look's link to tracking: ``start(finished)`` makes the job that looks for the
    object in the wrist camera's frame and calls ``finished(found, searched)``;
    ``seen()`` is the object's pose ``T_world_obj`` it left."""

    start: Callable[[Callable[[bool, bool], None]], Job]
    seen: Callable[[], np.ndarray]


class GraspSequence:
    """The job of one grasp (see the module docstring)."""

    def __init__(
        self,
        name: str,
        planned_on: np.ndarray,
        plan: GraspPlan,
        planner: GraspPlanner,
        settings: SequenceSettings,
        robot: Any,
        gripper: Any,
        arm: Any,
        jobs: Any,
        hooks: GraspHooks,
        wrist: WristLook | None,
    ) -> None:
        self.name, self.plan, self.planner, self.settings = name, plan, planner, settings
        self.robot, self.gripper, self.arm, self.jobs = robot, gripper, arm, jobs
        self.hooks, self.wrist = hooks, wrist
        self.state = GraspState(planned_on.copy(), plan.chosen, settings.relooks)
        self.job: StepsJob | None = None
        self.attempts: list[Callable[[], list[Step]]] = []

    def start(self) -> Job:
        """The job: the candidates, or only a look where none is there to try."""
        look_q = self.look_joints(self.plan.surface.centre) if self.wrist is not None else None
        self._look_q = look_q
        if not self.plan.grasps:
            return self._look_before_giving_up(look_q, f"no antipodal grasp found on {self.name}")
        if not self.plan.chosen:
            return self._look_before_giving_up(
                look_q, f"none of {len(self.plan.grasps)} grasps on {self.name} is reachable"
            )
        self.attempts = [
            functools.partial(self._candidate, k) for k in range(len(self.state.chosen))
        ]
        # the look's replan changes the attempts in place
        self.job = StepsJob(
            f"grasp {self.name}", self.attempts, self.jobs, self._recover, abandon=self._abandon
        )
        return self.job

    # --- the steps -----------------------------------------------------------------------
    def _candidate(self, k: int) -> list[Step]:
        """Candidate ``k``'s steps (its grasp read when each step starts: a look may move
        or replan it)."""
        robot, arm, s, state = self.robot, self.arm, self.settings, self.state
        looking: list[Step] = []
        if self.wrist is not None and self._look_q is not None and not state.looked:
            state.looked = True
            state.look_grip = state.chosen[k][1]
            looking = self._look_steps(self._look_q)
        return [
            ("open", self.hooks.open_gripper),
            *looking,
            ("seen", lambda: Check("seen", self._abandon)),
            (
                "to pre-grasp",
                lambda: robot.execute(
                    arm.pose_move(
                        robot.state().q, offset_pose(state.grip(k), dz_tool=-s.pre_grasp)
                    ),
                    "pre-grasp",
                ),
            ),
            (
                "approach",
                lambda: robot.execute(arm.linear_move(robot.state().q, state.grip(k)), "approach"),
            ),
            ("close", self._close),
            ("check hold", lambda: Check("check hold", lambda: self._holding(k))),
            (
                "lift",
                lambda: robot.execute(
                    arm.linear_move(robot.state().q, offset_pose(state.grip(k), dz_world=s.lift)),
                    "lift",
                ),
            ),
        ]

    def _close(self) -> Job:
        if self.job is not None:
            self.job.contact = True  # a failure from here on opens and backs out first
        return self.gripper.close()

    def _holding(self, k: int) -> str | None:
        if not self.gripper.object_detected():
            self.state.empty_closes += 1
            return f"gripper closed to {self.gripper.width() * 1000:.0f} mm: nothing held"
        self.hooks.record_held(self.state.grip(k))
        return None

    def _recover(self) -> list[Step]:
        robot, arm = self.robot, self.arm
        return [
            ("open", self.hooks.open_gripper),
            (
                "back out",
                lambda: robot.execute(
                    arm.linear_move(
                        robot.state().q, offset_pose(robot.kin.fk(robot.state().q), dz_world=0.08)
                    ),
                    "back out",
                ),
            ),
        ]

    def _abandon(self) -> str | None:
        return self.state.abandon(self.settings.max_empty_closes)

    # --- the look ------------------------------------------------------------------------
    def look_joints(self, centre: np.ndarray) -> np.ndarray | None:
        """Joints putting the wrist camera ``look_distance`` above ``centre`` (see
        :func:`~pogs_bt.perception.scan_plan.look_down_joints`), or None: no look then."""
        from pogs_bt.perception.scan_plan import look_down_joints

        robot = self.robot
        return look_down_joints(
            robot.kin,
            robot.state().q,
            robot.planner.limits,
            robot.planner.finger_half_width,
            centre,
            self.settings.look_distance,
        )

    def _look_steps(self, look_q: np.ndarray, label: str = "") -> list[Step]:
        """The arm to the look's joints, then the look."""
        robot, arm = self.robot, self.arm
        assert self.wrist is not None
        wrist = self.wrist
        return [
            (
                f"to look{label}",
                lambda: robot.execute(arm.joint_move(robot.state().q, look_q), "look"),
            ),
            (f"look{label}", lambda: wrist.start(self._looked)),
        ]

    def _looked(self, found: bool, searched: bool) -> None:
        """The look's result: take its correction, plan again on it, look again, or end
        the plan (see the module docstring); a ``grasp_look`` event either way."""
        s, state, name = self.settings, self.state, self.name
        if not found:
            state.look_missed = True
            self.hooks.emit("grasp_look", object=name, found=False)
            return
        assert self.wrist is not None
        seen = self.wrist.seen()
        D = seen @ np.linalg.inv(state.planned_on)
        # judged by the grasp it moves, not the object: the fingers are the same turned
        # half round about the approach (an object seen half turned about a grasp at its
        # middle is grasped as planned); a look before giving up has no grasp: the object
        # itself is compared
        if state.look_grip is not None:
            moved, turned = grasp_shift(D, state.look_grip)
        else:
            moved, turn = pose_error(seen, state.planned_on)
            moved, turned = float(moved), float(np.degrees(turn))
        ok = moved <= s.max_correction and turned <= s.max_turn_deg
        replanned = relooked = False
        if ok:
            state.correction, state.look_used = D, True
            if s.replan_after_look and state.look_grip is not None:
                replanned = self._replan_on(seen) is not None
        elif state.relooks_left > 0 and state.look_grip is not None:
            relooked = replanned = self._look_again(seen)
        if not ok and not relooked:
            state.replan = (
                f"the wrist camera saw {name} {100 * moved:.1f} cm and {turned:.0f} deg "
                "from where the grasps were planned: a retry plans on that"
            )
        self.hooks.emit(
            "grasp_look",
            attach={"T_world_obj": seen},
            object=name,
            found=True,
            searched=searched,
            moved_m=round(moved, 4),
            turned_deg=round(turned, 1),
            used=ok,
            replanned=replanned,
            relooked=relooked,
        )

    def _replan_on(self, seen: np.ndarray) -> np.ndarray | None:
        """Plan the grasps again on the pose the look saw (the candidates not yet tried,
        the one under way included, are replaced): the sampler's choices (top-down, level
        slices) depend on how the estimate stands. Returns the new plan's centre, or None
        where no reachable grasp is found there (the plan before is kept, moved with the
        correction)."""
        plan = self.planner.plan(seen, self.hooks.seed())
        if not plan.chosen:
            return None
        state = self.state
        # the candidate under way reads its grasp by index: the new plan starts there
        done = max(self.job.attempt if self.job is not None else 0, 0)
        state.chosen = state.chosen[:done] + plan.chosen
        self.attempts[:] = [functools.partial(self._candidate, k) for k in range(len(state.chosen))]
        state.planned_on, state.correction = seen.copy(), np.eye(4)
        return plan.surface.centre

    def _look_again(self, seen: np.ndarray) -> bool:
        """The look saw the object beyond what a grasp may be moved by: plan on what it
        saw and look again from above that place before any close (put at the head of
        the candidate under way). False where no grasp or no look pose is found there."""
        job = self.job
        if job is None or self.wrist is None:
            return False
        centre = self._replan_on(seen)
        if centre is None:
            return False
        q = self.look_joints(centre)
        if q is None:
            return False
        self.state.relooks_left -= 1
        self.state.look_grip = self.state.chosen[max(job.attempt, 0)][1]
        job.steps[:0] = self._look_steps(q, " again")
        return True

    def _look_before_giving_up(self, look_q: np.ndarray | None, why: str) -> Job:
        """No grasp on the object as tracked: often the estimate, not the object. The
        wrist camera looks first: not seen there, the pose is refuted and the retry
        searches; seen elsewhere, the retry plans on that; seen there, the object is
        where it is and cannot be grasped so."""
        if self.wrist is None or look_q is None:
            self.hooks.refute(why)
            raise JobFailed(f"{why}: its estimate is refuted, a retry searches")
        self.state.looked = True

        def steps() -> list[Step]:
            return [
                *self._look_steps(look_q),
                ("seen", lambda: Check("seen", lambda: self._abandon() or why)),
            ]

        self.job = StepsJob(f"look at {self.name}", [steps], self.jobs, abandon=self._abandon)
        return self.job
