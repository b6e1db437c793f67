"""Grasp planning on an object's Gaussians: candidates, their order, and the ones the arm
can reach.

:func:`grasp_candidates` samples antipodal pairs on the object's surface points
(:mod:`pogs_bt.perception.grasping.antipodal`), with top-down section grasps and a
wider cone where the first cone gives too few; :class:`GraspPlanner` keeps those the
arm reaches, with their pre-grasp above the table, as TCP poses ``T_world_tcp``. The
grip helpers say when two TCP poses are the same grip for a parallel gripper (the
fingers turned half round about the approach) and how far a correction of the object
moves a planned grasp.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from pogs_bt.geometry import pose_error
from pogs_bt.manipulation.steps import offset_pose

# a parallel gripper's half turn about its approach (tool z): the same grip
HALF_TURN = np.diag([-1.0, -1.0, 1.0, 1.0])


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
    """The grasps to try, best first: antipodal pairs within ``cone_deg``; where fewer
    than ``want``, with ``sections``, top-down grasps across the narrow side slice by
    slice, then pairs within ``wider_cone_deg``. Sections come before the wider cone:
    they held more often in the simulator (``bench/grasp_hold.py``, RESULTS).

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
    return T_world_tcp @ HALF_TURN


def grasp_shift(D: np.ndarray, T_world_tcp: np.ndarray) -> tuple[float, float]:
    """How far (m) and how much (deg) a correction ``D`` of the object (world frame)
    moves the grasp ``T_world_tcp`` planned on it, the fingers turned half round about
    the approach counting as the same grasp."""
    moved_to = same_grip_nearest(D @ T_world_tcp, T_world_tcp)
    dt, dr = pose_error(moved_to, T_world_tcp)
    return float(dt), float(np.degrees(dr))


def interpenetrates(
    points: np.ndarray, others: np.ndarray, within: float = 0.01, fraction: float = 0.1
) -> bool:
    """Do ``fraction`` of an object's Gaussian means lie within ``within`` (m) of another
    object's? Then its estimate is inside or under that object, not merely beside it (an
    object next to a neighbour, whose grasps are blocked there for real, must not be
    refuted for it)."""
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


@dataclass(frozen=True)
class GraspSettings:
    """What planning needs of a ``grasp``: how many reachable candidates (``candidates``),
    the pre-grasp distance (m, along the approach), the samplers' cones (deg), whether to
    add section grasps, and the order (``rank_by``)."""

    candidates: int
    pre_grasp: float
    cone_deg: float
    wider_cone_deg: float
    sections: bool
    rank_by: str


@dataclass
class ObjectSurface:
    """An object at one pose: its surface points and normals, and its neighbours' points
    near it (world frame, m)."""

    points: np.ndarray
    normals: np.ndarray
    obstacles: np.ndarray

    @property
    def centre(self) -> np.ndarray:
        return self.points.mean(0)


@dataclass
class GraspPlan:
    """The grasps on an object at one pose: every candidate (best first) and the chosen
    ones with the TCP pose ``T_world_tcp`` to use (reachable, pre-grasp above the table)."""

    surface: ObjectSurface
    grasps: list[Any]
    chosen: list[tuple[Any, np.ndarray]]


class GraspPlanner:
    """Plans grasps on one object for one arm.

    ``surface(T_world_obj)`` gives the object's :class:`ObjectSurface` at a pose (the
    scene model's Gaussians, the neighbours where they are now); ``joints()`` the arm's
    joints now, from which reachability is judged (a grasp or its half turn about the
    approach, whichever the arm reaches with less joint motion)."""

    def __init__(
        self,
        kin: Any,
        joints: Callable[[], np.ndarray],
        surface: Callable[[np.ndarray], ObjectSurface],
        table_z: float,
        stroke: float,
        settings: GraspSettings,
    ) -> None:
        self.kin, self.joints, self.surface = kin, joints, surface
        self.table_z, self.stroke, self.settings = table_z, stroke, settings

    def plan(self, T_world_obj: np.ndarray, seed: int) -> GraspPlan:
        """Grasps on the object at ``T_world_obj``: at most ``candidates`` chosen."""
        s = self.settings
        surface = self.surface(T_world_obj)
        grasps = grasp_candidates(
            surface.points,
            surface.normals,
            surface.obstacles,
            self.table_z,
            self.stroke,
            s.candidates,
            s.cone_deg,
            s.wider_cone_deg,
            s.sections,
            seed=seed,
            rank_by=s.rank_by,
        )
        chosen = []
        for g in grasps:
            T = self.reachable(g.T_world_tcp)
            if T is None:
                continue
            pre = offset_pose(T, dz_tool=-s.pre_grasp)
            # a grasp approached from below starts its pre-grasp under the table
            if self.above_table(pre) and self.reachable(pre) is not None:
                chosen.append((g, T))
            if len(chosen) >= s.candidates:
                break
        return GraspPlan(surface, grasps, chosen)

    def reachable(self, T_world_tcp: np.ndarray) -> np.ndarray | None:
        """``T_world_tcp`` or its half turn about the approach, whichever the arm reaches
        with less joint motion from where it is; None where it reaches neither."""
        q = self.joints()
        best = None
        for cand in (T_world_tcp, T_world_tcp @ HALF_TURN):
            try:
                sol = self.kin.ik_nearest(cand, q)
            except Exception:
                continue
            cost = float(np.abs(sol - q).sum())
            if best is None or cost < best[0]:
                best = (cost, cand)
        return None if best is None else best[1]

    def above_table(self, T_world_tcp: np.ndarray, margin: float = 0.02) -> bool:
        """The TCP and both open fingertips (half the stroke out along the closing axis,
        as the motion safety check models them) clear the table by ``margin`` (m)."""
        T = T_world_tcp
        tips_z = T[2, 3] + np.array([0.0, 1.0, -1.0]) * (self.stroke / 2) * T[2, 1]
        return bool((tips_z >= self.table_z + margin).all())

    def blocked_only_by_neighbours(self, surface: ObjectSurface) -> bool:
        """No grasp as planned, yet grasps there are without the neighbours, each into
        one, and the object's points lie inside another's: the estimate is inside or
        under another object (not where it can be grasped from; likely not where it is)."""
        from pogs_bt.perception.grasping.antipodal import GripperGeometry, sample_grasps

        return interpenetrates(surface.points, surface.obstacles) and bool(
            sample_grasps(
                surface.points,
                surface.normals,
                np.zeros((0, 3)),
                self.table_z,
                GripperGeometry(stroke=self.stroke),
            )
        )
