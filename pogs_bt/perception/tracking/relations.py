"""How two tracked objects stand to each other: in one place (impossible for solids),
touching, one on or inside the other, or resting on the table.

The tracker's checks on an estimate or a search hypothesis against the others
(:class:`~pogs_bt.perception.tracking.tracker.Tracker`) rest on these: two estimates in
one place mean one has slid onto the other's points; a hypothesis floating over
nothing is not where an object at rest can be. Poses are ``T_world_obj`` of the objects
indexed ``g`` and ``h`` (their order in the tracker); shapes are the scan's
(:class:`~pogs_bt.perception.tracking.object_shapes.ObjectShapes`).

numpy only.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from pogs_bt.perception.tracking.config import RestSettings
from pogs_bt.perception.tracking.object_shapes import ObjectShapes


class ObjectRelations:
    """Geometric relations between objects, and what the robot put on what."""

    def __init__(self, shapes: ObjectShapes, config: RestSettings, table_z: float):
        self.shapes = shapes
        self.cfg = config
        self.table_z = table_z
        # object -> (the object it was put on or in, where each was then: xy); see put_on
        self._resting: dict[int, tuple[int, np.ndarray, np.ndarray]] = {}
        self.news: set[int] = set()  # objects put down since the tracker's last step

    # --- what the robot did -------------------------------------------------------------
    def put_on(self, g: int, T_g: np.ndarray, h: int, T_h: np.ndarray) -> None:
        """The robot put g (at ``T_g``) on or in h (at ``T_h``): the two are not 'one
        place' while both stay within ``rest_radius`` of where they were then. Geometry
        alone did not say so: a shoe in its rack, tracked 17 degrees tilted, reached
        below the rack's floor and was declared lost at 0.74 confidence, then searched
        16 cm away."""
        self._resting[g] = (h, np.asarray(T_g)[:2, 3].copy(), np.asarray(T_h)[:2, 3].copy())
        self.news.add(g)

    def picked_up(self, g: int) -> None:
        """g is in the gripper: no longer resting where it was put."""
        self._resting.pop(g, None)

    # --- relations ----------------------------------------------------------------------
    def overlap(self, g: int, T_g: np.ndarray, h: int, T_h: np.ndarray) -> bool:
        """Would objects g and h at these poses be in one place? (cores closer than their
        radii, heights overlapping by more than half the lower one; stacked is fine, and
        so is one standing inside the other: its bottom clearly above the other's and on
        the other's floor. A shoe put in a shoe rack stands 1 cm up, inside the rack's
        walls, and was declared lost there at 0.70 confidence until a search moved it
        20 cm off; an estimate slid onto a neighbour's points floats over no floor.)"""
        (ra, za0, za1), (rb, zb0, zb1) = self.shapes.core[g], self.shapes.core[h]
        pa, pb = T_g[:3, 3], T_h[:3, 3]
        if np.linalg.norm(pa[:2] - pb[:2]) >= ra + rb or self.stacked(g, T_g, h, T_h):
            return False
        lo, hi = max(pa[2] + za0, pb[2] + zb0), min(pa[2] + za1, pb[2] + zb1)
        return hi - lo > 0.5 * min(za1 - za0, zb1 - zb0)

    def near(self, g: int, T_g: np.ndarray, h: int, T_h: np.ndarray) -> bool:
        """Would their footprints touch (centres closer than half their longer sides),
        neither resting on or inside the other? A weak estimate's place is uncertain: a
        hypothesis this near it contests it (:meth:`ObjectSearch.contested`)."""
        c_g = self.shapes.centre(g, T_g)
        c_h = self.shapes.centre(h, T_h)
        if np.linalg.norm(c_g[:2] - c_h[:2]) >= self.shapes.reach[g] + self.shapes.reach[h]:
            return False
        return not self.stacked(g, T_g, h, T_h)

    def stacked(self, g: int, T_g: np.ndarray, h: int, T_h: np.ndarray) -> bool:
        """One resting on or standing inside the other, either way: not sharing a place."""
        return (
            self.rests(g, T_g, h, T_h)
            or self.rests(h, T_h, g, T_g)
            or self.inside(g, T_g, h, T_h)
            or self.inside(h, T_h, g, T_g)
        )

    def rests(self, g: int, T_g: np.ndarray, h: int, T_h: np.ndarray) -> bool:
        """Was g put on h (:meth:`put_on`), and are both still about where they were?"""
        entry = self._resting.get(g)
        if entry is None or entry[0] != h:
            return False
        r = self.cfg.rest_radius
        return bool(
            np.linalg.norm(T_g[:2, 3] - entry[1]) < r and np.linalg.norm(T_h[:2, 3] - entry[2]) < r
        )

    def inside(self, g: int, T_g: np.ndarray, h: int, T_h: np.ndarray) -> bool:
        """Does g stand on h's floor: its bottom ``inside_step`` or more above h's, and
        h's points under g's centre topping out at g's bottom (within
        ``support_tolerance``)?"""
        pts_g = self.shapes.points_at(g, T_g)
        bottom_g = float(np.percentile(pts_g[:, 2], 2))
        pts_h = self.shapes.points_at(h, T_h)
        if bottom_g - float(np.percentile(pts_h[:, 2], 2)) < self.cfg.inside_step:
            return False
        column = pts_h[np.linalg.norm(pts_h[:, :2] - T_g[:2, 3], axis=1) < 0.03]
        if len(column) < 3:
            return False
        return abs(float(np.percentile(column[:, 2], 95)) - bottom_g) <= self.cfg.support_tolerance

    def supported(self, g: int, T: np.ndarray, others: Iterable[tuple[int, np.ndarray]]) -> bool:
        """Could object g rest at pose T? Its bottom (2nd percentile of its points' height)
        is at the table, or at the top of one of ``others`` (index, pose) whose footprint
        it is over: without this, stereo points the arm leaves unexplained can hold a
        search result in mid-air, where every grasp closes on nothing."""
        pts = self.shapes.points_at(g, T)
        bottom = float(np.percentile(pts[:, 2], 2))
        tol = self.cfg.support_tolerance
        if abs(bottom - self.table_z) <= tol:
            return True
        centre = pts[:, :2].mean(0)
        for h, T_h in others:
            if h == g:
                continue
            below = self.shapes.points_at(h, T_h)
            lo, hi = below[:, :2].min(0) - 0.02, below[:, :2].max(0) + 0.02
            over = bool(((centre >= lo) & (centre <= hi)).all())
            if over and abs(bottom - float(np.percentile(below[:, 2], 98))) <= tol:
                return True
        return False
