"""``place``: the goal computed from the tracked poses at that moment (on or in the
target, centred over its footprint, or a free spot on the table), lowered until touch,
released, backed out; a spot a touch-down found taken is remembered for a while."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from py_trees.common import Status
from pydantic import Field

from pogs_bt import blackboard
from pogs_bt.behaviors.base import JobBehaviour, NodeParams
from pogs_bt.behaviors.motion_steps import Check, Step, StepsJob, offset_pose
from pogs_bt.behaviors.objects import (
    object_points,
    object_pose,
    open_gripper,
    others_points,
    surface_indices,
)
from pogs_bt.belief import Placement, PutDown
from pogs_bt.jobs import Job, JobFailed
from pogs_bt.motion.trajectory import PlanningError
from pogs_bt.plugins import behavior


def footprint_centre(points_local: np.ndarray) -> np.ndarray:
    """The middle of an object's footprint in its own frame (x, y halfway between the
    2nd and 98th percentiles of its Gaussians): what a place centres over the middle of
    the target's. An object's frame origin is where its Gaussians are densest, not its
    middle (a trained shoe's sits 1.6 cm towards the heel, the rack's 0.7 cm off), and a
    28 cm shoe in a 32 cm rack has 2 cm to spare at either end: centred on the origins,
    the shoe's end can touch down on the rack's wall (bench/RESULTS.md, 2026-12-18, ninth
    session)."""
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

    def _free_table_spot(
        self, model: Any, name: str, local: np.ndarray, xy: np.ndarray, yaw: float
    ) -> np.ndarray:
        """``xy``, or the nearest spot clear of the other objects as tracked now, inside
        the scanned table (its opaque Gaussians' 5th-95th percentile)."""
        bounds = model.extent_xy(5.0)
        others = others_points(self.rt, name, np.append(xy, 0.0), radius=0.6)
        others = others[others[:, 2] > model.table_z + 0.005]
        taken = occupied_points(self.rt.belief.occupied_spots, self.rt.clock.now())
        # out to 48 cm (12 rings of 4 cm): places found taken by touch (each footprint
        # turned four ways) and a mis-tracked neighbour can fill a 24 cm search
        # (bench/RESULTS.md, 2026-12-18, seventh session)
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
        held = self.rt.belief.held
        if held is None:
            raise JobFailed("nothing is held (grasp first)")
        model = self.rt.services["scene_model"]
        robot, gripper = self.rt.service("robot"), self.rt.service("gripper")
        planner = robot.planner.scaled(p.speed_scale) if p.speed_scale else robot.planner
        name, T_tcp_obj = held.name, held.T_tcp_obj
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
            pre = offset_pose(T_tcp, dz_world=p.approach)
            deepest = offset_pose(T_tcp, dz_world=-p.guard_below) if p.guarded else T_tcp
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
                    # instead of the same spot turned, which meets the same obstacle and
                    # ends the place with the object still held (bench/RESULTS.md,
                    # 2026-12-18, eighth session)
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
            up by the approach height before the next one's move: a joint move from down
            there can swing an object held by a tilted grasp through the table."""
            return [
                (
                    "rise",
                    lambda: robot.execute(
                        planner.linear_move(
                            robot.state().q,
                            offset_pose(robot.kin.fk(robot.state().q), dz_world=p.approach),
                        ),
                        "rise",
                    ),
                )
            ]

        return StepsJob(f"place {name} on {p.onto}", attempts, self.rt.jobs, rise)

    def _remember_taken(self, k: int, early: float, why: str) -> None:
        """A touch-down on the table met something well above it: that place is taken
        by something tracking does not show there (an object whose estimate is far off its
        truth), and a free spot chosen by the tracked objects alone would be chosen there
        again. Until ``OCCUPIED_FOR_S``, the footprint tried there is an obstacle for the
        next free spot (bench/RESULTS.md, 2026-12-18, seventh session)."""
        T = self._goals[k]
        pts = self._local @ T[:3, :3].T + T[:3, 3]
        pts[:, 2] = self._support + early  # above the table: kept by the height filter
        now = self.rt.clock.now()
        spots = self.rt.belief.occupied_spots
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
                            offset_pose(T_tcp, dz_world=p.guard_above),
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
                            offset_pose(T_tcp, dz_world=-self._below),
                            into_contact=True,
                        ),
                        "touch down",
                    ),
                ),
                ("contact", lambda: Check("contact", touched)),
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
            return Check("near the surface", lambda: None)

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
        belief = self.rt.belief
        belief.held = None
        blackboard.write("/held", {})
        # the target as tracked when the place was planned (None on the table)
        target = None if self._T_target is None else self._T_target.copy()
        placed = Placement(self._name, self._on, self._goal.copy(), target)
        # the tracker's next frame starts from where the object was put down, and the
        # robot remembers it (see object_pose); verify notes where tracking then sees it
        belief.hints[self._name] = self._goal.copy()
        belief.put_down[self._name] = PutDown(self._goal.copy())
        svc = self.rt.services.get("tracking")
        if svc is not None and self._on != "table":  # on or in it: not 'one place' with it
            svc.rests_on(self._name, self._on, self._goal.copy())
        belief.last_placement = placed
        blackboard.write("/placed", placed.record())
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
