"""What touch said an object is not: places (and poses) where a grasp planned on the
object's estimate closed on nothing, remembered for a while.

Without this a search finds the same look-alike again (seen: the iron "found" at 0.56
confidence 45 cm from where it was, and grasped at until the loop gave up). The tracker
(:meth:`~pogs_bt.perception.tracking.tracker.Tracker.refute`) records them; its search
keeps off them and, while an object is doubted, also looks under other estimates.

numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pogs_bt.geometry import yaw_of


@dataclass(frozen=True)
class Refutation:
    t: float  # s, when touch said so
    xyz: np.ndarray  # the place (world)
    yaw: float | None  # rad: the refuted estimate's yaw; None: the whole place
    radius: float  # m
    yaw_window_deg: float


class Refutations:
    """Per object name, what was refuted, each valid for ``valid_s``."""

    def __init__(self, valid_s: float):
        self.valid_s = valid_s
        self._by_name: dict[str, list[Refutation]] = {}

    def add(self, name: str, where: np.ndarray, t: float, radius: float, yaw_deg: float) -> None:
        """``where``: a 4x4 pose (only that pose is refuted: a place within ``radius``
        and a yaw within ``yaw_deg``) or a point (the whole place within ``radius``)."""
        where = np.asarray(where, float)
        if where.shape == (4, 4):
            xyz, yaw = where[:3, 3].copy(), yaw_of(where)
        else:
            xyz, yaw = where[:3].copy(), None
        self._by_name.setdefault(name, []).append(Refutation(t, xyz, yaw, radius, yaw_deg))

    def doubted(self, name: str, t: float) -> bool:
        """Was the object refuted within ``valid_s`` of ``t``?"""
        return any(t - r.t <= self.valid_s for r in self._by_name.get(name, ()))

    def refutes(self, name: str, T_world_obj: np.ndarray, t: float) -> bool:
        """Is this pose within the radius of a refuted place and, where a pose was
        refuted, within its yaw window? A grasp planned on an estimate 15 degrees off
        the truth closes on air beside a thin handle while the object is there, and
        banning the whole place sent the search to a look-alike (jigsaw, seen)."""
        for r in self._by_name.get(name, ()):
            if t - r.t > self.valid_s:
                continue
            if float(np.linalg.norm(T_world_obj[:2, 3] - r.xyz[:2])) >= r.radius:
                continue
            if r.yaw is None:
                return True
            off = abs(math.remainder(yaw_of(T_world_obj) - r.yaw, 2 * math.pi))
            if off < math.radians(r.yaw_window_deg):
                return True
        return False
