"""A robot job made of steps, each made when it starts from the robot's state then, with
candidates tried in turn (a failed step runs the candidate's recovery and moves on): how
``grasp`` and ``place`` run."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from pogs_bt.jobs import Job, JobFailed, JobState, SteppedJob
from pogs_bt.motion.safety import SafetyViolation
from pogs_bt.motion.trajectory import PlanningError

Step = tuple[str, Callable[[], Job]]


class StepsJob(SteppedJob):
    """Runs steps (each makes its sub-job when it starts, from the robot's state then).

    ``attempts`` yields step lists, one per candidate; a failed step abandons the
    candidate, runs its ``recover`` steps (open and back out) and starts the next.
    ``abandon``, asked before each next candidate, gives a reason to try none of them
    (the plan they share is wrong: the object was seen elsewhere), or None.
    """

    def __init__(
        self,
        name: str,
        attempts: list[Callable[[], list[Step]]],
        track: Any,
        recover: Callable[[], list[Step]] | None = None,
        abandon: Callable[[], str | None] | None = None,
    ) -> None:
        super().__init__(name)
        self.attempts, self.track, self.recover = attempts, track, recover
        self.abandon = abandon
        self.attempt = -1
        self.steps: list[Step] = []
        self.sub: Job | None = None
        self.failures: list[str] = []
        self.recovering = False
        self.contact = False

    def _next_attempt(self, why: str | None) -> None:
        if why:
            self.failures.append(why)
        if self.contact and self.recover is not None and not self.recovering:
            self.recovering, self.contact = True, False
            self.steps = self.recover()
            return
        self.recovering = False
        reason = self.abandon() if self.abandon is not None else None
        if reason:
            raise JobFailed(f"{self.name}: {reason}")
        self.attempt += 1
        if self.attempt >= len(self.attempts):
            tried = "; ".join(self.failures[-3:])
            raise JobFailed(f"{self.name}: all {len(self.attempts)} candidates failed ({tried})")
        try:
            self.steps = self.attempts[self.attempt]()
        except (PlanningError, SafetyViolation) as exc:
            self._next_attempt(f"candidate {self.attempt + 1}: {exc}")

    def step(self, now: float) -> bool:
        if self.attempt < 0:
            self._next_attempt(None)
        while True:
            if self.sub is None:
                if not self.steps:
                    if self.recovering:
                        self._next_attempt(None)
                        continue
                    self.result = {"attempt": self.attempt, "failures": self.failures}
                    return True
                label, make = self.steps.pop(0)
                self.message = f"candidate {self.attempt + 1}: {label}"
                try:
                    self.sub = make()
                except (PlanningError, SafetyViolation, JobFailed) as exc:
                    self.sub = None
                    self._next_attempt(f"candidate {self.attempt + 1} {label}: {exc}")
                    continue
                if self.track is not None:
                    self.track.add(self.sub)
                self.sub.start()
            state = self.sub.poll_at(now) if isinstance(self.sub, SteppedJob) else self.sub.poll()
            if state is JobState.FAILED:
                msg = self.sub.message
                self.sub = None
                if self.recovering:  # backing out failed: stop here, the tree decides
                    raise JobFailed(f"{self.name}: recovery failed: {msg}")
                self._next_attempt(f"candidate {self.attempt + 1}: {msg}")
                continue
            if not state.done:
                return False
            self.sub = None

    def cancel(self) -> None:
        if self.sub is not None and not self.sub.state.done:
            self.sub.cancel()
        super().cancel()


class Check(SteppedJob):
    """A step that only checks something (e.g. that the gripper holds an object)."""

    def __init__(self, name: str, check: Callable[[], str | None]) -> None:
        super().__init__(name)
        self.check = check

    def step(self, now: float) -> bool:
        problem = self.check()
        if problem:
            raise JobFailed(problem)
        return True


def offset_pose(T: np.ndarray, dz_world: float = 0.0, dz_tool: float = 0.0) -> np.ndarray:
    """T moved up by ``dz_world`` and along its own approach axis (tool z) by ``dz_tool``
    (m): a pre-grasp, a lift, a place's approach."""
    out = T.copy()
    out[:3, 3] += np.array([0.0, 0.0, dz_world]) + T[:3, 2] * dz_tool
    return out
