"""Planning the wrist-camera views of a scan: a hemisphere around the workspace centre.

Views come from a golden-angle spiral over an elevation band at a fixed radius, each
camera looking at the centre. The camera's roll about its optical axis is free, so
each view tries a few rolls until the arm can reach it: IK within the joint limits,
the TCP and finger tips above the table, inside the workspace box. Unreachable views
are dropped (with the reason). The rest are ordered to keep arm motion short: a
nearest-neighbour tour in joint space from the current joints, improved by 2-opt, with
the cost of a move taken as its largest joint change (what bounds a UR move's time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pogs_bt.motion.kinematics import URKinematics, invert
from pogs_bt.motion.safety import SafetyLimits, SafetyViolation, check_pose
from pogs_bt.perception.cameras import look_at


@dataclass(frozen=True)
class ScanView:
    T_world_camera: np.ndarray
    q: np.ndarray
    elevation_deg: float
    azimuth_deg: float


@dataclass
class ScanPlan:
    views: list[ScanView]
    dropped: list[tuple[np.ndarray, str]] = field(default_factory=list)
    joint_path: float = 0.0  # sum over moves of the largest joint change, rad

    @property
    def T_world_cameras(self) -> list[np.ndarray]:
        return [v.T_world_camera for v in self.views]


def hemisphere_eyes(
    centre: np.ndarray,
    n: int,
    radius: float,
    elevation_deg: tuple[float, float],
    phase: float = 0.0,
):
    """(eye, elevation rad, azimuth rad) of n views on a golden-angle spiral over the band."""
    lo, hi = (math.radians(e) for e in elevation_deg)
    for i in range(n):
        elev = lo + (hi - lo) * (i + 0.5) / n
        az = i * math.pi * (3 - math.sqrt(5)) + phase
        offset = np.array(
            [math.cos(elev) * math.cos(az), math.cos(elev) * math.sin(az), math.sin(elev)]
        )
        yield np.asarray(centre, float) + radius * offset, elev, az


def static_problem(
    kin: URKinematics, q: np.ndarray, limits: SafetyLimits, half_width: float
) -> str:
    """Why the arm may not stand at ``q`` (:func:`check_pose`), or '' where it may."""
    try:
        check_pose(q, kin, limits, half_width)
    except SafetyViolation as exc:
        return exc.limit
    return ""


def look_down_joints(
    kin: URKinematics,
    q0: np.ndarray,
    limits: SafetyLimits,
    half_width: float,
    centre: np.ndarray,
    distance: float,
    tilt_deg: float = 20.0,
) -> np.ndarray | None:
    """Joints that put the camera ``distance`` from ``centre``, looking down at it from
    ``tilt_deg`` towards the robot's base (at the origin), with any roll about the optical
    axis that is reachable and safe; None where no roll is. A close look before a grasp:
    from above, the object's top and sides are seen, and tilted towards the base the arm
    stays out of its own view."""
    centre = np.asarray(centre, float)
    towards = -centre[:2] / (np.linalg.norm(centre[:2]) + 1e-9)
    tilt = math.radians(tilt_deg)
    eye = np.array([*(centre[:2] + towards * distance * math.sin(tilt)), 0.0])
    eye[2] = centre[2] + distance * math.cos(tilt)
    T_camera_tcp = invert(kin.T_flange_camera) @ kin.T_flange_tcp
    for roll in (0.0, 90.0, -90.0, 180.0):
        T_tcp = look_at(eye, centre, math.radians(roll)) @ T_camera_tcp
        for q in kin.ik(T_tcp, q0):
            if not static_problem(kin, q, limits, half_width):
                return q
    return None


def _cost(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)))


def order_tour(q_start: np.ndarray, qs: list[np.ndarray], passes: int = 4) -> list[int]:
    """Nearest-neighbour tour from q_start through every q, then 2-opt (open path)."""
    n = len(qs)
    if n == 0:
        return []
    left = set(range(n))
    order: list[int] = []
    current = q_start
    while left:
        nxt = min(left, key=lambda i: _cost(current, qs[i]))
        order.append(nxt)
        left.remove(nxt)
        current = qs[nxt]
    pts = [q_start] + [qs[i] for i in order]
    for _ in range(passes):
        improved = False
        for i in range(1, len(pts) - 2):
            for j in range(i + 1, len(pts) - 1):
                before = _cost(pts[i - 1], pts[i]) + _cost(pts[j], pts[j + 1])
                after = _cost(pts[i - 1], pts[j]) + _cost(pts[i], pts[j + 1])
                if after < before - 1e-9:
                    pts[i : j + 1] = pts[i : j + 1][::-1]
                    order[i - 1 : j] = order[i - 1 : j][::-1]
                    improved = True
        if not improved:
            break
    return order


def path_cost(q_start: np.ndarray, qs: list[np.ndarray]) -> float:
    total, current = 0.0, q_start
    for q in qs:
        total += _cost(current, q)
        current = q
    return total


def plan_scan(
    kin: URKinematics,
    limits: SafetyLimits,
    centre: np.ndarray,
    q_start: np.ndarray,
    n_views: int = 35,
    radius: float = 0.45,
    elevation_deg: tuple[float, float] = (35.0, 75.0),
    finger_half_width: float = 0.0425,
    rolls_deg: tuple[float, ...] = (0.0, 90.0, -90.0, 180.0, 45.0, -45.0),
) -> ScanPlan:
    centre = np.asarray(centre, float)
    T_camera_flange = invert(kin.T_flange_camera)
    candidates: list[tuple[np.ndarray, np.ndarray, float, float]] = []
    dropped: list[tuple[np.ndarray, str]] = []
    for eye, elev, az in hemisphere_eyes(centre, n_views, radius, elevation_deg):
        best: tuple[np.ndarray, np.ndarray] | None = None
        why = "no IK solution within the joint limits"
        for roll in rolls_deg:
            T_cam = look_at(eye, centre, math.radians(roll))
            T_tcp = T_cam @ T_camera_flange @ kin.T_flange_tcp
            sols = kin.ik(T_tcp, q_start)
            for q in sols:
                reason = static_problem(kin, q, limits, finger_half_width)
                if not reason:
                    if best is None or _cost(q, q_start) < _cost(best[1], q_start):
                        best = (T_cam, q)
                    break
                why = f"safety: {reason}"
            if best is not None:
                break
        if best is None:
            dropped.append((look_at(eye, centre, 0.0), why))
        else:
            candidates.append((best[0], best[1], math.degrees(elev), math.degrees(az) % 360))
    order = order_tour(q_start, [c[1] for c in candidates])
    views = [
        ScanView(candidates[i][0], candidates[i][1], candidates[i][2], candidates[i][3])
        for i in order
    ]
    return ScanPlan(views, dropped, path_cost(q_start, [v.q for v in views]))
