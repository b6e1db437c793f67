"""``grasp``: grasps sampled on the object's Gaussians
(:mod:`pogs_bt.perception.grasping.antipodal`), ranked, and tried best first: plan the
pre-grasp (joint move), approach in a straight line, close, check the gripper holds
something, lift; any failure moves on to the next candidate (after opening and backing
out when the fingers had closed). A close look with the wrist camera first, and again
where it saw the object far off."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal

import numpy as np
from py_trees.common import Status
from pydantic import Field

from pogs_bt import blackboard
from pogs_bt.behaviors.base import JobBehaviour, NodeParams
from pogs_bt.behaviors.motion_steps import Check, Step, StepsJob, offset_pose
from pogs_bt.behaviors.objects import (
    forget_placements,
    hold_payload,
    model_points,
    object_pose,
    open_gripper,
    others_points,
)
from pogs_bt.belief import Held
from pogs_bt.geometry import pose_error
from pogs_bt.jobs import Job, JobFailed
from pogs_bt.plugins import behavior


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
            "let a retry plan (which does the same at the cost of a pick attempt).",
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
        stroke = gripper.stroke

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
                    ("seen", lambda: Check("seen", seen)),
                    (
                        "to pre-grasp",
                        lambda: robot.execute(
                            planner.pose_move(
                                robot.state().q, offset_pose(corrected(), dz_tool=-p.pre_grasp)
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
                    ("check hold", lambda: Check("check hold", holding)),
                    (
                        "lift",
                        lambda: robot.execute(
                            planner.linear_move(
                                robot.state().q, offset_pose(corrected(), dz_world=p.lift)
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
                            robot.state().q, offset_pose(kin.fk(robot.state().q), dz_world=0.08)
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
        stroke = gripper.stroke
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
            pre = offset_pose(T, dz_tool=-p.pre_grasp)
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
                ("seen", lambda: Check("seen", lambda: self._abandon() or why)),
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
        from pogs_bt.behaviors.looks import arm_cameras

        cameras = arm_cameras(self.rt)
        if svc is None or not svc.started or p.look_camera not in cameras:
            return None
        robot, name = self.rt.service("robot"), p.object
        camera = cameras[p.look_camera]

        def frame() -> Any:
            from pogs_bt.behaviors.looks import arm_camera_frame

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
            # at its middle (the iron's handle) is grasped as planned; judged by the object,
            # a look that sees a near-symmetric object half turned from its estimate would
            # end every such grasp to replan (bench/RESULTS.md, 2026-12-18, eighth session).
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

        from pogs_bt.behaviors.looks import WristFrameLook

        searched = [False]
        job: list[WristFrameLook] = []

        def finished(result: dict[str, bool]) -> None:
            searched[0] = job[0].searched
            done(result)

        def look() -> Job:
            tr = svc.tracker.track(name)
            first = tr.state != "tracking" or tr.confidence < p.look_search_below * tr.reference
            job[:] = [
                WristFrameLook(
                    svc, name, frame, p.look_camera, p.look_search_below, first, finished
                )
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
        self.rt.belief.held = Held(name, T_tcp_obj)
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

        held = self.rt.belief.held
        truth = sim_truth_fn(self.rt.services["scene_model"], self.rt.world)
        if held is None or truth is None:
            return {}
        true = truth().get(held.name)
        if true is None:
            return {}
        believed = self.rt.service("robot").kin.fk(self.rt.service("robot").state().q)
        believed = believed @ held.T_tcp_obj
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
