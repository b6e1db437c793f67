"""The wrist camera's looks: ``look_around`` (the arm takes the camera to views over the
table and the tracking service searches each) and ``look`` (the camera over one object,
its estimate refined or searched there); the jobs behind them, which ``grasp`` uses too.
"""

from __future__ import annotations

import copy
import math
from typing import Any, Literal

import numpy as np
from py_trees.common import Status
from pydantic import Field

from pogs_bt.behaviors.base import JobBehaviour, NodeParams
from pogs_bt.jobs import Job, JobFailed, JobState, SteppedJob
from pogs_bt.motion.safety import SafetyViolation
from pogs_bt.motion.trajectory import PlanningError
from pogs_bt.plugins import behavior


class ViewSearch(SteppedJob):
    """Ask the tracking service to search for (or, with ``refine``, refine) objects in
    another camera's frame and wait for that result; ``result`` is {name: found}, and
    ``on_result`` is called with it. A stopped service gives an empty result."""

    def __init__(
        self,
        svc: Any,
        names: list[str],
        frame: Any,
        camera: str,
        refine: bool = False,
        on_result: Any = None,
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
    (bench/RESULTS.md, 2026-12-18, tenth session)."""

    def __init__(
        self,
        svc: Any,
        name: str,
        frame: Any,
        camera: str,
        search_below: float,
        search_first: bool,
        on_result: Any = None,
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


def arm_move_step(job: Any, q: Any, what: str, now: float) -> bool:
    """One tick of a job's arm move to the joints ``q()`` (planned on the first tick, run
    as ``job.sub``; ``job`` has ``robot`` and ``rt``): True once the arm is there. Raises
    JobFailed naming ``what`` where the move cannot be planned or fails."""
    if job.sub is None:
        try:
            traj = job.robot.planner.joint_move(job.robot.state().q, q())
        except (PlanningError, SafetyViolation) as exc:
            raise JobFailed(f"{what}: {exc}") from None
        job.sub = job.robot.execute(traj, name=what)
        job.rt.jobs.add(job.sub)
        job.sub.start()
    state = job.sub.poll_at(now) if isinstance(job.sub, SteppedJob) else job.sub.poll()
    if state is JobState.FAILED:
        raise JobFailed(f"{what}: {job.sub.message}")
    if state is not JobState.SUCCEEDED:
        return False
    job.sub = None
    return True


class LookAroundJob(SteppedJob):
    """Take the wrist camera to a few views over the table and search each for the
    objects, until all are found or the views run out.

    A lost object the static camera sees badly (a jigsaw turned end-on, 111 pixels at
    the tracking size, fit 0.48 at its true pose: a look-alike 70 cm away scored the
    same) is close and large in a wrist view. The views are the scan's hemisphere,
    planned the same way (reachable, safe, ordered for short moves); each search runs
    on the tracking service's thread (the tracker is not shared), in the wrist frame,
    posed by the arm's kinematics.
    """

    def __init__(self, rt: Any, names: list[str], settings: dict[str, Any]) -> None:
        super().__init__("look around")
        self.rt, self.names, self.s = rt, list(names), settings
        self.robot = rt.service("robot")
        self.svc = service_of_rt(rt)
        self.views: list[Any] | None = None
        self.index, self.stage = 0, "move"
        self.sub: Job | None = None
        self.settle_until = 0.0
        self.found: dict[str, int] = {}  # name -> view index it was found in

    def _wrist_frame(self) -> Any:
        return arm_camera_frame(self.rt.service("cameras")[self.s["camera"]], self.robot)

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
            self.sub = ViewSearch(self.svc, self.names, self._wrist_frame, self.s["camera"])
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


def arm_camera_frame(camera: Any, robot: Any, max_age_s: float = 0.2) -> Any:
    """A frame of the camera the arm carries, posed by the arm's kinematics (what a real
    wrist camera's driver cannot know by itself; the scan does the same). The frame must
    be at most ``max_age_s`` old (s, the looks' settle time), or it may be from before
    the arm came to rest, with the wrong pose: a CameraFault otherwise (the search it
    feeds then finds nothing there)."""
    import dataclasses

    frame = camera.read(max_age_s)
    return dataclasses.replace(frame, T_world_camera=robot.kin.fk_camera(robot.state().q))


def arm_cameras(rt: Any) -> dict[str, Any]:
    """The run's cameras by name (the service, else the world's)."""
    return rt.services.get("cameras") or getattr(rt.world, "cameras", {}) or {}


def service_of_rt(rt: Any, what: str = "look around") -> Any:
    svc = rt.services.get("tracking")
    if svc is None or not svc.started:
        raise JobFailed(f"{what} needs tracking (start it with 'track')")
    return svc


@behavior
class LookAround(JobBehaviour):
    type_name = "look_around"
    summary = "Search for objects from wrist-camera views over the table (the arm moves)."

    class Params(NodeParams):
        objects: list[str] | None = Field(None, description="Objects to find (default: lost).")
        views: int = Field(6, ge=1, le=40, description="Views planned on the hemisphere.")
        radius: float = Field(0.45, gt=0.1, le=1.0, description="Camera distance, m.")
        elevation_deg: tuple[float, float] = Field((45.0, 75.0), description="Elevation, deg.")
        camera: str = Field("wrist", description="The camera the arm carries.")
        settle_s: float = Field(0.2, ge=0, description="Wait at each view, s.")

    def make_job(self) -> Job:
        p = self.params()
        svc = service_of_rt(self.rt)
        names = p.objects or [t.name for t in svc.tracker.tracks if t.state == "lost"]
        if not names:
            raise JobFailed("look around: nothing is lost")
        from pogs_bt.behaviors.perception import workspace_centre

        settings = {**p.model_dump(), "centre": workspace_centre(self.rt.world)}
        return LookAroundJob(self.rt, names, settings)

    def on_success(self, result: Any) -> Status:
        self.emit("looked_around", **result)
        return Status.SUCCESS


# what a look that is not taken puts back on the track (see CloseLookJob)
_LOOK_RESTORES = ("T_world_obj", "T_prev", "confidence", "state", "low_frames", "evidence")


class CloseLookJob(SteppedJob):
    """Take the arm's camera over one object, looking down from ``distance``, and refine
    its pose in that view (or search it, where it is not confidently tracked); the
    result says whether the view confirmed it and how far it moved the estimate.

    The grasp's pre-grasp look does the same before closing (see ``grasp``); this is
    the look alone, for checks: from the static camera 1 m away a placed object's
    estimate can be several centimetres off either way, failing a good place or passing a
    bad one; from 42 cm above the object fills the view (bench/RESULTS.md, 2026-12-18,
    tenth session)."""

    def __init__(self, rt: Any, name: str, settings: dict[str, Any]) -> None:
        super().__init__(f"look at {name}")
        self.rt, self.name, self.s = rt, name, settings
        self.robot = rt.service("robot")
        self.svc = service_of_rt(rt, "look")
        self.stage = "move"
        self.sub: Job | None = None
        self.settle_until = 0.0
        self.before: np.ndarray | None = None
        self.kept: dict[str, Any] = {}  # the track before the look, to put back
        self.searched = False

    def _look_q(self) -> np.ndarray:
        from pogs_bt.behaviors.objects import object_points
        from pogs_bt.perception.scan_plan import look_down_joints

        centre = object_points(self.rt, self.name)[0].mean(0)
        planner = self.robot.planner
        q = look_down_joints(
            self.robot.kin,
            self.robot.state().q,
            planner.limits,
            planner.finger_half_width,
            centre,
            self.s["distance"],
        )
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
            self.kept = {f: copy.deepcopy(getattr(tr, f)) for f in _LOOK_RESTORES}
            # the grasp look's rule: refine a confident estimate, search a doubtful one
            # (and one still doubtful once refined)
            camera = arm_cameras(self.rt)[self.s["camera"]]
            self.sub = WristFrameLook(
                self.svc,
                self.name,
                lambda: arm_camera_frame(camera, self.robot),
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
        placed = self.rt.belief.put_down.get(self.name)
        if self.s.get("limits_from") == "placed" and placed is not None:
            # judged from where the robot put it down, not from an estimate that drifted
            # since the release: measured from a drifted estimate, a look that sees the
            # object back at its goal can exceed ``max_move`` and be refused
            # (bench/RESULTS.md, 2026-12-18, twelfth session)
            moved, turned = pose_error(after, placed.T_goal)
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


@behavior
class Look(JobBehaviour):
    type_name = "look"
    summary = (
        "Look at one object with the arm's camera from above (the arm moves) and refine "
        "its tracked pose there; fails where that view does not confirm it."
    )

    class Params(NodeParams):
        object: str = Field(description="Object name, e.g. '{pick_obj.name}'.")
        camera: str = Field("wrist", description="The camera the arm carries.")
        distance: float = Field(
            0.42,
            gt=0.15,
            le=0.8,
            description="Camera to object, m (the grasp's look distance: stereo from the "
            "6 cm wrist pair is biased closer than about 35 cm).",
        )
        search_below: float = Field(
            0.8,
            ge=0,
            le=1,
            description="Not 'tracking', or under this fraction of its reference "
            "confidence: the view is searched instead of the estimate refined.",
        )
        settle_s: float = Field(0.2, ge=0, description="Wait at the view before looking, s.")
        max_move: float | None = Field(
            None,
            gt=0,
            description="A look that would move the estimate farther than this (m) is "
            "not taken (the estimate is kept as it was) and the look fails.",
        )
        max_turn_deg: float | None = Field(
            None,
            gt=0,
            description="The same for a look that would turn it more than this (deg): an "
            "object the robot has just put down cannot have turned half round, and a look "
            "that says so has mistaken it (a near-symmetric shape seen from one side).",
        )
        limits_from: Literal["estimate", "placed"] = Field(
            "estimate",
            description="What max_move / max_turn_deg are measured from: the estimate "
            "before the look, or 'placed': where the robot last put the object down "
            "(the estimate where it has not put it down since it last held it).",
        )

    def make_job(self) -> Job:
        p = self.params()
        svc = service_of_rt(self.rt, "look")
        try:
            svc.tracker.track(p.object)
        except KeyError as exc:
            raise JobFailed(str(exc).strip('"')) from None
        if p.camera not in arm_cameras(self.rt):
            raise JobFailed(f"look: no camera {p.camera!r} on this robot")
        return CloseLookJob(self.rt, p.object, p.model_dump())

    def on_success(self, result: Any) -> Status:
        self.emit("looked", **result)
        self.rt.metrics.setdefault("looks", []).append(result)
        if not result["found"]:
            self.feedback_message = (
                f"the {self.params().camera} camera did not confirm {result['object']}"
            )
            return Status.FAILURE
        if result.get("kept"):
            if "from_placed_m" in result:
                what = (
                    f"put it {100 * result['from_placed_m']:.1f} cm and "
                    f"{result['from_placed_deg']:.0f} deg from where it was put down"
                )
            else:
                what = (
                    f"move it {100 * result['moved_m']:.1f} cm and turn it "
                    f"{result['turned_deg']:.0f} deg"
                )
            self.feedback_message = (
                f"{result['object']}: the look would {what}, more than allowed: kept as it was"
            )
            return Status.FAILURE
        self.feedback_message = (
            f"{result['object']}: moved {100 * result['moved_m']:.1f} cm, "
            f"turned {result['turned_deg']:.0f} deg"
        )
        return Status.SUCCESS
