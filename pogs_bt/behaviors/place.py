"""``place``: put the held object down on a target object (or the table), major axes
aligned. The goal and the steps come from :class:`~pogs_bt.manipulation.placing.PlacePlanner`;
this behaviour resolves the parameters, gathers what the planner needs from the runtime,
runs the planner's job and records the placement."""

from __future__ import annotations

from typing import Any

import numpy as np
from py_trees.common import Status
from pydantic import Field

from pogs_bt import blackboard
from pogs_bt.behaviors.base import JobBehaviour, NodeParams
from pogs_bt.behaviors.objects import (
    object_points,
    object_pose,
    open_gripper,
    others_points,
    surface_indices,
)
from pogs_bt.belief import BeliefUse, Placement, PutDown
from pogs_bt.jobs import Job, JobFailed
from pogs_bt.manipulation.placing import PlacePlanner, TableView, in_frame
from pogs_bt.plugins import behavior


@behavior
class Place(JobBehaviour):
    type_name = "place"
    services = ("robot", "gripper")
    summary = "Place the held object on a target object (or the table), major axes aligned."

    belief = BeliefUse(
        reads=("held", "occupied_spots", "put_down"),
        writes=("held", "last_placement", "put_down", "hints", "occupied_spots"),
        needs=("held",),
    )

    class Params(NodeParams):
        onto: str = Field(description="Target object name (e.g. '{dest.name}'), or 'table'.")
        xy: list[float] | None = Field(
            None, description="On the table: where (default: the object's scan position)."
        )
        approach: float = Field(0.10, gt=0, le=0.3, description="Height of the pre-place, m.")
        drop: float = Field(
            0.008, ge=0, le=0.05, description="Unguarded: release this high above, m."
        )
        guarded: bool = Field(
            True,
            description="Touch down with a guarded move: slowly from 'guard_above' over the "
            "believed contact to 'guard_below' under it, stopping at 'contact_force'. The "
            "object's height in the hand is known to a centimetre or two (an iron believed "
            "2.2 cm too high went 2.2 cm into the table); contact says where the surface is.",
        )
        guard_above: float = Field(
            0.04, ge=0, le=0.1, description="Slow and guarded from this high, m."
        )
        guard_below: float = Field(0.03, ge=0, le=0.1, description="At most this far under, m.")
        guard_below_max: float = Field(
            0.06,
            ge=0,
            le=0.15,
            description="After a touch-down met nothing, the next candidate goes this much "
            "further under each time, up to this (m): the object sits higher in the hand "
            "than believed (a grip that slipped on lifting), and the move is "
            "force-guarded.",
        )
        contact_force: float = Field(10.0, gt=0, le=100, description="Contact at this, N.")
        max_early_contact: float = Field(
            0.04,
            gt=0,
            le=0.2,
            description="Contact this much higher than the believed surface is something "
            "else under the object (another object tracking does not show there), m: "
            "not released there.",
        )
        guard_speed_scale: float = Field(
            0.1, gt=0, le=1, description="Speed scale of the guarded part (a slow touch)."
        )
        align: bool = Field(
            True, description="Align the held object's major axis with the target's."
        )
        speed_scale: float | None = Field(None, gt=0, le=1, description="Arm speed scale.")
        free_spot: bool = Field(
            True,
            description="On the table: where another object stands at the spot, the "
            "nearest spot clear of it (see free_spot).",
        )

    def make_job(self) -> Job:
        p = self.params()
        held = self.rt.belief.held
        if held is None:
            raise JobFailed("nothing is held (grasp first)")
        model = self.rt.services["scene_model"]
        robot, gripper = self.rt.service("robot"), self.rt.service("gripper")
        planner = robot.planner.scaled(p.speed_scale) if p.speed_scale else robot.planner
        name = held.name
        obj = model.object(name)
        means = model.splat.params["means"].detach().cpu().numpy()
        table = TableView(
            z=model.table_z,
            bounds=lambda: model.extent_xy(5.0),
            others=lambda xy: others_points(self.rt, name, np.append(xy, 0.0), radius=0.6),
            occupied=self.rt.belief.occupied_spots,
            now=self.rt.clock.now,
        )
        place = PlacePlanner(
            p,
            robot,
            planner,
            lambda: open_gripper(self.rt, gripper),
            table,
            self.emit,
            name,
            held.T_tcp_obj,
            in_frame(means[obj.indices], obj.T_world_obj),
        )
        self._place = place
        self._T_target: np.ndarray | None = None
        if p.onto == "table":
            place.aim_on_table(obj.T_world_obj, p.xy)
        else:
            try:
                T_target = object_pose(self.rt, p.onto)
            except KeyError as exc:
                raise JobFailed(str(exc).strip('"')) from None
            pts, _ = object_points(self.rt, p.onto)
            self._T_target = T_target.copy()
            # the middle of the Gaussians that show a surface goes over the target's
            surface = in_frame(means[surface_indices(model, obj)], obj.T_world_obj)
            place.aim_on_target(T_target, pts, surface)
        return place.make_job(self.rt.jobs)

    def on_success(self, result: Any) -> Status:
        belief = self.rt.belief
        belief.held = None
        blackboard.write("/held", {})
        # the target as tracked when the place was planned (None on the table)
        target = None if self._T_target is None else self._T_target.copy()
        place = self._place
        name, on, goal = place.name, place.on, place.state.goal
        assert goal is not None
        placed = Placement(name, on, goal.copy(), target)
        # the tracker's next frame starts from where the object was put down, and the
        # robot remembers it (see object_pose); verify notes where tracking then sees it
        belief.hints[name] = goal.copy()
        belief.put_down[name] = PutDown(goal.copy())
        svc = self.rt.services.get("tracking")
        if svc is not None and on != "table":  # on or in it: not 'one place' with it
            svc.rests_on(name, on, goal.copy())
        belief.last_placement = placed
        blackboard.write("/placed", placed.record())
        touched = place.state.touched_at
        extra = {} if touched is None else {"contact_dz_m": round(float(touched), 4)}
        self.emit(
            "placed",
            object=name,
            on=on,
            goal=goal[:3, 3].round(4).tolist(),
            **extra,
        )
        return Status.SUCCESS

    def on_failure(self, message: str) -> Status:
        self.rt.metrics.setdefault("place_failures", []).append(message)
        return Status.FAILURE
