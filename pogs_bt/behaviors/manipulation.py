"""Manipulation behaviours on the scene model: ``grasp``, ``place``, ``verify``.

Object poses come from the tracking service when it runs (live), else from the scene
model (scan time). Grasps are sampled on the object's Gaussians
(:mod:`pogs_bt.perception.grasping.antipodal`) and tried best first: plan the pre-grasp
(joint move), approach in a straight line, close, check the gripper holds something,
lift; any failure moves on to the next candidate (after opening and backing out when
the fingers had closed). ``place`` computes the goal from the tracked poses at that
moment; ``verify`` compares the tracked result with the intent (and, in simulation,
the truth, kept apart).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
from py_trees.common import Status
from pydantic import Field

from pogs_bt import blackboard
from pogs_bt.behaviors.base import JobBehaviour, NodeParams, PogsBehaviour
from pogs_bt.behaviors.motion import drop_payload, robot_planner
from pogs_bt.blackboard import declare_key
from pogs_bt.jobs import Job, JobFailed, JobState, SteppedJob
from pogs_bt.motion.safety import SafetyViolation
from pogs_bt.motion.trajectory import PlanningError
from pogs_bt.perception.tracking.se3 import pose_error
from pogs_bt.plugins import behavior

declare_key("/held", dict, "What the gripper holds: name and T_tcp_obj (from tracking).")
declare_key("/placed", dict, "The last placement: object, target, intended T_world_obj.")


# --- where things are ------------------------------------------------------------------


def object_pose(rt: Any, name: str, moved_tolerance: float = 0.04) -> np.ndarray:
    """Where an object is: tracked (live), else its scan pose.

    One exception, the robot's own knowledge: an object it put down itself is where it
    was released until tracking sees it move (more than ``moved_tolerance`` from where
    tracking placed it after the release) or a person moves things. Tracking on a
    splat trained in minutes is good to a few centimetres; the release pose is better.
    """
    svc = rt.services.get("tracking")
    tracked = None
    if svc is not None and svc.started:
        try:
            tracked = svc.tracker.track(name).T_world_obj.copy()
        except KeyError:
            tracked = None
    placed = rt.services.get("placed_at", {}).get(name)
    if placed is not None:
        T_goal, T_seen = placed
        if tracked is None or T_seen is None:
            return T_goal.copy()
        if np.linalg.norm(tracked[:3, 3] - T_seen[:3, 3]) < moved_tolerance:
            return T_goal.copy()
    if tracked is not None:
        return tracked
    return rt.services["scene_model"].object(name).T_world_obj.copy()


def hold_payload(rt: Any, name: str, T_tcp_obj: np.ndarray) -> None:
    """Tell the safety check what the gripper now holds: the object's surface Gaussians
    where the grasp put them in the hand, so no later motion swings them through the
    table (:class:`~pogs_bt.motion.safety.Payload`)."""
    planner, model = robot_planner(rt), rt.services.get("scene_model")
    if planner is None or model is None:
        return
    planner.payload.hold(name, model_means(model, model.object(name), T_tcp_obj))


def open_gripper(rt: Any, gripper: Any) -> Any:
    """Open the gripper, and from now on plan without a payload."""
    drop_payload(rt)
    return gripper.open()


def forget_placements(rt: Any, name: str | None = None) -> None:
    """Objects moved by someone else (or picked up): tracking is the truth again."""
    placed = rt.services.get("placed_at", {})
    if name is None:
        placed.clear()
    else:
        placed.pop(name, None)


def surface_indices(model: Any, obj: Any) -> np.ndarray:
    """The object's Gaussians that show a surface: opacity 0.1 or more (all of them where
    fewer than 30 are)."""
    idx = obj.indices
    opac = 1 / (1 + np.exp(-model.splat.params["opacities"].detach().cpu().numpy()[idx]))
    return idx[opac > 0.1] if (opac > 0.1).sum() >= 30 else idx


def object_points(rt: Any, name: str) -> tuple[np.ndarray, np.ndarray]:
    """The object's Gaussian means and surface normals, moved to its current pose (world).

    Faint Gaussians (opacity < 0.1) are left out: they do not show a surface."""
    model = rt.services["scene_model"]
    return model_points(model, model.object(name), object_pose(rt, name))


def model_means(model: Any, obj: Any, T_world_obj: np.ndarray) -> np.ndarray:
    """The object's surface Gaussian means (see :func:`surface_indices`) at ``T_world_obj``
    (no normals: what a shape check needs)."""
    idx = surface_indices(model, obj)
    means = model.splat.params["means"].detach().cpu().numpy()[idx]
    T = T_world_obj @ np.linalg.inv(obj.T_world_obj)
    return means @ T[:3, :3].T + T[:3, 3]


def model_points(model: Any, obj: Any, T_world_obj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`object_points` of object ``obj`` of ``model`` at pose ``T_world_obj``."""
    from pogs_bt.perception.grasping.antipodal import gaussian_normals, surface_normals

    p = model.splat.params
    idx = surface_indices(model, obj)
    means = p["means"].detach().cpu().numpy()[idx]
    normals = surface_normals(means)
    # where a Gaussian is clearly flat its shortest axis is the surface normal, sharper
    # than the neighbourhood's spread on curved parts (a drill's body): use it there
    log_s = p["scales"].detach().cpu().numpy()[idx]
    srt = np.sort(log_s, axis=1)
    flat = srt[:, 0] < srt[:, 1] + np.log(0.3)
    if flat.any():
        own = gaussian_normals(p["quats"].detach().cpu().numpy()[idx], log_s)
        normals[flat] = own[flat]
    T = T_world_obj @ np.linalg.inv(obj.T_world_obj)
    return means @ T[:3, :3].T + T[:3, 3], normals @ T[:3, :3].T


def grasp_candidates(
    pts: np.ndarray,
    normals: np.ndarray,
    obstacles: np.ndarray,
    table_z: float,
    stroke: float,
    want: int,
    cone_deg: float,
    wider_cone_deg: float,
    sections: bool,
    seed: int,
    rank_by: str = "score",
) -> list[Any]:
    """The grasps ``grasp`` tries, best first: antipodal pairs within ``cone_deg``; where
    fewer than ``want``, with ``sections``, top-down grasps across the narrow side slice
    by slice, then pairs within ``wider_cone_deg``.

    Sections before the wider cone: on a trained shoe at its true place the simulator
    held 100% of the section grasps and 50% of the 35-degree pairs (``bench/grasp_hold.py``;
    with the planning pose 1 cm off, 92% and 43%).

    ``rank_by`` "pad_alignment": every sampler's grasps (pairs within either cone,
    sections) ranked by how squarely the pads would meet the object with its pose 1 cm
    and 4 degrees off (:func:`~pogs_bt.perception.grasping.pad_contact.robust_pad_alignment`,
    kept in each grasp's ``terms``); "score": as above."""
    from pogs_bt.perception.grasping.antipodal import (
        GripperGeometry,
        sample_grasps,
        section_grasps,
    )

    geometry = GripperGeometry(stroke=stroke)

    def sample(cone: float) -> list[Any]:
        return sample_grasps(
            pts, normals, obstacles, table_z, geometry, cone_deg=cone, seed=seed, keep=want * 2
        )

    if rank_by == "pad_alignment":
        return _ranked_by_pad_alignment(
            pts, normals, obstacles, table_z, geometry, sample, cone_deg, wider_cone_deg, sections
        )
    if rank_by != "score":
        raise ValueError(f"rank_by is 'pad_alignment' or 'score', not {rank_by!r}")
    grasps = sample(cone_deg)
    if len(grasps) < want and sections:
        found = section_grasps(pts, normals, obstacles, table_z, geometry)
        grasps += [g for g in found if not _duplicate(g, grasps)]
    if len(grasps) < want and wider_cone_deg > cone_deg:
        wider = [g for g in sample(wider_cone_deg) if not _duplicate(g, grasps)]
        for g in wider:
            g.source = f"antipodal {wider_cone_deg:g} deg"
        grasps += wider
    return grasps


