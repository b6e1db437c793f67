"""``grasp``: grasps planned on the object's Gaussians (:mod:`pogs_bt.manipulation.grasping`)
and tried best first (:mod:`pogs_bt.manipulation.grasp_sequence`), with a close look by
the wrist camera before the first close. The behaviour resolves its parameters, makes
the plan and the sequence, records what was held, and tells the tracker where the object
is not when the grasps found nothing there."""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from py_trees.common import Status
from pydantic import Field

from pogs_bt import blackboard
from pogs_bt.behaviors.base import JobBehaviour, NodeParams
from pogs_bt.behaviors.looks import arm_cameras
from pogs_bt.behaviors.objects import (
    forget_placements,
    hold_payload,
    model_points,
    object_pose,
    open_gripper,
    others_points,
)
from pogs_bt.belief import BeliefUse, Held
from pogs_bt.jobs import Job, JobFailed
from pogs_bt.manipulation.grasp_sequence import (
    GraspHooks,
    GraspSequence,
    SequenceSettings,
    WristLook,
    settings_of,
)
from pogs_bt.manipulation.grasping import GraspPlanner, GraspSettings, ObjectSurface
from pogs_bt.manipulation.looks import arm_camera_frame, wrist_look
from pogs_bt.plugins import behavior


@behavior
class Grasp(JobBehaviour):
    type_name = "grasp"
    services = ("robot", "gripper")
    summary = "Grasp an object of the scene model: antipodal grasps on its Gaussians, best first."

    belief = BeliefUse(reads=("put_down",), writes=("held", "put_down"))

    class Params(NodeParams):
        object: str = Field(description="Object name, e.g. '{target.name}'.")
        candidates: int = Field(6, ge=1, le=40, description="Grasps to try before failing.")
        pre_grasp: float = Field(0.10, gt=0, le=0.3, description="Approach distance, m.")
        lift: float = Field(0.12, ge=0, le=0.4, description="Lift after closing, m.")
        speed_scale: float | None = Field(None, gt=0, le=1, description="Arm speed scale.")
        cone_deg: float = Field(
            25.0, gt=0, lt=90, description="Contact normals within this of the closing axis."
        )
        wider_cone_deg: float = Field(
            35.0,
            gt=0,
            lt=90,
            description="Where the cone and the sections give fewer than 'candidates', "
            "also grasps within this, ranked after: a splat's normals are a few degrees off.",
        )
        sections: bool = Field(
            True,
            description="Where the cone gives fewer than 'candidates': top-down grasps "
            "across the object's narrow side, slice by slice, ranked before the wider cone.",
        )
        rank_by: Literal["pad_alignment", "score"] = Field(
            "pad_alignment",
            description="Order: 'pad_alignment', every sampler's grasps by how squarely both "
            "pads meet the object with its pose 1 cm / 4 deg off; 'score', the samplers' own, "
            "sections and the wider cone only filling in.",
        )
        look: bool = Field(
            True,
            description="At the pre-grasp, correct the object's pose from the wrist camera "
            "(a tracking search in that frame) and move the grasp with it.",
        )
        look_camera: str = Field("wrist", description="The camera the arm carries.")
        look_distance: float = Field(
            0.42,
            gt=0.15,
            le=0.8,
            description="Camera to object for the look, m (the 6 cm wrist pair's stereo is "
            "biased closer than about 35 cm).",
        )
        max_correction: float = Field(
            0.05,
            gt=0,
            description="A look that moves the planned grasp farther than this (m) ends the "
            "grasp: a retry plans on the new pose.",
        )
        max_turn_deg: float = Field(
            20.0,
            gt=0,
            description="The same for a look that turns the grasp more than this (the "
            "fingers turned half round about the approach count as the same grasp).",
        )
        max_empty_closes: int = Field(
            4,
            ge=1,
            description="Closes on air after which the candidates left on the same pose are "
            "not tried (the pose is off; a later hold would be where the robot does not "
            "believe); the pick's retry searches.",
        )
        look_search_below: float = Field(
            0.8,
            ge=0,
            le=1,
            description="An object not 'tracking', or under this fraction of its reference "
            "confidence, is searched for in the wrist view instead of refined; one refined "
            "and still under it is searched too.",
        )
        relooks: int = Field(
            1,
            ge=0,
            le=3,
            description="Where the look sees the object beyond 'max_correction' or "
            "'max_turn_deg', plan there and look again from above, this many times, before "
            "the grasp ends for a retry to plan.",
        )
        replan_after_look: bool = Field(
            True,
            description="Plan the grasps again on the pose the look saw (else move the ones "
            "planned before it with its correction): the samplers' choices depend on how "
            "the estimate stands.",
        )

    sequence: GraspSequence | None = None

    def make_job(self) -> Job:
        p = self.params()
        self.sequence = None
        if "scene_model" not in self.rt.services:
            raise JobFailed("no scene model yet: run 'train' or 'load_model' first")
        model = self.rt.services["scene_model"]
        try:
            model.object(p.object)
        except KeyError as exc:
            raise JobFailed(str(exc).strip('"')) from None
        robot, gripper = self.rt.service("robot"), self.rt.service("gripper")

        def surface(T_world_obj: np.ndarray) -> ObjectSurface:
            pts, normals = model_points(model, model.object(p.object), T_world_obj)
            return ObjectSurface(pts, normals, others_points(self.rt, p.object, pts.mean(0)))

        settings = settings_of(GraspSettings, p)
        planner = GraspPlanner(
            robot.kin, lambda: robot.state().q, surface, model.table_z, gripper.stroke, settings
        )
        planned_on = object_pose(self.rt, p.object)  # where the grasps are aimed
        plan = planner.plan(planned_on, self._seed())
        self.sequence = GraspSequence(
            p.object,
            planned_on,
            plan,
            planner,
            settings_of(SequenceSettings, p),
            robot,
            gripper,
            robot.planner.scaled(p.speed_scale) if p.speed_scale else robot.planner,
            self.rt.jobs,
            GraspHooks(
                open_gripper=lambda: open_gripper(self.rt, gripper),
                record_held=self._record_held,
                refute=lambda why: self._refute(p.object, why),
                emit=self.emit,
                seed=self._seed,
            ),
            self._wrist_look(p) if p.look else None,
        )
        if not plan.grasps and planner.blocked_only_by_neighbours(plan.surface):
            # grasps there are, each into a neighbour: the estimate is inside or under
            # another object, not where an object can be grasped from
            self._refute(p.object, "every grasp there runs into a neighbour", place=True)
            raise JobFailed(
                f"every grasp on {p.object} as tracked runs into another object: "
                "its estimate is refuted, a retry searches"
            )
        return self.sequence.start()

    def _seed(self) -> int:
        """A plan's sampling seed: the run's clock (ms), so a retry samples afresh."""
        return int(self.rt.clock.now() * 1000) % 2**31

    def _wrist_look(self, p: Any) -> WristLook | None:
        """The pre-grasp look, or None without tracking or without that camera."""
        svc = self.rt.services.get("tracking")
        cameras = arm_cameras(self.rt)
        if svc is None or not svc.started or p.look_camera not in cameras:
            return None
        robot, camera = self.rt.service("robot"), cameras[p.look_camera]
        frame = lambda: arm_camera_frame(camera, robot)  # noqa: E731
        return wrist_look(svc, p.object, frame, p.look_camera, p.look_search_below)

    def _aimed_at(self) -> np.ndarray:
        """The pose the grasps were aimed at (as planned, moved by a look's correction)."""
        return self.sequence.state.aimed_at() if self.sequence is not None else np.eye(4)

    def _record_held(self, T_world_tcp: np.ndarray) -> None:
        """Where the object sits in the hand: the grasp as planned on it, moved with the
        wrist look's correction; without a look, from its pose as tracked now."""
        name = self.params().object
        assert self.sequence is not None
        state = self.sequence.state
        T_obj = state.aimed_at() if state.look_corrected else object_pose(self.rt, name)
        forget_placements(self.rt, name)
        T_tcp_obj = np.linalg.inv(T_world_tcp) @ T_obj
        self.rt.belief.held = Held(name, T_tcp_obj)
        blackboard.write("/held", {"name": name, "T_tcp_obj": T_tcp_obj.tolist()})
        hold_payload(self.rt, name, T_tcp_obj)

    def on_success(self, result: Any) -> Status:
        name = self.params().object
        assert self.sequence is not None
        gripper, robot = self.rt.service("gripper"), self.rt.service("robot")
        g = self.sequence.state.chosen[result["attempt"]][0]
        rec: dict[str, Any] = {
            "object": name,
            "ok": True,
            "attempt": result["attempt"] + 1,
            "source": g.source,  # which sampler's grasp
            # the object's width where the fingers closed, planned and felt: a grasp that
            # closed elsewhere on the object than planned may show it here
            "planned_width_mm": round(1000 * float(g.width), 1),
            "closed_width_mm": round(1000 * float(gripper.width()), 1),
        }
        held = self.rt.belief.held
        believed = None if held is None else robot.kin.fk(robot.state().q) @ held.T_tcp_obj
        # in simulation the observer adds what the fingers truly hold and how far off
        rec = self.emit("grasped", attach={"T_world_obj": believed}, **rec)
        self.rt.metrics.setdefault("grasps", []).append(rec)
        return Status.SUCCESS

    def on_failure(self, message: str) -> Status:
        name = self.params().object
        self.rt.metrics.setdefault("grasps", []).append(
            {"object": name, "ok": False, "why": message}
        )
        state = self.sequence.state if self.sequence is not None else None
        if state is not None and state.empty_closes >= self.params().max_empty_closes:
            # grasps closed on air where the object was tracked: it is not there, and a
            # retry must search rather than grasp the same air. A pose the wrist camera
            # corrected close up is refuted narrowly: the object is likely a centimetre or
            # two and a few degrees off it (RESULTS, 2026-12-18).
            self._refute(
                name,
                f"{state.empty_closes} grasps closed on air",
                window=(0.012, 3.0) if state.look_corrected else None,
            )
        elif state is not None and state.look_missed:
            self._refute(name, "the wrist camera did not see it there")
        return Status.FAILURE

    def _refute(
        self,
        name: str,
        why: str,
        place: bool = False,
        window: tuple[float, float] | None = None,
    ) -> None:
        """Tell the tracker the object is not at the pose the grasps were aimed at (as
        planned, moved by the look's correction; the pose: it may be there, turned), or,
        with ``place``, not at that place at any yaw (inside or under a neighbour: turned,
        it is still there; seen, the jigsaw's search found the same spot under the shelf
        at three yaws in a row). ``window``: (radius m, yaw deg) refuted around it, else
        the tracker's defaults."""
        svc = self.rt.services.get("tracking")
        if svc is None:
            return
        pose = self._aimed_at()
        radius, yaw_deg = window if window is not None else (None, None)
        svc.refute(name, pose[:3, 3].copy() if place else pose, radius, yaw_deg)
        self.emit(
            "tracking_refuted",
            object=name,
            why=why,
            empty_closes=self.sequence.state.empty_closes if self.sequence is not None else 0,
            T_world_obj=np.round(pose, 5).tolist(),  # what bench/replay.py --refuted replays
            place=place,
            window=list(window) if window is not None else None,
        )
