"""Placing a held object: where it goes and the steps that put it there.

The goal is computed from the poses at planning time: on or in a target object, the
held object's footprint centred over the target's, or at a spot on the table (the scan
position, or the nearest spot clear of other objects). Candidates turn the object about
the vertical (aligned major axes first); each goes to a pre-place above the goal, is
lowered (guarded: slowly, until contact), released and backed out. A table spot where
a touch-down met something well above the surface is remembered as taken for
``OCCUPIED_FOR_S``, since tracking does not show what stands there.

Poses are 4x4 matrices in the world frame unless named otherwise (``T_tcp_obj``: the
object in the TCP's frame); metres and radians.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np

from pogs_bt.geometry import rot_z, yaw_of
from pogs_bt.jobs import Job, JobFailed
from pogs_bt.manipulation.steps import Check, Step, StepsJob, offset_pose
from pogs_bt.motion.trajectory import PlanningError

OCCUPIED_FOR_S = 120.0  # how long a place a touch-down found taken stays taken, s


def footprint_centre(points_local: np.ndarray) -> np.ndarray:
    """The middle of an object's footprint in its own frame (x, y halfway between the
    2nd and 98th percentiles of its Gaussians): what a place centres over the middle of
    the target's. An object's frame origin is where its Gaussians are densest, not its
    middle, and a long object in a container that fits it closely has little to spare at
    either end: centred on the origins, its end can touch down on the container's wall."""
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
    A person may have left something on the spot wanted: put there, the object would land
    on it (or, unguarded, go into it)."""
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


def occupied_points(spots: list[tuple[float, np.ndarray]], now: float) -> np.ndarray:
    """The footprints (world points, (N, 3)) of table places a touch-down found taken in
    the last ``OCCUPIED_FOR_S`` seconds (``spots``: (time s, points)): obstacles for
    :func:`free_spot` that tracking does not show."""
    recent = [pts for t, pts in spots if now - t < OCCUPIED_FOR_S]
    return np.vstack(recent) if recent else np.zeros((0, 3))


def remember_occupied(spots: list[tuple[float, np.ndarray]], pts: np.ndarray, now: float) -> None:
    """Add the footprint ``pts`` (world, (N, 3)) found taken at ``now`` (s) to ``spots``
    in place, dropping those older than ``OCCUPIED_FOR_S`` so a long run's list stays
    short."""
    spots[:] = [(t, p) for t, p in spots if now - t < OCCUPIED_FOR_S]
    spots.append((now, pts))


def _wrap(a: float) -> float:
    """The angle ``a`` (rad) wrapped into [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def in_frame(points: np.ndarray, T_world_obj: np.ndarray) -> np.ndarray:
    """World points ((N, 3)) in the frame of ``T_world_obj``."""
    return (points - T_world_obj[:3, 3]) @ T_world_obj[:3, :3]


@dataclass
class TableView:
    """The table as a place sees it, read when asked (tracking moves on meanwhile)."""

    z: float  # the table's height, m
    bounds: Callable[[], tuple[np.ndarray, np.ndarray]]  # where a footprint may go, xy (lo, hi)
    others: Callable[[np.ndarray], np.ndarray]  # other objects' points near an xy (world)
    occupied: list[tuple[float, np.ndarray]]  # places found taken: (time s, points); updated
    now: Callable[[], float]  # the run's clock, s


@dataclass
class PlaceState:
    """What one place job learns as it runs; the behaviour records it when the job ends."""

    xy: np.ndarray  # where the object goes now (table: its frame; target: its middle), m
    below: float  # how far under the believed surface the next touch-down goes, m
    goals: list[np.ndarray] = field(default_factory=list)  # T_world_obj of each candidate
    goal: np.ndarray | None = None  # T_world_obj of the candidate tried last
    spot_taken: str = ""  # why the last touch-down found the table spot taken ('' if not)
    touched_at: float | None = None  # contact height above the goal's TCP height, m


@dataclass(frozen=True)
class Candidate:
    """One way to put the object down: goal ``k`` of :class:`PlaceState`, turned by
    ``turn`` (rad) from the planned yaw, with its TCP goal and pre-place (world)."""

    k: int
    turn: float
    T_tcp: np.ndarray
    pre: np.ndarray


class PlacePlanner:
    """Plans one place of the held object and makes its job.

    ``p``: the ``place`` behaviour's parameters; ``robot``: the arm; ``planner``: the
    motion planner at the place's speed; ``release``: starts opening the gripper (a job);
    ``emit``: records a domain event. The object ``name`` is held at ``T_tcp_obj``;
    ``local`` holds its Gaussians in its own frame ((N, 3), m). Aim first
    (:meth:`aim_on_table` or :meth:`aim_on_target`), then :meth:`make_job`.
    """

    def __init__(
        self,
        p: Any,
        robot: Any,
        planner: Any,
        release: Callable[[], Job],
        table: TableView,
        emit: Callable[..., None],
        name: str,
        T_tcp_obj: np.ndarray,
        local: np.ndarray,
    ) -> None:
        self.p, self.robot, self.planner = p, robot, planner
        self.release, self.table, self.emit = release, table, emit
        self.name, self.on, self.T_tcp_obj, self.local = name, p.onto, T_tcp_obj, local
        self.slow = planner.scaled(p.guard_speed_scale * planner.speed_scale)
        self.bottom = float(np.percentile(local[:, 2], 1))
        self.q_now = robot.state().q
        self.yaw_now = yaw_of(robot.kin.fk(self.q_now) @ T_tcp_obj)
        self.state = PlaceState(xy=np.zeros(2), below=p.guard_below)
        self.support = 0.0  # height of the surface under the goal, m
        self.yaw = 0.0  # the goal's yaw before a candidate's turn, rad
        self.own_middle = np.zeros(2)  # the point of the object put over the goal's xy
        self.job: StepsJob | None = None

    # -- the goal ------------------------------------------------------------------
    def aim_on_table(self, T_world_obj: np.ndarray, xy: list[float] | None) -> None:
        """On the table at ``xy`` (default: where the object was scanned, at
        ``T_world_obj``) turned as scanned; at the nearest free spot when asked."""
        self.state.xy = np.asarray(xy if xy is not None else T_world_obj[:2, 3], float)
        self.support = self.table.z
        self.yaw = yaw_of(T_world_obj)
        if self.p.free_spot:
            self.state.xy = self.free_table_spot(self.state.xy, self.yaw)

    def aim_on_target(
        self, T_target: np.ndarray, points: np.ndarray, own_surface: np.ndarray
    ) -> None:
        """On or in the target at ``T_target`` (its Gaussians ``points``, world): the
        middle of the held object's footprint (``own_surface``: its surface Gaussians in
        its own frame) over the middle of the target's, on the top of the target's
        Gaussians there; the major axes aligned when asked."""
        middle = footprint_centre(in_frame(points, T_target))
        self.state.xy = T_target[:2, :2] @ middle + T_target[:2, 3]
        support = support_height(points, self.state.xy)
        self.support = float(points[:, 2].max()) if support is None else support
        self.yaw = yaw_of(T_target) if self.p.align else self.yaw_now
        self.own_middle = footprint_centre(own_surface)

    def free_table_spot(self, xy: np.ndarray, yaw: float) -> np.ndarray:
        """``xy``, or the nearest spot clear of the other objects as tracked now and of
        the places found taken, inside the table's bounds."""
        bounds = self.table.bounds()
        others = self.table.others(xy)
        others = others[others[:, 2] > self.table.z + 0.005]
        taken = occupied_points(self.table.occupied, self.table.now())
        # out to 48 cm (12 rings of 4 cm): places found taken by touch (each footprint
        # turned four ways) and a mis-tracked neighbour can fill a smaller search
        spot = free_spot(self.local, np.vstack([others, taken]), xy, yaw, bounds, rings=12)
        if spot is None:
            raise JobFailed(f"no clear spot on the table for {self.name} near {np.round(xy, 3)}")
        if np.linalg.norm(spot - xy) > 1e-9:
            self.emit(
                "spot_taken",
                object=self.name,
                wanted=xy.round(3).tolist(),
                chose=spot.round(3).tolist(),
            )
        return spot

    def goal_at(self, xy: np.ndarray, turn: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(object goal ``T_world_obj``, TCP goal, pre-place) at ``xy`` turned by ``turn``
        (rad); raises PlanningError where the arm cannot reach them."""
        p = self.p
        T_goal = np.eye(4)
        T_goal[:3, :3] = rot_z(self.yaw + turn)
        T_goal[:3, 3] = [xy[0], xy[1], self.support - self.bottom + (0.0 if p.guarded else p.drop)]
        T_goal[:2, 3] -= T_goal[:2, :2] @ self.own_middle
        T_tcp = T_goal @ np.linalg.inv(self.T_tcp_obj)
        pre = offset_pose(T_tcp, dz_world=p.approach)
        deepest = offset_pose(T_tcp, dz_world=-p.guard_below) if p.guarded else T_tcp
        try:
            self.robot.kin.ik_nearest(pre, self.q_now)
            self.robot.kin.ik_nearest(deepest, self.q_now)
        except Exception as exc:
            raise PlanningError(f"{self.name} at {np.round(xy, 3)} unreachable: {exc}") from exc
        return T_goal, T_tcp, pre

    def make_job(self, track: Any) -> StepsJob:
        """The place's job: the reachable candidates, each rising first after one that
        got down to the surface (``track``: where sub-jobs are registered)."""
        p = self.p
        # the major axis has no direction: of yaw and yaw + pi take the one nearer now
        if p.align and abs(_wrap(self.yaw + math.pi - self.yaw_now)) < abs(
            _wrap(self.yaw - self.yaw_now)
        ):
            self.yaw += math.pi
        # yaws to try, preferred first: aligned (the axis has no direction: +pi too); on
        # the table any yaw will do, the scan's first
        on_table = self.on == "table"
        turns = (0.0, math.pi, math.pi / 2, -math.pi / 2) if on_table else (0.0, math.pi)
        attempts: list[Callable[[], list[Step]]] = []
        for turn in turns:
            try:
                T_goal, T_tcp, pre = self.goal_at(self.state.xy, turn)
            except PlanningError:
                continue
            self.state.goals.append(T_goal)
            candidate = Candidate(len(self.state.goals) - 1, turn, T_tcp, pre)
            attempts.append(partial(self._candidate_steps, candidate, on_table and p.free_spot))
        if not attempts:
            raise JobFailed(f"no reachable way to put {self.name} on {self.on}")
        self.state.goal = self.state.goals[0]
        self.job = StepsJob(f"place {self.name} on {self.on}", attempts, track, self._rise)
        return self.job

    # -- the steps -----------------------------------------------------------------
    def _candidate_steps(self, c: Candidate, move_off_taken: bool) -> list[Step]:
        """The candidate's steps, made when it starts. With ``move_off_taken``, after a
        touch-down that met something standing there, the candidate goes to the nearest
        spot clear of it too (it is remembered as taken) instead of the same spot turned,
        which meets the same obstacle and ends the place with the object still held."""
        T_tcp, pre = c.T_tcp, c.pre
        st = self.state
        if move_off_taken and st.spot_taken:
            try:
                st.xy = self.free_table_spot(st.xy, self.yaw)
            except JobFailed as exc:
                raise JobFailed(f"{st.spot_taken}; then {exc}") from None
            st.spot_taken = ""
            st.goals[c.k], T_tcp, pre = self.goal_at(st.xy, c.turn)
        st.goal = st.goals[c.k]
        st.touched_at = None
        robot, planner = self.robot, self.planner
        return [
            (
                "to pre-place",
                lambda: robot.execute(planner.pose_move(robot.state().q, pre), "pre-place"),
            ),
            ("near the surface", self._near_surface),
            *self._lowering(c.k, T_tcp),
            ("release", self.release),
            (
                "retreat",
                lambda: robot.execute(planner.linear_move(robot.state().q, pre), "retreat"),
            ),
        ]

    def _near_surface(self) -> Job:
        """From here a failed candidate rises before the next (StepsJob's recover)."""
        if self.job is not None:
            self.job.contact = True
        return Check("near the surface", lambda: None)

    def _lowering(self, k: int, T_tcp: np.ndarray) -> list[Step]:
        """Down to the goal: one linear move, or (guarded) a lower to ``guard_above`` over
        it and a slow touch-down to ``below`` under it, both stopping at contact, then the
        check of where contact came."""
        p, robot, planner = self.p, self.robot, self.planner
        if not p.guarded:
            return [
                (
                    "lower",
                    lambda: robot.execute(planner.linear_move(robot.state().q, T_tcp), "lower"),
                )
            ]
        touch: dict[str, Job] = {}

        def lower() -> Any:  # guarded too: for a belief worse than guard_above
            above = offset_pose(T_tcp, dz_world=p.guard_above)
            return planner.linear_move(robot.state().q, above, into_contact=True)

        def down() -> Any:
            under = offset_pose(T_tcp, dz_world=-self.state.below)
            return self.slow.linear_move(robot.state().q, under, into_contact=True)

        return [
            ("lower", partial(self._guarded, touch, "lower", lower, "lower")),
            ("touch down", partial(self._guarded, touch, "down", down, "touch down")),
            ("contact", lambda: Check("contact", partial(self._touched, touch, k, T_tcp))),
        ]

    def _guarded(self, touch: dict[str, Job], key: str, make: Callable[[], Any], name: str) -> Job:
        """Start the guarded move ``make()`` (stopping at ``contact_force``), kept as
        ``touch[key]`` for the contact check."""
        job = self.robot.execute(make(), name, stop_at_force=self.p.contact_force)
        touch[key] = job
        return job

    def _touched(self, touch: dict[str, Job], k: int, T_tcp: np.ndarray) -> str | None:
        """Why candidate ``k`` (TCP goal ``T_tcp``) must not release, or None: contact
        far above the believed surface (something else stands under the object), or no
        contact at all (the object is not where the hand believes it: the next candidate
        goes deeper)."""
        p = self.p
        results = [getattr(touch.get(key), "result", None) or {} for key in ("lower", "down")]
        hit = next((r for r in results if r.get("contact")), None)
        if hit is not None:
            # from where the contact began: a fast lower stops a little further on
            q = hit.get("q_contact", self.robot.state().q)
            early = float(self.robot.kin.fk(q)[2, 3] - T_tcp[2, 3])
            if early > p.max_early_contact:
                why = (
                    f"touched something {100 * early:.1f} cm above the surface "
                    "under the goal: not released there"
                )
                if self.on == "table":
                    self._remember_taken(k, early, why)
                return why
            self.state.touched_at = early
            return None
        why = (
            f"no contact down to {100 * self.state.below:.0f} cm under the believed "
            "surface: the object is not where the hand believes it, not released"
        )
        self.state.below = min(self.state.below + p.guard_below, p.guard_below_max)
        return why

    def _remember_taken(self, k: int, early: float, why: str) -> None:
        """A touch-down on the table met something ``early`` (m) above it: that place is
        taken by something tracking does not show there (an object whose estimate is far
        off), and a free spot chosen by the tracked objects alone would be chosen there
        again. Until ``OCCUPIED_FOR_S``, the footprint tried there is an obstacle for the
        next free spot."""
        T = self.state.goals[k]
        pts = self.local @ T[:3, :3].T + T[:3, 3]
        pts[:, 2] = self.support + early  # above the table: kept by the height filter
        remember_occupied(self.table.occupied, pts, self.table.now())
        self.state.spot_taken = why
        self.emit("spot_occupied", object=self.name, xy=T[:2, 3].round(3).tolist())

    def _rise(self) -> list[Step]:
        """After a candidate that got down to the surface and kept the object: straight
        up by the approach height before the next one's move: a joint move from down
        there can swing an object held by a tilted grasp through the table."""
        robot, planner = self.robot, self.planner

        def up() -> Any:
            q = robot.state().q
            return planner.linear_move(q, offset_pose(robot.kin.fk(q), dz_world=self.p.approach))

        return [("rise", lambda: robot.execute(up(), "rise"))]