def _ranked_by_pad_alignment(
    pts: np.ndarray,
    normals: np.ndarray,
    obstacles: np.ndarray,
    table_z: float,
    geometry: Any,
    sample: Callable[[float], list[Any]],
    cone_deg: float,
    wider_cone_deg: float,
    sections: bool,
) -> list[Any]:
    """Every sampler's grasps, most squarely met by both pads (under a pose error) first;
    the sampler's own order breaks ties."""
    from pogs_bt.perception.grasping.antipodal import section_grasps
    from pogs_bt.perception.grasping.pad_contact import robust_pad_alignment

    pool = sample(cone_deg)
    if sections:
        found = section_grasps(pts, normals, obstacles, table_z, geometry)
        pool += [g for g in found if not _duplicate(g, pool)]
    if wider_cone_deg > cone_deg:
        for g in sample(wider_cone_deg):
            if not _duplicate(g, pool):
                g.source = f"antipodal {wider_cone_deg:g} deg"
                pool.append(g)
    centre = pts.mean(0)
    for g in pool:
        g.terms["pad_alignment"] = robust_pad_alignment(
            g.T_world_tcp, pts, normals, geometry, centre
        )
    return sorted(pool, key=lambda g: -g.terms["pad_alignment"])


def others_points(rt: Any, name: str, centre: np.ndarray, radius: float = 0.2) -> np.ndarray:
    model = rt.services["scene_model"]
    pts = []
    for o in model.objects:
        if o.name == name:
            continue
        m, _ = object_points(rt, o.name)
        pts.append(m[np.linalg.norm(m[:, :2] - centre[:2], axis=1) < radius])
    return np.concatenate(pts) if pts else np.zeros((0, 3))


# --- a job made of robot steps ------------------------------------------------------------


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


class _Check(SteppedJob):
    """A step that only checks something (e.g. that the gripper holds an object)."""

    def __init__(self, name: str, check: Callable[[], str | None]) -> None:
        super().__init__(name)
        self.check = check

    def step(self, now: float) -> bool:
        problem = self.check()
        if problem:
            raise JobFailed(problem)
        return True


def same_grip_nearest(T_world_tcp: np.ndarray, T_ref: np.ndarray) -> np.ndarray:
    """``T_world_tcp`` or the same grip turned half round about the approach (tool z):
    a parallel gripper's two fingers swap and it holds the same; whichever turns the
    wrist less from ``T_ref`` (its closing axis, tool x, nearer ``T_ref``'s)."""
    if float(T_world_tcp[:3, 0] @ T_ref[:3, 0]) >= 0.0:
        return T_world_tcp
    return T_world_tcp @ np.diag([-1.0, -1.0, 1.0, 1.0])


def grasp_shift(D: np.ndarray, T_world_tcp: np.ndarray) -> tuple[float, float]:
    """How far (m) and how much (deg) a correction ``D`` of the object (world frame)
    moves the grasp ``T_world_tcp`` planned on it, the fingers turned half round about
    the approach counting as the same grasp."""
    moved_to = same_grip_nearest(D @ T_world_tcp, T_world_tcp)
    dt, dr = pose_error(moved_to, T_world_tcp)
    return float(dt), float(np.degrees(dr))


def _offset(T: np.ndarray, dz_world: float = 0.0, dz_tool: float = 0.0) -> np.ndarray:
    out = T.copy()
    out[:3, 3] += np.array([0.0, 0.0, dz_world]) + T[:3, 2] * dz_tool
    return out


def _interpenetrates(
    points: np.ndarray, others: np.ndarray, within: float = 0.01, fraction: float = 0.1
) -> bool:
    """Do ``fraction`` of an object's Gaussian means lie within ``within`` of another
    object's? Then its estimate is inside or under that object (a jigsaw 'found' under
    the shelf top: 19%), not merely beside it (a shoe next to its rack, whose grasps
    are blocked there for real, must not be refuted for it)."""
    if len(others) == 0 or len(points) == 0:
        return False
    from scipy.spatial import cKDTree

    d, _ = cKDTree(others).query(points, distance_upper_bound=within)
    return float(np.isfinite(d).mean()) >= fraction


def _duplicate(g: Any, grasps: list[Any], radius: float = 0.01) -> bool:
    """A grasp at the place of one in ``grasps`` closing along the same line."""
    T = g.T_world_tcp
    return any(
        np.linalg.norm(T[:3, 3] - o.T_world_tcp[:3, 3]) < radius
        and abs(T[:3, 1] @ o.T_world_tcp[:3, 1]) > 0.95
        for o in grasps
    )


def _flip(T: np.ndarray) -> np.ndarray:
    """The same grasp with the hand turned 180 degrees about its approach axis."""
    F = np.diag([-1.0, -1.0, 1.0, 1.0])
    return T @ F


# --- grasp ------------------------------------------------------------------------------


