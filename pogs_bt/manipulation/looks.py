"""The arm's camera taken to views: a search of wrist views over the table
(:class:`LookAroundJob`), a close look from above at one object (:class:`CloseLookJob`),
and the pieces they and the grasp share: a search or refinement of one camera frame by
the tracking service (:class:`ViewSearch`, :class:`WristFrameLook`), one arm move as a
job's step (:func:`arm_move_step`) and a frame posed by the arm's kinematics
(:func:`arm_camera_frame`).

Every input is explicit: the robot, the run's job tracker (where a job's arm moves are
registered so the run can cancel them), the tracking service, the camera frame as a
callable, the settings as a dict of the behaviour's parameters. No py_trees, no Runtime.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from pogs_bt.jobs import Job, JobFailed, JobState, SteppedJob
from pogs_bt.manipulation.grasp_sequence import WristLook
from pogs_bt.motion.safety import SafetyViolation
from pogs_bt.motion.trajectory import PlanningError

# what a look that is not taken puts back on the track (see CloseLookJob)
LOOK_RESTORES = ("T_world_obj", "T_prev", "confidence", "state", "low_frames", "evidence")


class ViewSearch(SteppedJob):
    """Ask the tracking service to search for (or, with ``refine``, refine) objects in
    another camera's frame and wait for that result; ``result`` is {name: found}, and
    ``on_result`` is called with it. A stopped service gives an empty result.

    ``frame``: the camera frame to search, or a callable that reads it when the service
    takes the request."""

    def __init__(
        self,
        svc: Any,
        names: list[str],
        frame: Any,
        camera: str,
        refine: bool = False,
        on_result: Callable[[dict[str, bool]], None] | None = None,
    ) -> None:
        super().__init__(f"search in {camera}")
        self.svc, self.names, self.frame, self.camera = svc, list(names), frame, camera
        self.refine, self.on_result = refine, on_result
        self.seen: int | None = None

    def _finish(self, result: dict[str, bool]) -> bool:
        self.result = result
        if self.on_result is not None:
            self.on_result(result)
        return True

    def step(self, now: float) -> bool:
        svc = self.svc
        if svc.stopped:
            return self._finish({})
        if self.seen is None:
            if svc.search_pending:  # one search at a time
                return False
            self.seen = len(svc.reloc_results)
            svc.request_relocalize(self.names, view=self.frame, refine_only=self.refine)
            return False
        for i in range(self.seen, len(svc.reloc_results)):
            if svc.reloc_cameras.get(i) == self.camera:
                r = svc.reloc_results[i]
                return self._finish({n: bool(r.get(n, False)) for n in self.names})
        return False


class WristFrameLook(SteppedJob):
    """A close look at one object in another camera's frame: refine its estimate there,
    or search that frame where it is doubtful (``search_first``); and where the refined
    fit is still doubtful (not taken, or under ``search_below`` of the object's reference
    confidence), search the frame as well. ``result`` is {name: found}; ``searched``
    says whether a search ran.

    Refinement only reaches what is near the estimate: an object tracked several
    centimetres and tens of degrees off can pass the confidence threshold and be
    refined further off, where a search of the same wrist frame finds it
    (bench/RESULTS.md, 2026-12-18)."""

    def __init__(
        self,
        svc: Any,
        name: str,
        frame: Any,
        camera: str,
        search_below: float,
        search_first: bool,
        on_result: Callable[[dict[str, bool]], None] | None = None,
    ) -> None:
        super().__init__(f"close look at {name}")
        self.svc, self.name, self.frame, self.camera = svc, name, frame, camera
        self.search_below, self.on_result = search_below, on_result
        self.searched = search_first
        self.sub: ViewSearch | None = None

    def _ask(self, refine: bool) -> None:
        self.sub = ViewSearch(self.svc, [self.name], self.frame, self.camera, refine=refine)
        self.sub.start()

    def step(self, now: float) -> bool:
        if self.sub is None:
            self._ask(refine=not self.searched)
        assert self.sub is not None
        if self.sub.poll_at(now) is not JobState.SUCCEEDED:
            return False
        result = self.sub.result
        if not self.searched and not self.svc.stopped:
            tr = self.svc.tracker.track(self.name)
            if not result.get(self.name) or tr.confidence < self.search_below * tr.reference:
                self.searched = True
                self._ask(refine=False)
                return False
        self.result = result
        if self.on_result is not None:
            self.on_result(result)
        return True

    def cancel(self) -> None:
        if self.sub is not None and not self.sub.state.done:
            self.sub.cancel()
        super().cancel()


def wrist_look(
    svc: Any, name: str, frame: Callable[[], Any], camera: str, search_below: float
) -> WristLook:
    """The grasp's look at ``name`` in the wrist camera's ``frame`` (a
    :class:`~pogs_bt.manipulation.grasp_sequence.WristLook`): a search where the object is
    not ``tracking`` or under ``search_below`` of its reference confidence, else a
    refinement (searched too where it stays under)."""

    def start(finished: Callable[[bool, bool], None]) -> Job:
        tr = svc.tracker.track(name)
        first = tr.state != "tracking" or tr.confidence < search_below * tr.reference
        look = WristFrameLook(svc, name, frame, camera, search_below, first)
        look.on_result = lambda result: finished(result.get(name, False), look.searched)
        return look

    return WristLook(start, lambda: svc.tracker.track(name).T_world_obj.copy())


def arm_move_step(job: Any, q: Callable[[], np.ndarray], what: str, now: float) -> bool:
    """One tick of a job's arm move to the joints ``q()`` (rad; planned on the first
    tick, run as ``job.sub``; ``job`` has ``robot`` and ``jobs``, the run's job tracker):
    True once the arm is there. Raises JobFailed naming ``what`` where the move cannot
    be planned or fails."""
    if job.sub is None:
        try:
            traj = job.robot.planner.joint_move(job.robot.state().q, q())
        except (PlanningError, SafetyViolation) as exc:
            raise JobFailed(f"{what}: {exc}") from None
        job.sub = job.robot.execute(traj, name=what)
        job.jobs.add(job.sub)
        job.sub.start()
    state = job.sub.poll_at(now) if isinstance(job.sub, SteppedJob) else job.sub.poll()
    if state is JobState.FAILED:
        raise JobFailed(f"{what}: {job.sub.message}")
    if state is not JobState.SUCCEEDED:
        return False
    job.sub = None
    return True


def arm_camera_frame(camera: Any, robot: Any, max_age_s: float = 0.2) -> Any:
    """A frame of the camera the arm carries, posed by the arm's kinematics
    (``T_world_camera`` from the joints and the robot's ``camera_mount``, times the
    driver's rectification turn; the scan does the same). The frame must be at most
    ``max_age_s`` old (s, the looks' settle time), or it may be from before the arm came
    to rest, with the wrong pose: a CameraFault otherwise (the search it feeds then
    finds nothing there)."""
    frame = camera.read(max_age_s)
    T = robot.kin.fk_camera(robot.state().q) @ getattr(camera, "T_physical_frame", np.eye(4))
    return dataclasses.replace(frame, T_world_camera=T)


class LookAroundJob(SteppedJob):
    """Take the wrist camera to a few views over the table and search each for the
    objects, until all are found or the views run out.

    An object the static camera sees badly (end-on, small, far) is close and large in a
    wrist view. The views are the scan's hemisphere, planned the same way (reachable,
    safe, ordered for short moves); each search runs on the tracking service's thread
    (the tracker is not shared), in the wrist frame, posed by the arm's kinematics.

    ``settings``: ``views``, ``radius`` (m), ``elevation_deg``, ``camera``, ``settle_s``
    (s) and ``centre`` (the workspace centre, world, m). ``wrist_frame``: reads the
    arm's camera frame at a view (see :func:`arm_camera_frame`). ``result`` is
    {"found": {name: view index}, "views": views visited}.
    """

    def __init__(
        self,
        robot: Any,
        jobs: Any,
        svc: Any,
        names: list[str],
        settings: dict[str, Any],
        wrist_frame: Callable[[], Any],
    ) -> None:
        super().__init__("look around")
        self.robot, self.jobs, self.svc = robot, jobs, svc
        self.names, self.s, self.wrist_frame = list(names), settings, wrist_frame
        self.views: list[Any] | None = None
        self.index, self.stage = 0, "move"
        self.sub: Job | None = None
        self.settle_until = 0.0
        self.found: dict[str, int] = {}  # name -> view index it was found in

    def step(self, now: float) -> bool:
        from pogs_bt.perception.scan_plan import plan_scan

        if self.views is None:
            plan = plan_scan(
                self.robot.kin,
                self.robot.planner.limits,
                np.asarray(self.s["centre"]),
                self.robot.state().q,
                self.s["views"],
                self.s["radius"],
                tuple(self.s["elevation_deg"]),
                self.robot.planner.finger_half_width,
            )
            if not plan.views:
                raise JobFailed("look around: no reachable view")
            self.views = plan.views
        if self.stage == "move":
            views = self.views
            if not arm_move_step(
                self, lambda: views[self.index].q, f"look around, view {self.index + 1}", now
            ):
                self.message = f"to view {self.index + 1}/{len(views)}"
                return False
            self.stage = "settle"
            self.settle_until = now + self.s["settle_s"]
        if self.stage == "settle":
            if now < self.settle_until:
                return False
            self.sub = ViewSearch(self.svc, self.names, self.wrist_frame, self.s["camera"])
            self.sub.start()
            self.stage = "search"
            self.message = f"searching view {self.index + 1}/{len(self.views)}"
        if self.stage == "search":
            assert self.sub is not None
            if self.sub.poll_at(now) is not JobState.SUCCEEDED:
                return False
            for n, ok in self.sub.result.items():
                if ok:
                    self.found[n] = self.index
            self.sub = None
            self.names = [n for n in self.names if n not in self.found]
            self.index += 1
            self.progress = self.index / len(self.views)
            if not self.names:
                self.result = {"found": self.found, "views": self.index}
                return True
            if self.index >= len(self.views):
                raise JobFailed(
                    f"look around: {', '.join(self.names)} not found from {self.index} views"
                )
            self.stage = "move"
        return False

    def cancel(self) -> None:
        if self.sub is not None and not self.sub.state.done:
            self.sub.cancel()
        super().cancel()


def look_down_q(robot: Any, centre: np.ndarray, distance: float) -> np.ndarray | None:
    """Joints (rad) that put the arm's camera ``distance`` (m) above ``centre`` (world,
    m), looking down; None where no such view is reachable and safe."""
    from pogs_bt.perception.scan_plan import look_down_joints

    planner = robot.planner
    return look_down_joints(
        robot.kin,
        robot.state().q,
        planner.limits,
        planner.finger_half_width,
        centre,
        distance,
    )


class CloseLookJob(SteppedJob):
    """Take the arm's camera over one object, looking down from ``distance``, and refine
    its pose in that view (or search it, where it is not confidently tracked); the
    result says whether the view confirmed it and how far it moved the estimate.

    The grasp's pre-grasp look does the same before closing; this is the look alone,
    for checks: from the static camera 1 m away a placed object's estimate can be
    several centimetres off either way, failing a good place or passing a bad one; from
    42 cm above the object fills the view (bench/RESULTS.md, 2026-12-18).

    ``settings``: ``distance`` (m), ``camera``, ``search_below``, ``settle_s`` (s), and
    optionally ``max_move`` (m), ``max_turn_deg`` and ``limits_from`` (see the ``look``
    behaviour). ``object_centre``: the object's centre now (world, m), read when the
    move is planned. ``wrist_frame``: reads the arm's camera frame. ``placed``: where the
    robot last put the object down (``T_world_obj``), or None. A look over the limits is
    not taken: the track's fields in :data:`LOOK_RESTORES` are put back.
    """

    def __init__(
        self,
        robot: Any,
        jobs: Any,
        svc: Any,
        name: str,
        settings: dict[str, Any],
        object_centre: Callable[[], np.ndarray],
        wrist_frame: Callable[[], Any],
        placed: Callable[[], np.ndarray | None],
    ) -> None:
        super().__init__(f"look at {name}")
        self.robot, self.jobs, self.svc = robot, jobs, svc
        self.name, self.s = name, settings
        self.object_centre, self.wrist_frame, self.placed = object_centre, wrist_frame, placed
        self.stage = "move"
        self.sub: Job | None = None
        self.settle_until = 0.0
        self.before: np.ndarray | None = None
        self.kept: dict[str, Any] = {}  # the track before the look, to put back
        self.searched = False

    def _look_q(self) -> np.ndarray:
        q = look_down_q(self.robot, self.object_centre(), self.s["distance"])
        if q is None:
            raise JobFailed(
                f"look at {self.name}: no reachable view {self.s['distance']:.2f} m above it"
            )
        return q

    def step(self, now: float) -> bool:
        if self.stage == "move":
            if not arm_move_step(self, self._look_q, f"look at {self.name}", now):
                self.message = "to the view"
                return False
            self.stage = "settle"
            self.settle_until = now + self.s["settle_s"]
        if self.stage == "settle":
            if now < self.settle_until:
                return False
            tr = self.svc.tracker.track(self.name)
            self.before = tr.T_world_obj.copy()
            self.kept = {f: copy.deepcopy(getattr(tr, f)) for f in LOOK_RESTORES}
            # the grasp look's rule: refine a confident estimate, search a doubtful one
            # (and one still doubtful once refined)
            self.sub = WristFrameLook(
                self.svc,
                self.name,
                self.wrist_frame,
                self.s["camera"],
                self.s["search_below"],
                search_first=tr.state != "tracking"
                or tr.confidence < self.s["search_below"] * tr.reference,
            )
            self.sub.start()
            self.stage = "look"
            self.message = "looking"
        assert self.sub is not None
        if self.sub.poll_at(now) is not JobState.SUCCEEDED:
            return False
        from pogs_bt.geometry import pose_error

        self.searched = self.sub.searched
        found = bool(self.sub.result.get(self.name, False))
        after = self.svc.tracker.track(self.name).T_world_obj
        moved, turned = pose_error(after, self.before)
        self.result = {
            "object": self.name,
            "found": found,
            "searched": self.searched,
            "moved_m": round(float(moved), 4) if found else 0.0,
            "turned_deg": round(math.degrees(float(turned)), 1) if found else 0.0,
        }
        limit_m, limit_deg = self.s.get("max_move"), self.s.get("max_turn_deg")
        placed = self.placed()
        if self.s.get("limits_from") == "placed" and placed is not None:
            # judged from where the robot put it down, not from an estimate that drifted
            # since the release: measured from a drifted estimate, a look that sees the
            # object back at its goal can exceed ``max_move`` and be refused
            moved, turned = pose_error(after, placed)
            self.result["from_placed_m"] = round(float(moved), 4) if found else 0.0
            self.result["from_placed_deg"] = round(math.degrees(float(turned)), 1) if found else 0.0
        too_far = limit_m is not None and moved > limit_m
        too_turned = limit_deg is not None and math.degrees(float(turned)) > limit_deg
        if found and (too_far or too_turned):
            # not what this object can have done: the estimate is put back as it was
            tr = self.svc.tracker.track(self.name)
            for f, value in self.kept.items():
                setattr(tr, f, value)
            self.result["kept"] = True
        return True

    def cancel(self) -> None:
        if self.sub is not None and not self.sub.state.done:
            self.sub.cancel()
        super().cancel()
