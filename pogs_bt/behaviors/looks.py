"""The wrist camera's looks: ``look_around`` (the arm takes the camera to views over the
table and the tracking service searches each) and ``look`` (the camera over one object,
its estimate refined or searched there). The jobs behind them are
:mod:`pogs_bt.manipulation.looks`; these behaviours resolve the parameters and the run's
robot, cameras and tracking service, and hand them to the job.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from py_trees.common import Status
from pydantic import Field

from pogs_bt.behaviors.base import JobBehaviour, NodeParams
from pogs_bt.belief import BeliefUse
from pogs_bt.jobs import Job, JobFailed
from pogs_bt.manipulation.looks import (
    CloseLookJob,
    LookAroundJob,
    arm_camera_frame,
)
from pogs_bt.plugins import behavior


def arm_cameras(rt: Any) -> dict[str, Any]:
    """The run's cameras by name (the service, else the world's)."""
    return rt.services.get("cameras") or getattr(rt.world, "cameras", {}) or {}


def service_of_rt(rt: Any, what: str = "look around") -> Any:
    """The run's started tracking service; JobFailed naming ``what`` where there is none."""
    svc = rt.services.get("tracking")
    if svc is None or not svc.started:
        raise JobFailed(f"{what} needs tracking (start it with 'track')")
    return svc


@behavior
class LookAround(JobBehaviour):
    type_name = "look_around"
    services = ("robot", "cameras")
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
        robot = self.rt.service("robot")

        def wrist_frame() -> Any:
            return arm_camera_frame(self.rt.service("cameras")[p.camera], robot)

        return LookAroundJob(robot, self.rt.jobs, svc, names, settings, wrist_frame)

    def on_success(self, result: Any) -> Status:
        self.emit("looked_around", **result)
        return Status.SUCCESS


@behavior
class Look(JobBehaviour):
    type_name = "look"
    belief = BeliefUse(reads=("put_down",))
    services = ("robot", "cameras")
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
        robot = self.rt.service("robot")
        camera = arm_cameras(self.rt)[p.camera]
        rt, name = self.rt, p.object

        def object_centre() -> np.ndarray:
            from pogs_bt.behaviors.objects import object_points

            return object_points(rt, name)[0].mean(0)

        def placed() -> np.ndarray | None:
            put = rt.belief.put_down.get(name)
            return None if put is None else put.T_goal

        return CloseLookJob(
            robot,
            rt.jobs,
            svc,
            name,
            p.model_dump(),
            object_centre,
            lambda: arm_camera_frame(camera, robot),
            placed,
        )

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