@behavior
class Grasp(JobBehaviour):
    type_name = "grasp"
    summary = "Grasp an object of the scene model: antipodal grasps on its Gaussians, best first."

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
            description="Where the cone and the sections give fewer than 'candidates' "
            "grasps, also those within this, ranked after: normals from a splat are a few "
            "degrees off, and a shoe's curved heel gave one grasp at 25 degrees, twelve at "
            "35 (half of them held in the simulator, bench/grasp_hold.py).",
        )

        sections: bool = Field(
            True,
            description="Where the cone gives fewer than 'candidates': top-down grasps "
            "across the object's narrow side, slice by slice (a shoe by its heel; all of "
            "them held on a trained shoe at its true place), ranked before the wider cone.",
        )
        rank_by: Literal["pad_alignment", "score"] = Field(
            "pad_alignment",
            description="Order of the candidates: 'pad_alignment', every sampler's grasps "
            "by how squarely both pads would meet the object with its pose 1 cm / 4 deg off "
            "(pad_contact.py; the first close held a trained shoe 98% of the time in the "
            "simulator, ranked by 'score' 50%); 'score', the samplers' own scores, sections "
            "and the wider cone only filling in.",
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
            description="Camera to object for the look, m (stereo "
            "from the 6 cm wrist pair is biased closer than about 35 cm).",
        )
        max_correction: float = Field(
            0.05,
            gt=0,
            description="A wrist look that finds the object where the grasp it was planned "
            "for moves farther than this (m) ends the grasp: a retry plans on the new pose.",
        )
        max_turn_deg: float = Field(
            20.0,
            gt=0,
            description="The same for a look by which the grasp turns more than this (the "
            "fingers turned half round about the approach count as the same grasp).",
        )
        max_empty_closes: int = Field(
            4,
            ge=1,
            description="Closes on air after which the candidates left (planned on the "
            "same pose) are not tried: the pose is off, and a grasp that then happens to "
            "hold is held where the robot does not believe (a shoe held on the 5th "
            "candidate was placed 4.4 cm off). The pick's retry searches. Not fewer: a "
            "shoe's tight grasps miss once or twice with the pose right (held on the 3rd, "
            "0.3-1.4 cm from the belief; at 2, resets ran out of retries).",
        )
        look_search_below: float = Field(
            0.8,
            ge=0,
            le=1,
            description="An object not 'tracking', or at a confidence under this fraction "
            "of its reference: the look searches the wrist view (its estimate competing) "
            "instead of refining the estimate (a shoe 11 cm and 50 deg off: refined 9.7 cm "
            "off and taken; searched, 1.1 cm); one refined and still under it is searched "
            "too (a shoe 7 cm / 21 deg off refined to 155 deg off at 0.48 of 0.63; "
            "searched, 1.1 cm / 5 deg).",
        )
        relooks: int = Field(
            1,
            ge=0,
            le=3,
            description="Where the look sees the object farther than 'max_correction' or "
            "'max_turn_deg' from the plan, the grasps are planned there and the wrist camera "
            "looks again from above the new place, this many times, before the grasp ends to "
            "let a retry plan (which did the same at the cost of a pick attempt: in run s41 "
            "two of the three attempts of the reset that failed went so).",
        )
        replan_after_look: bool = Field(
            True,
            description="Plan the grasps again on the pose the look saw (else the grasps "
            "planned before it are moved with its correction): grasps planned on a shoe "
            "tracked 9 degrees tilted, moved with the look that stood it up, held 38% of "
            "the time, planned on it standing 100% (bench/grasp_hold.py).",
        )

    def make_job(self) -> Job:
        from pogs_bt.perception.grasping.antipodal import (
            GripperGeometry,
            sample_grasps,
        )

        p = self.params()
        self._empty_closes = 0  # candidates that closed on nothing (see on_failure)
        self._look_missed = False  # the pre-grasp look did not find it where tracked
        self._replan: str | None = None  # the look found it away from the grasps' plan
        self._planned_on = np.eye(4)
        self._look_grip: np.ndarray | None = None  # the TCP pose planned when the look ran
        self._look_used = False  # the look's pose was taken (the grasps moved or replanned)
        self._relooks_left = p.relooks  # looks again from above where the object was seen
        if "scene_model" not in self.rt.services:
            raise JobFailed("no scene model yet: run 'train' or 'load_model' first")
        model = self.rt.services["scene_model"]
        try:
            model.object(p.object)
        except KeyError as exc:
            raise JobFailed(str(exc).strip('"')) from None
        robot, gripper = self.rt.service("robot"), self.rt.service("gripper")
        planner = robot.planner.scaled(p.speed_scale) if p.speed_scale else robot.planner
        self._planner = planner
        self._planned_on = object_pose(self.rt, p.object)  # where the grasps are aimed
        plan = self._plan(p, self._planned_on)
        pts, normals, obstacles, grasps, chosen = plan
        centre = pts.mean(0)
        stroke = getattr(gripper, "stroke", 0.085)

        look = self._look_job(p) if p.look else None
        look_q = self._look_q(p, centre) if look is not None else None
        self._correction = np.eye(4)  # from the look, for every candidate after it
        self._looked = False
        self._look = look

        if not grasps:
            if _interpenetrates(pts, obstacles) and sample_grasps(
                pts, normals, np.zeros((0, 3)), model.table_z, GripperGeometry(stroke=stroke)
            ):
                # grasps there are, each into a neighbour: the estimate is inside or under
                # another object (a jigsaw 'found' under the shelf top, 66 cm from where
                # it was). Not where an object can be grasped from; likely not where it is.
                self._refute(p.object, "every grasp there runs into a neighbour", place=True)
                raise JobFailed(
                    f"every grasp on {p.object} as tracked runs into another object: "
                    "its estimate is refuted, a retry searches"
                )
            return self._look_before_giving_up(
                p, look, look_q, planner, f"no antipodal grasp found on {p.object}"
            )
        if not chosen:
            return self._look_before_giving_up(
                p, look, look_q, planner, f"none of {len(grasps)} grasps on {p.object} is reachable"
            )
        self._chosen = chosen
        name = p.object
        kin = robot.kin

        def attempt(k: int) -> Callable[[], list[Step]]:
            def steps() -> list[Step]:
                job = self.job

                def planned() -> np.ndarray:  # read when used: the look may replan
                    return self._chosen[k][1]

                def corrected() -> np.ndarray:
                    return same_grip_nearest(self._correction @ planned(), planned())

                looking: list[Step] = []
                if look is not None and look_q is not None and not self._looked:
                    self._looked = True
                    self._look_grip = planned()
                    looking = self._look_steps(planner, look_q, look)

                def close() -> Job:
                    if isinstance(job, StepsJob):
                        job.contact = True
                    return gripper.close()

                def holding() -> str | None:
                    if not gripper.object_detected():
                        self._empty_closes += 1
                        return f"gripper closed to {gripper.width() * 1000:.0f} mm: nothing held"
                    self._record_held(name, corrected())
                    return None

                def seen() -> str | None:
                    return self._abandon()

                return [
                    ("open", lambda: open_gripper(self.rt, gripper)),
                    *looking,
                    ("seen", lambda: _Check("seen", seen)),
                    (
                        "to pre-grasp",
                        lambda: robot.execute(
                            planner.pose_move(
                                robot.state().q, _offset(corrected(), dz_tool=-p.pre_grasp)
                            ),
                            "pre-grasp",
                        ),
                    ),
                    (
                        "approach",
                        lambda: robot.execute(
                            planner.linear_move(robot.state().q, corrected()), "approach"
                        ),
                    ),
                    ("close", close),
                    ("check hold", lambda: _Check("check hold", holding)),
                    (
                        "lift",
                        lambda: robot.execute(
                            planner.linear_move(
                                robot.state().q, _offset(corrected(), dz_world=p.lift)
                            ),
                            "lift",
                        ),
                    ),
                ]

            return steps

        self._attempt = attempt

        def recover() -> list[Step]:
            return [
                ("open", lambda: open_gripper(self.rt, gripper)),
                (
                    "back out",
                    lambda: robot.execute(
                        planner.linear_move(
                            robot.state().q, _offset(kin.fk(robot.state().q), dz_world=0.08)
                        ),
                        "back out",
                    ),
                ),
            ]

        self._attempts = [attempt(k) for k in range(len(chosen))]
        return StepsJob(
            f"grasp {name}",
            self._attempts,  # the look's replan changes it in place
            self.rt.jobs,
            recover,
            abandon=self._abandon,
        )

    def _plan(self, p: Any, T_world_obj: np.ndarray) -> tuple[Any, ...]:
        """Grasps on the object at ``T_world_obj``: its points, normals and neighbours'
        points there, every candidate (best first) and the reachable ones with the TCP
        pose to use (at most ``candidates``; a grasp or its half turn about the approach,
        whichever the arm reaches with less joint motion from where it is now)."""
        model = self.rt.services["scene_model"]
        robot, gripper = self.rt.service("robot"), self.rt.service("gripper")
        pts, normals = model_points(model, model.object(p.object), T_world_obj)
        obstacles = others_points(self.rt, p.object, pts.mean(0))
        stroke = getattr(gripper, "stroke", 0.085)
        grasps = grasp_candidates(
            pts,
            normals,
            obstacles,
            model.table_z,
            stroke,
            p.candidates,
            p.cone_deg,
            p.wider_cone_deg,
            p.sections,
            seed=int(self.rt.clock.now() * 1000) % 2**31,
            rank_by=p.rank_by,
        )
        kin = robot.kin

        def reachable(T: np.ndarray) -> np.ndarray | None:
            q = robot.state().q
            best = None
            for cand in (T, _flip(T)):
                try:
                    sol = kin.ik_nearest(cand, q)
                except Exception:
                    continue
                cost = float(np.abs(sol - q).sum())
                if best is None or cost < best[0]:
                    best = (cost, cand)
            return None if best is None else best[1]

        def above_table(T: np.ndarray, margin: float = 0.02) -> bool:
            """The TCP and both open fingertips (half the stroke out along the closing
            axis, as the motion safety check models them) clear the table."""
            tips_z = T[2, 3] + np.array([0.0, 1.0, -1.0]) * (stroke / 2) * T[2, 1]
            return bool((tips_z >= model.table_z + margin).all())

        chosen = []
        for g in grasps:
            T = reachable(g.T_world_tcp)
            if T is None:
                continue
            pre = _offset(T, dz_tool=-p.pre_grasp)
            # a grasp approached from below starts its pre-grasp under the table
            if above_table(pre) and reachable(pre) is not None:
                chosen.append((g, T))
            if len(chosen) >= p.candidates:
                break
        return pts, normals, obstacles, grasps, chosen

    def _replan_on(self, p: Any, seen: np.ndarray) -> np.ndarray | None:
        """Plan the grasps again on the pose the look saw (the candidates not yet tried,
        the one under way included, are replaced). Grasps planned on an estimate tilted
        9 degrees and moved with the look that stood it up held a trained shoe 38% of the
        time in the simulator, planned on it standing 100% (``bench/grasp_hold.py
        --tilt 9``): the sampler's choices (top-down, level slices) depend on how the
        estimate stands. Returns the new plan's centre (its object points' mean), or None
        where no reachable grasp is found there (the plan before is kept, moved with the
        correction)."""
        pts, *_, chosen = self._plan(p, seen)
        if not chosen:
            return None
        # the candidate under way reads its grasp by index: the new plan starts there
        done = max(getattr(self.job, "attempt", 0), 0)
        self._chosen = self._chosen[:done] + chosen
        self._attempts[:] = [self._attempt(k) for k in range(len(self._chosen))]
        self._planned_on, self._correction = seen.copy(), np.eye(4)
        return pts.mean(0)

    def _look_again(self, p: Any, seen: np.ndarray) -> bool:
        """The look saw the object beyond what a grasp may be moved by: plan on what it
        saw and look again from above that place before any close (put at the head of
        the candidate under way). The second look judges the new plan as the first did
        the old. False where no grasp or no look pose is found there."""
        job = self.job
        if not isinstance(job, StepsJob) or self._look is None:
            return False
        centre = self._replan_on(p, seen)
        if centre is None:
            return False
        q = self._look_q(p, centre)
        if q is None:
            return False
        self._relooks_left -= 1
        self._look_grip = self._chosen[max(job.attempt, 0)][1]
        job.steps[:0] = self._look_steps(self._planner, q, self._look, " again")
        return True

    def _look_steps(
        self, planner: Any, look_q: np.ndarray, look: Callable[[], Job], label: str = ""
    ) -> list[Step]:
        """The arm to the look's joints, then the look (the grasp's first look, a look
        again where it saw the object far off, the look before giving up)."""
        robot = self.rt.service("robot")
        return [
            (
                f"to look{label}",
                lambda: robot.execute(planner.joint_move(robot.state().q, look_q), "look"),
            ),
            (f"look{label}", look),
        ]

    def _look_before_giving_up(
        self,
        p: Any,
        look: Callable[[], Job] | None,
        look_q: np.ndarray | None,
        planner: Any,
        why: str,
    ) -> Job:
        """No grasp on the object as tracked: often the estimate, not the object (a
        look-alike 61 cm from a shoe gave "no antipodal grasp" three times, 50 ms apart,
        and the retries had nothing new to try). The wrist camera looks first: not seen
        there, the pose is refuted and the retry searches; seen elsewhere, the retry plans
        on that; seen there, the object is where it is and cannot be grasped so."""
        if look is None or look_q is None:
            self._refute(p.object, why)
            raise JobFailed(f"{why}: its estimate is refuted, a retry searches")
        self._looked = True

        def steps() -> list[Step]:
            return [
                *self._look_steps(planner, look_q, look),
                ("seen", lambda: _Check("seen", lambda: self._abandon() or why)),
            ]

        return StepsJob(f"look at {p.object}", [steps], self.rt.jobs, abandon=self._abandon)

    def _look_corrected(self) -> bool:
        """Was the wrist look's pose taken (the grasps moved with it or planned on it)?"""
        return self._looked and self._look_used

    def _abandon(self) -> str | None:
        """Why no candidate planned on this pose is worth trying now, or None: the look
        did not see the object there, or saw it elsewhere, or grasps closed on air."""
        if self._look_missed:
            return "the wrist camera did not see it there"
        if self._empty_closes >= self.params().max_empty_closes:
            return f"{self._empty_closes} candidates closed on air: the pose is off"
        return self._replan

    def _look_q(self, p: Any, centre: np.ndarray) -> np.ndarray | None:
        """Joints for the pre-grasp look (see :func:`look_down_joints`), or None: then the
        grasp goes without a look."""
        from pogs_bt.perception.scan_plan import look_down_joints

        robot = self.rt.service("robot")
        return look_down_joints(
            robot.kin,
            robot.state().q,
            robot.planner.limits,
            robot.planner.finger_half_width,
            centre,
            p.look_distance,
        )

    def _look_job(self, p: Any) -> Callable[[], Job] | None:
        """The pre-grasp look: a tracking search for the object in the wrist frame, its
        result (the object's pose seen close) turned into a correction of the grasp. A
        shoe tracked 1-2 cm and 10-15 degrees off from the static camera closed the
        fingers on air eleven times; the heel leaves a centimetre either side."""
        svc = self.rt.services.get("tracking")
        from pogs_bt.behaviors.tracking import arm_cameras

        cameras = arm_cameras(self.rt)
        if svc is None or not svc.started or p.look_camera not in cameras:
            return None
        robot, name = self.rt.service("robot"), p.object
        camera = cameras[p.look_camera]

        def frame() -> Any:
            from pogs_bt.behaviors.tracking import arm_camera_frame

            return arm_camera_frame(camera, robot)

        def done(result: dict[str, bool]) -> None:
            if not result.get(name, False):
                self._look_missed = True
                self.emit("grasp_look", object=name, found=False)
                return
            seen = svc.tracker.track(name).T_world_obj.copy()
            D = seen @ np.linalg.inv(self._planned_on)
            # judged by the grasp it moves, not the object: the fingers are the same turned
            # half round about the approach, so an object seen half turned about a grasp
            # at its middle (the iron's handle) is grasped as planned. Seen (iron run i22):
            # the wrist camera saw the iron 178 and 179 degrees from the static camera's
            # estimate, and two regrasps in a row ended to replan, the reset's last two.
            # (a look before giving up has no grasp: the object itself is compared)
            if self._look_grip is not None:
                moved, turned = grasp_shift(D, self._look_grip)
            else:
                moved, turn = pose_error(seen, self._planned_on)
                moved, turned = float(moved), float(np.degrees(turn))
            ok = moved <= p.max_correction and turned <= p.max_turn_deg
            replanned = relooked = False
            if ok:
                self._correction, self._look_used = D, True
                if p.replan_after_look and self._look_grip is not None:
                    replanned = self._replan_on(p, seen) is not None
            elif self._relooks_left > 0 and self._look_grip is not None:
                relooked = replanned = self._look_again(p, seen)
            if not ok and not relooked:
                self._replan = (
                    f"the wrist camera saw {name} {100 * moved:.1f} cm and {turned:.0f} deg "
                    "from where the grasps were planned: a retry plans on that"
                )
            self.emit(
                "grasp_look",
                object=name,
                found=True,
                searched=searched[0],
                moved_m=round(moved, 4),
                turned_deg=round(turned, 1),
                used=ok,
                replanned=replanned,
                relooked=relooked,
                **self._true_look_error(name, seen),
            )

        from pogs_bt.behaviors.tracking import CloseLook

        searched = [False]
        job: list[CloseLook] = []

        def finished(result: dict[str, bool]) -> None:
            searched[0] = job[0].searched
            done(result)

        def look() -> Job:
            tr = svc.tracker.track(name)
            first = tr.state != "tracking" or tr.confidence < p.look_search_below * tr.reference
            job[:] = [
                CloseLook(svc, name, frame, p.look_camera, p.look_search_below, first, finished)
            ]
            return job[0]

        return look

    def _true_look_error(self, name: str, seen: np.ndarray) -> dict[str, float]:
        """In simulation: how far what the look saw is from the truth (kept apart from
        what the robot knows; tells a wrong look from a grasp that missed a right one)."""
        from pogs_bt.behaviors.tracking import sim_truth_fn

        truth = sim_truth_fn(self.rt.services["scene_model"], getattr(self.rt, "world", None))
        true = truth().get(name) if truth is not None else None
        if true is None:
            return {}
        moved, turn = pose_error(seen, true)
        return {
            "true_error_cm": round(100 * float(moved), 2),
            "true_error_deg": round(float(np.degrees(turn)), 1),
        }

    def _record_held(self, name: str, T_world_tcp: np.ndarray) -> None:
        """Where the object sits in the hand: the grasp as planned on it, moved with the
        wrist look's correction; without a look, from its pose as tracked now."""
        T_obj = (
            self._correction @ self._planned_on
            if self._look_corrected()
            else object_pose(self.rt, name)
        )
        forget_placements(self.rt, name)
        T_tcp_obj = np.linalg.inv(T_world_tcp) @ T_obj
        self.rt.services["held"] = {"name": name, "T_tcp_obj": T_tcp_obj}
        blackboard.write("/held", {"name": name, "T_tcp_obj": T_tcp_obj.tolist()})
        hold_payload(self.rt, name, T_tcp_obj)

    def on_success(self, result: Any) -> Status:
        name = self.params().object
        rec: dict[str, Any] = {"object": name, "ok": True, "attempt": result["attempt"] + 1}
        g = self._chosen[result["attempt"]][0]
        rec["source"] = g.source  # which sampler's grasp
        # the object's width where the fingers closed, planned and felt: a grasp that
        # closed elsewhere on the object than planned may show it here
        rec["planned_width_mm"] = round(1000 * float(g.width), 1)
        rec["closed_width_mm"] = round(1000 * float(self.rt.service("gripper").width()), 1)
        truly = self._truly_held()
        if truly is not None:  # simulation: what the fingers really hold, kept apart
            rec["true_object_held"] = truly["held"]
            rec["true_object_right"] = truly["held"] == truly["wanted"]
            rec.update(self._true_hold_error())
        self.rt.metrics.setdefault("grasps", []).append(rec)
        self.emit("grasped", **rec)
        return Status.SUCCESS

    def _truly_held(self) -> dict[str, str | None] | None:
        """In simulation: the label of the object the fingers hold and of the one meant.
        A grasp that closes on the wrong object (its estimate had slid onto a neighbour)
        passes the gripper's check; a real robot learns it only at verify, if then."""
        world = getattr(self.rt, "world", None)
        model = self.rt.services.get("scene_model")
        truth = getattr(model, "meta", {}).get("sim_truth") if model is not None else None
        if not truth or not hasattr(world, "truth") or not hasattr(world, "held"):
            return None
        wanted = truth.get(self.params().object, {}).get("label")
        held = getattr(world.held, "label", None)
        return {"held": held, "wanted": wanted}

    def _true_hold_error(self) -> dict[str, float]:
        """In simulation: how far the robot's belief of the object in its hand is from the
        truth (cm), and how much higher it believes it (a place lowers the object by what
        it believes: believed 2 cm too high, it is pushed 2 cm into the table)."""
        from pogs_bt.behaviors.tracking import sim_truth_fn

        held = self.rt.services.get("held")
        truth = sim_truth_fn(self.rt.services["scene_model"], self.rt.world)
        if held is None or truth is None:
            return {}
        true = truth().get(held["name"])
        if true is None:
            return {}
        believed = self.rt.service("robot").kin.fk(self.rt.service("robot").state().q)
        believed = believed @ held["T_tcp_obj"]
        return {
            "true_hold_error_cm": round(
                100 * float(np.linalg.norm(believed[:3, 3] - true[:3, 3])), 2
            ),
            "true_hold_high_cm": round(100 * float(believed[2, 3] - true[2, 3]), 2),
        }

    def on_failure(self, message: str) -> Status:
        name = self.params().object
        self.rt.metrics.setdefault("grasps", []).append(
            {"object": name, "ok": False, "why": message}
        )
        if self._empty_closes >= self.params().max_empty_closes:
            # grasps closed on air where the object was tracked: it is not there. The
            # tracker is told, so a retry searches instead of grasping the same air again.
            # A pose the wrist camera corrected close up is refuted narrowly: the object is
            # likely a centimetre or two and a few degrees off it, and banning 6 cm / 8 deg
            # around it (what suits a far estimate) kept a shoe 2.7 cm / 6.8 deg away from
            # being found again.
            self._refute(
                name,
                f"{self._empty_closes} grasps closed on air",
                window=(0.012, 3.0) if self._look_corrected() else None,
            )
        elif self._look_missed:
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
        pose = self._correction @ self._planned_on  # the identity without a used look
        radius, yaw_deg = window if window is not None else (None, None)
        svc.refute(name, pose[:3, 3].copy() if place else pose, radius, yaw_deg)
        self.emit(
            "tracking_refuted",
            object=name,
            why=why,
            empty_closes=self._empty_closes,
            T_world_obj=np.round(pose, 5).tolist(),  # what bench/replay.py --refuted replays
            place=place,
            window=list(window) if window is not None else None,
        )


