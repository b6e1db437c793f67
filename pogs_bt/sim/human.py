"""The scripted human: moves objects between resets, turns a held tool, moves the target.

Every motion is continuous on the simulated clock at hand-like speed (lift a few
centimetres, carry, turn, set down), never a teleport. Tier 1 keeps yaw changes
within ±90 degrees and the target platform in the table plane; tier 2 allows any
yaw and lifts/tilts the platform in 3D. New positions lie on the table, inside
the static camera's view and clear of other objects.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from pogs_bt.geometry import yaw_of, yaw_pose
from pogs_bt.sim.scene import SimObject


@dataclass
class _Motion:
    obj: SimObject
    start: np.ndarray
    goal: np.ndarray
    t0: float
    duration: float
    lift: float
    on_done: Callable[[], None] | None = None
    apply: Callable[[np.ndarray], None] | None = None  # set: moves a held tool (T_tcp_obj)


@dataclass
class HumanScript:
    """Scripted perturbations; ``step`` is registered on the simulated clock."""

    rng: np.random.Generator
    hand_speed: float = 0.25  # m/s
    turn_speed: float = 1.2  # rad/s
    lift: float = 0.05  # m
    motions: list[_Motion] = field(default_factory=list)
    log: list[dict] = field(default_factory=list)

    @property
    def busy(self) -> bool:
        return bool(self.motions)

    def _duration(self, start: np.ndarray, goal: np.ndarray) -> float:
        dist = float(np.linalg.norm(goal[:3, 3] - start[:3, 3]))
        dyaw = abs((yaw_of(goal) - yaw_of(start) + math.pi) % (2 * math.pi) - math.pi)
        return max(1.5, dist / self.hand_speed + dyaw / self.turn_speed + 0.6)

    def move(
        self,
        obj: SimObject,
        goal: np.ndarray,
        now: float,
        lift: float | None = None,
        on_done: Callable[[], None] | None = None,
    ) -> float:
        start = obj.T_world_obj.copy()
        duration = self._duration(start, goal)
        t0 = max([now] + [m.t0 + m.duration for m in self.motions])  # one hand: one at a time
        self.motions.append(
            _Motion(obj, start, goal, t0, duration, self.lift if lift is None else lift, on_done)
        )
        self.log.append(
            {
                "t": t0,
                "object": obj.label,
                "duration": duration,
                "goal": goal[:3, 3].tolist(),
                "yaw": yaw_of(goal),
            }
        )
        return t0 + duration

    def turn_in_gripper(
        self,
        obj: SimObject,
        T_tcp_obj: np.ndarray,
        angle: float,
        now: float,
        apply: Callable[[np.ndarray], None],
    ) -> float:
        """Turn a held tool about the grasp (TCP y) axis by ``angle``; ``apply`` sets T_tcp_obj."""
        duration = max(0.8, abs(angle) / self.turn_speed)
        start = T_tcp_obj.copy()
        c, s = math.cos(angle), math.sin(angle)
        Ry = np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1.0]])
        goal = Ry @ start
        self.motions.append(_Motion(obj, start, goal, now, duration, 0.0, None, apply))
        self.log.append({"t": now, "object": obj.label, "turn_deg": math.degrees(angle)})
        return now + duration

    def step(self, t_from: float, t_to: float) -> None:
        for m in list(self.motions):
            if t_to < m.t0:
                continue
            u = min(1.0, (t_to - m.t0) / m.duration)
            s = u * u * (3 - 2 * u)  # smooth start and stop
            T = _interpolate(m.start, m.goal, s)
            if m.apply is not None:
                m.apply(T)
            else:
                T[2, 3] += m.lift * math.sin(math.pi * u)
                m.obj.T_world_obj = T
            if u >= 1.0:
                self.motions.remove(m)
                if m.on_done is not None:
                    m.on_done()

    # --- sampling new poses -------------------------------------------------------------
    def sample_pose(
        self,
        obj: SimObject,
        others: list[SimObject],
        tier: int,
        in_view: Callable[[np.ndarray, float], bool],
        table_bounds: tuple[float, float, float, float],
        table_z: float,
        max_yaw: float = math.pi / 2,
        tries: int = 400,
    ) -> np.ndarray:
        """A new resting pose on the table, in view, not overlapping the others."""
        x0, y0, x1, y1 = table_bounds
        r = obj.footprint_radius
        yaw0 = yaw_of(obj.T_world_obj)
        for _ in range(tries):
            x = self.rng.uniform(x0 + r, x1 - r)
            y = self.rng.uniform(y0 + r, y1 - r)
            dyaw = (
                self.rng.uniform(-max_yaw, max_yaw)
                if tier == 1
                else self.rng.uniform(-math.pi, math.pi)
            )
            clear = all(
                np.hypot(x - o.T_world_obj[0, 3], y - o.T_world_obj[1, 3])
                > r + o.footprint_radius + 0.01
                for o in others
                if o is not obj
            )
            if clear and in_view(np.array([x, y, table_z]), r):
                return yaw_pose(x, y, table_z, yaw0 + dyaw)
        raise RuntimeError(f"no free place on the table for '{obj.label}' after {tries} tries")


def _interpolate(A: np.ndarray, B: np.ndarray, s: float) -> np.ndarray:
    """Translation lerp and rotation slerp (axis-angle of A^T B)."""
    T = np.eye(4)
    T[:3, 3] = (1 - s) * A[:3, 3] + s * B[:3, 3]
    R_rel = A[:3, :3].T @ B[:3, :3]
    angle = math.acos(max(-1.0, min(1.0, (np.trace(R_rel) - 1) / 2)))
    if angle < 1e-9:
        T[:3, :3] = A[:3, :3]
        return T
    axis = np.array(
        [R_rel[2, 1] - R_rel[1, 2], R_rel[0, 2] - R_rel[2, 0], R_rel[1, 0] - R_rel[0, 1]]
    )
    if np.linalg.norm(axis) < 1e-9:  # 180 degrees
        M = (R_rel + np.eye(3)) / 2
        axis = M[:, int(np.argmax(np.diag(M)))]
    axis = axis / np.linalg.norm(axis)
    a = angle * s
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    T[:3, :3] = A[:3, :3] @ (np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K)
    return T
