"""How squarely a parallel-jaw gripper's pads would meet an object, and how surely so
when the object's pose is off by what tracking leaves.

A rigid pad closing on an object touches first what sticks out farthest towards it
over the pad's area, not the point a grasp was planned on. On a curved wall (a shoe's
heel) that is often the edge of the pad on a slope, and the grip slips out: the
simulator's friction cone (and a real 2F-85's) holds only where the touched surface
faces the pad. This scores a grasp by the normals of the Gaussians each pad would touch
first, the worse of the two pads, averaged over poses of the object shifted and turned
by a tracking error: a grasp that holds only where the pose is exact scores low.

Measured (the simulator's grasp contact, recorded shoe and iron layouts, the pose 1 cm
and 4 degrees off; ``bench/grasp_hold.py --param rank_by=...``): candidates ranked by
this held on the first close far more often on a trained shoe than ranked by the
sampler's score (bench/RESULTS.md, 2026-12-18, eleventh session).

numpy only.
"""

from __future__ import annotations

import math

import numpy as np

from pogs_bt.perception.grasping.antipodal import GripperGeometry


def pad_alignment(
    T_world_tcp: np.ndarray,
    points: np.ndarray,
    normals: np.ndarray,
    gripper: GripperGeometry,
    touched: int = 6,
) -> float:
    """The worse pad's agreement (|cos|, 0..1) of the surface normals it touches first
    (the ``touched`` Gaussians outermost along the closing axis under its area) with the
    closing axis. 0 where a pad would touch too few Gaussians to tell."""
    R, c = T_world_tcp[:3, :3], T_world_tcp[:3, 3]
    local = (points - c) @ R
    under = (np.abs(local[:, 0]) <= gripper.pad_half_x) & (
        np.abs(local[:, 2]) <= gripper.pad_half_z
    )
    if under.sum() < 2 * touched:
        return 0.0
    across = local[under, 1]
    facing = np.abs(normals[under] @ R[:, 1])
    worst = 1.0
    for side in (1.0, -1.0):
        first = np.argsort(-side * across)[:touched]  # what this pad meets first
        worst = min(worst, float(facing[first].mean()))
    return worst


def robust_pad_alignment(
    T_world_tcp: np.ndarray,
    points: np.ndarray,
    normals: np.ndarray,
    gripper: GripperGeometry,
    centre: np.ndarray,
    shift: float = 0.01,
    turn_deg: float = 4.0,
    directions: int = 8,
) -> float:
    """:func:`pad_alignment` averaged over the object moved ``shift`` (m) in
    ``directions`` horizontal directions, each turned ``turn_deg`` either way about up
    through ``centre``: what the grasp meets where the estimate is that far off (the
    wrist look leaves a shoe about 1 cm and a few degrees off)."""
    scores = []
    for k in range(directions):
        a = 2 * math.pi * k / directions
        for turn in (-turn_deg, turn_deg):
            cz, sz = math.cos(math.radians(turn)), math.sin(math.radians(turn))
            Rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
            offset = np.array([shift * math.cos(a), shift * math.sin(a), 0.0])
            # the object's points moved: turned about the centre, then shifted
            moved = (points - centre) @ Rz.T + centre + offset
            scores.append(pad_alignment(T_world_tcp, moved, normals @ Rz.T, gripper))
    return float(np.mean(scores))