# --- place ------------------------------------------------------------------------------


def footprint_centre(points_local: np.ndarray) -> np.ndarray:
    """The middle of an object's footprint in its own frame (x, y halfway between the
    2nd and 98th percentiles of its Gaussians): what a place centres over the middle of
    the target's. An object's frame origin is where its Gaussians are densest, not its
    middle (a trained shoe's sits 1.6 cm towards the heel, the rack's 0.7 cm off), and a
    28 cm shoe in a 32 cm rack has 2 cm to spare at either end: centred on the origins,
    one place in the rack touched down on its wall twice (run s32, 3.7 cm off)."""
    lo, hi = np.percentile(points_local[:, :2], [2.0, 98.0], axis=0)
    return (lo + hi) / 2


def support_height(points: np.ndarray, xy: np.ndarray, radius: float = 0.03) -> float | None:
    """Top of the target's Gaussians in a column around ``xy`` (a shelf's top, or the
    floor inside a container), or None when the column is empty."""
    col = points[np.linalg.norm(points[:, :2] - xy, axis=1) < radius]
    if len(col) < 5:
        return None
    return float(np.percentile(col[:, 2], 95))


def free_spot(
    footprint: np.ndarray,
    others: np.ndarray,
    xy: np.ndarray,
    yaw: float,
    bounds: tuple[np.ndarray, np.ndarray],
    clearance: float = 0.02,
    step: float = 0.04,
    rings: int = 6,
) -> np.ndarray | None:
    """The table spot nearest ``xy`` where the object's footprint (its points' xy in its
    own frame, turned by ``yaw``) keeps ``clearance`` from every other object's points and
    stays within ``bounds``; None where rings of ``step`` out to ``rings`` steps hold none.
    A person may have left something on the scan spot: put there, the iron landed on the
    jigsaw 8 cm up (a guarded touch-down stopped on it; unguarded, it went into it)."""
    from scipy.spatial import cKDTree

    c, s_ = math.cos(yaw), math.sin(yaw)
    turned = footprint[:, :2] @ np.array([[c, s_], [-s_, c]])
    tree = cKDTree(others[:, :2]) if len(others) else None
    lo, hi = bounds
    spots = [np.asarray(xy, float)]
    for k in range(1, rings + 1):
        n = 8 * k
        spots += [
            xy + k * step * np.array([math.cos(a), math.sin(a)])
            for a in np.linspace(0, 2 * math.pi, n, endpoint=False)
        ]
    for spot in spots:
        placed = turned + spot
        if (placed < lo).any() or (placed > hi).any():
            continue
        if tree is None or tree.query(placed, distance_upper_bound=clearance)[0].min() > clearance:
            return spot
    return None


OCCUPIED_FOR_S = 120.0  # how long a place a touch-down found taken stays taken


def occupied_points(spots: list[tuple[float, np.ndarray]], now: float) -> np.ndarray:
    """The footprints (world points, (N, 3)) of table places a touch-down found taken in
    the last ``OCCUPIED_FOR_S`` seconds (see ``Place``): obstacles for ``free_spot`` that
    tracking does not show."""
    recent = [pts for t, pts in spots if now - t < OCCUPIED_FOR_S]
    return np.vstack(recent) if recent else np.zeros((0, 3))


@behavior
class Place(JobBehaviour):
    type_name = "place"
    summary = "Place the held object on a target object (or the table), major axes aligned."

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
            "than believed (a shoe 3.7 cm, run s34), and the move is force-guarded.",
        )
        contact_force: float = Field(10.0, gt=0, le=100, description="Contact at this, N.")
        max_early_contact: float = Field(
            0.04,
            gt=0,
            le=0.2,
            description="Contact this much higher than the believed surface is something "
            "else under the object (a shoe put back touched the jigsaw 9 cm up): not "
            "released there.",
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

    def _free_table_spot(
        self, model: Any, name: str, local: np.ndarray, xy: np.ndarray, yaw: float
    ) -> np.ndarray:
        """``xy``, or the nearest spot clear of the other objects as tracked now, inside
        the scanned table (its opaque Gaussians' 5th-95th percentile)."""
        bounds = model.extent_xy(5.0)
        others = others_points(self.rt, name, np.append(xy, 0.0), radius=0.6)
        others = others[others[:, 2] > model.table_z + 0.005]
        taken = occupied_points(self.rt.services.get("occupied_spots", []), self.rt.clock.now())
        # out to 48 cm: with places found taken by touch (their footprints turned four
        # ways) a 24 cm search found nothing left (run i21)
        spot = free_spot(local, np.vstack([others, taken]), xy, yaw, bounds, rings=12)
        if spot is None:
            raise JobFailed(f"no clear spot on the table for {name} near {np.round(xy, 3)}")
        if np.linalg.norm(spot - xy) > 1e-9:
            self.emit(
                "spot_taken", object=name, wanted=xy.round(3).tolist(), chose=spot.round(3).tolist()
            )
        return spot

    def make_job(self) -> Job:
        p = self.params()
        held = self.rt.services.get("held")
        if held is None:
            raise JobFailed("nothing is held (grasp first)")
        model = self.rt.services["scene_model"]
        robot, gripper = self.rt.service("robot"), self.rt.service("gripper")
        planner = robot.planner.scaled(p.speed_scale) if p.speed_scale else robot.planner
        name, T_tcp_obj = held["name"], held["T_tcp_obj"]
        obj = model.object(name)
        p_obj = model.splat.params["means"].detach().cpu().numpy()[obj.indices]
        local = (p_obj - obj.T_world_obj[:3, 3]) @ obj.T_world_obj[:3, :3]
        bottom = float(np.percentile(local[:, 2], 1))
        T_held_now = robot.kin.fk(robot.state().q) @ T_tcp_obj
        yaw_now = math.atan2(T_held_now[1, 0], T_held_now[0, 0])
        self._T_target: np.ndarray | None = None
        if p.onto == "table":
            xy = np.asarray(p.xy if p.xy is not None else obj.T_world_obj[:2, 3], float)
            support = model.table_z
            yaw = math.atan2(obj.T_world_obj[1, 0], obj.T_world_obj[0, 0])
            if p.free_spot:
                xy = self._free_table_spot(model, name, local, xy, yaw)
        else:
            try:
                T_target = object_pose(self.rt, p.onto)
            except KeyError as exc:
                raise JobFailed(str(exc).strip('"')) from None
            pts, _ = object_points(self.rt, p.onto)
            self._T_target = T_target.copy()
            middle = footprint_centre((pts - T_target[:3, 3]) @ T_target[:3, :3])
            xy = T_target[:2, :2] @ middle + T_target[:2, 3]
            support = support_height(pts, xy)
            if support is None:
                support = float(pts[:, 2].max())
            yaw = math.atan2(T_target[1, 0], T_target[0, 0]) if p.align else yaw_now
        # the major axis has no direction: of yaw and yaw + pi take the one nearer now
        if p.align and abs(_wrap(yaw + math.pi - yaw_now)) < abs(_wrap(yaw - yaw_now)):
            yaw += math.pi
        # yaws to try, preferred first: aligned (the axis has no direction: +pi too); on
        # the table any yaw will do, the scan's first
        turns = (0.0, math.pi) if p.onto != "table" else (0.0, math.pi, math.pi / 2, -math.pi / 2)
        self._name, self._on = name, p.onto
        self._local, self._support = local, support
        self._goals: list[np.ndarray] = []
        self._spot_taken = ""  # why a touch-down found this job's table spot taken
        self._below = p.guard_below  # how far under the believed surface a touch-down goes
        q_now = robot.state().q
        own_middle = np.zeros(2)  # on the table the spot search places the object's frame
        if p.onto != "table":  # on a target its middle goes over the target's (both of
            # the Gaussians that show a surface)
            surface = model.splat.params["means"].detach().cpu().numpy()
            surface = surface[surface_indices(model, obj)]
            own_middle = footprint_centre(
                (surface - obj.T_world_obj[:3, 3]) @ obj.T_world_obj[:3, :3]
            )

        def goal_at(xy: np.ndarray, turn: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            """(object goal, TCP goal, pre-place) at ``xy`` turned by ``turn``; raises
            PlanningError where the arm cannot reach them."""
            T_goal = np.eye(4)
            c, s = math.cos(yaw + turn), math.sin(yaw + turn)
            T_goal[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
            T_goal[:3, 3] = [xy[0], xy[1], support - bottom + (0.0 if p.guarded else p.drop)]
            T_goal[:2, 3] -= T_goal[:2, :2] @ own_middle
            T_tcp = T_goal @ np.linalg.inv(T_tcp_obj)
            pre = _offset(T_tcp, dz_world=p.approach)
            deepest = _offset(T_tcp, dz_world=-p.guard_below) if p.guarded else T_tcp
            try:
                robot.kin.ik_nearest(pre, q_now)
                robot.kin.ik_nearest(deepest, q_now)
            except Exception as exc:
                raise PlanningError(f"{name} at {np.round(xy, 3)} unreachable: {exc}") from exc
            return T_goal, T_tcp, pre

        def attempt(k: int, turn: float, T_tcp: np.ndarray, pre: np.ndarray) -> Callable:
            def steps() -> list[Step]:
                tcp, before = T_tcp, pre
                if self._spot_taken:
                    # the last touch-down met something standing there: the next candidate
                    # goes to the nearest spot clear of it too (it is remembered as taken)
                    # instead of the same spot turned (iron run i22: four candidates at
                    # one taken spot; the job failed holding the iron, and the regrasp
                    # dropped it there)
                    try:
                        self._xy = self._free_table_spot(model, name, local, self._xy, yaw)
                    except JobFailed as exc:
                        raise JobFailed(f"{self._spot_taken}; then {exc}") from None
                    self._spot_taken = ""
                    self._goals[k], tcp, before = goal_at(self._xy, turn)
                return self._steps(robot, gripper, planner, p, before, tcp, k)()

            return steps

        attempts = []
        self._xy = xy
        for turn in turns:
            try:
                T_goal, T_tcp, pre = goal_at(xy, turn)
            except PlanningError:
                continue
            self._goals.append(T_goal)
            k = len(self._goals) - 1
            attempts.append(
                attempt(k, turn, T_tcp, pre)
                if p.onto == "table" and p.free_spot
                else self._steps(robot, gripper, planner, p, pre, T_tcp, k)
            )
        if not attempts:
            raise JobFailed(f"no reachable way to put {name} on {p.onto}")
        self._goal = self._goals[0]

        def rise() -> list[Step]:
            """After a candidate that got down to the surface and kept the object: straight
            up by the approach height before the next one's move. A joint move from down
            there swung an iron held by a 42-degree tilted grasp 2.6 cm through the table."""
            return [
                (
                    "rise",
                    lambda: robot.execute(
                        planner.linear_move(
                            robot.state().q,
                            _offset(robot.kin.fk(robot.state().q), dz_world=p.approach),
                        ),
                        "rise",
                    ),
                )
            ]

        return StepsJob(f"place {name} on {p.onto}", attempts, self.rt.jobs, rise)

    def _remember_taken(self, k: int, early: float, why: str) -> None:
        """A touch-down on the table met something well above it: that place is taken
        by something tracking does not show there. Seen (iron run i20): the jigsaw's
        estimate 22 cm off its truth, the free spot chosen on the real jigsaw, and the
        put-back touched it 9.9 cm up three times in a row. Until ``OCCUPIED_FOR_S``, the
        footprint tried there is an obstacle for the next free spot."""
        T = self._goals[k]
        pts = self._local @ T[:3, :3].T + T[:3, 3]
        pts[:, 2] = self._support + early  # above the table: kept by the height filter
        now = self.rt.clock.now()
        spots = self.rt.services.setdefault("occupied_spots", [])
        spots[:] = [(t, p) for t, p in spots if now - t < OCCUPIED_FOR_S]  # a long run's
        spots.append((now, pts))
        self._spot_taken = why
        self.emit("spot_occupied", object=self._name, xy=T[:2, 3].round(3).tolist())

    def _steps(
        self,
        robot: Any,
        gripper: Any,
        planner: Any,
        p: Any,
        pre: np.ndarray,
        T_tcp: np.ndarray,
        k: int,
    ) -> Callable[[], list[Step]]:
        slow = planner.scaled(p.guard_speed_scale * planner.speed_scale)
        lowering: list[Step]
        if p.guarded:
            touch: dict[str, Any] = {}

            def guarded(key: str, make: Callable[[], Any], name: str) -> Callable[[], Job]:
                def start() -> Job:
                    job = robot.execute(make(), name, stop_at_force=p.contact_force)
                    touch[key] = job
                    return job

                return start

            def touched() -> str | None:
                results = [getattr(touch.get(k), "result", None) or {} for k in ("lower", "down")]
                hit = next((r for r in results if r.get("contact")), None)
                if hit is not None:
                    # from where the contact began: a fast lower stops a little further on
                    q = hit.get("q_contact", robot.state().q)
                    early = float(robot.kin.fk(q)[2, 3] - T_tcp[2, 3])
                    if early > p.max_early_contact:
                        why = (
                            f"touched something {100 * early:.1f} cm above the surface "
                            "under the goal: not released there"
                        )
                        if self._on == "table":
                            self._remember_taken(k, early, why)
                        return why
                    self._touched_at = early
                    return None
                why = (
                    f"no contact down to {100 * self._below:.0f} cm under the believed "
                    "surface: the object is not where the hand believes it, not released"
                )
                self._below = min(self._below + p.guard_below, p.guard_below_max)
                return why

            lowering = [
                (
                    "lower",  # guarded too: for a belief worse than guard_above
                    guarded(
                        "lower",
                        lambda: planner.linear_move(
                            robot.state().q,
                            _offset(T_tcp, dz_world=p.guard_above),
                            into_contact=True,
                        ),
                        "lower",
                    ),
                ),
                (
                    "touch down",
                    guarded(
                        "down",
                        lambda: slow.linear_move(
                            robot.state().q,
                            _offset(T_tcp, dz_world=-self._below),
                            into_contact=True,
                        ),
                        "touch down",
                    ),
                ),
                ("contact", lambda: _Check("contact", touched)),
            ]
        else:
            lowering = [
                (
                    "lower",
                    lambda: robot.execute(planner.linear_move(robot.state().q, T_tcp), "lower"),
                )
            ]

        def near_surface() -> Job:
            # from here a failed candidate rises before the next (StepsJob's recover)
            job = self.job
            if isinstance(job, StepsJob):
                job.contact = True
            return _Check("near the surface", lambda: None)

        def steps() -> list[Step]:
            self._goal = self._goals[k]
            self._touched_at = None
            return [
                (
                    "to pre-place",
                    lambda: robot.execute(planner.pose_move(robot.state().q, pre), "pre-place"),
                ),
                ("near the surface", near_surface),
                *lowering,
                ("release", lambda: open_gripper(self.rt, gripper)),
                (
                    "retreat",
                    lambda: robot.execute(planner.linear_move(robot.state().q, pre), "retreat"),
                ),
            ]

        return steps

    def on_success(self, result: Any) -> Status:
        self.rt.services.pop("held", None)
        blackboard.write("/held", {})
        placed = {"object": self._name, "on": self._on, "T_goal": self._goal.tolist()}
        if self._T_target is not None:  # the target as tracked when the place was planned
            placed["T_target"] = self._T_target.tolist()
        # the tracker's next frame starts from where the object was put down, and the
        # robot remembers it (see object_pose); verify notes where tracking then sees it
        self.rt.services.setdefault("hints", {})[self._name] = self._goal.copy()
        self.rt.services.setdefault("placed_at", {})[self._name] = (self._goal.copy(), None)
        svc = self.rt.services.get("tracking")
        if svc is not None and self._on != "table":  # on or in it: not 'one place' with it
            svc.rests_on(self._name, self._on, self._goal.copy())
        self.rt.services["placed"] = placed
        blackboard.write("/placed", placed)
        touched = getattr(self, "_touched_at", None)
        extra = {} if touched is None else {"contact_dz_m": round(float(touched), 4)}
        self.emit(
            "placed",
            object=self._name,
            on=self._on,
            goal=self._goal[:3, 3].round(4).tolist(),
            **extra,
        )
        return Status.SUCCESS

    def on_failure(self, message: str) -> Status:
        self.rt.metrics.setdefault("place_failures", []).append(message)
        return Status.FAILURE


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


# --- verify -----------------------------------------------------------------------------


@behavior
class Verify(PogsBehaviour):
    type_name = "verify"
    summary = "Check the last placement: tracked position vs intended, within a tolerance."

    class Params(NodeParams):
        tolerance: float = Field(0.04, gt=0, le=0.5, description="Position tolerance (xy), m.")
        settle_s: float = Field(1.0, ge=0, description="Let tracking settle first, s.")

    def initialise(self) -> None:
        self._t0 = self.rt.clock.now()

    def update(self) -> Status:
        p = self.params()
        placed = self.rt.services.get("placed")
        if placed is None:
            self.feedback_message = "nothing was placed"
            return Status.FAILURE
        if self.rt.clock.now() - self._t0 < p.settle_s:
            return Status.RUNNING
        name = placed["object"]
        goal = np.asarray(placed["T_goal"])
        svc = self.rt.services.get("tracking")
        if svc is None or not svc.started:
            self.feedback_message = "verify needs tracking (start it with 'track')"
            return Status.FAILURE
        T = svc.tracker.track(name).T_world_obj.copy()  # what the camera says, not memory
        memory = self.rt.services.get("placed_at", {})
        if name in memory:
            memory[name] = (memory[name][0], T.copy())
        err = float(np.linalg.norm(T[:2, 3] - goal[:2, 3]))
        rec: dict[str, Any] = {
            "object": name,
            "on": placed["on"],
            "tracked_error_m": round(err, 4),
            "ok": err <= p.tolerance,
            "tolerance_m": p.tolerance,
        }
        if svc.truth is not None:  # simulation: the truth, kept apart
            truth = svc.truth()
            true = truth.get(name)
            if true is not None:
                rec["true_error_m"] = round(float(np.linalg.norm(true[:2, 3] - goal[:2, 3])), 4)
                # the goal was set on the target as tracked; where it is on the true
                # target (what a tape measure would say) adds the target's tracking error
                T_target, true_target = placed.get("T_target"), truth.get(placed["on"])
                if T_target is not None and true_target is not None:
                    T_goal_true = true_target @ np.linalg.inv(np.asarray(T_target)) @ goal
                    rec["true_error_on_target_m"] = round(
                        float(np.linalg.norm(true[:2, 3] - T_goal_true[:2, 3])), 4
                    )
        self.rt.metrics.setdefault("placements", []).append(rec)
        self.emit("verified", **rec)
        self.feedback_message = f"{name} {err * 100:.1f} cm from the goal"
        return Status.SUCCESS if rec["ok"] else Status.FAILURE
