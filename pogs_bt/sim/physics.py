"""Kept simple and honest: grasp contact with a friction cone, and settling on supports.

A grasp holds only if rays cast from both finger pads along the closing axis hit
the same object inside the stroke, with surface normals within the friction cone
of the closing direction. A released object keeps its yaw, stands upright and
drops onto the highest surface under its footprint (table, shelf top, the inside
of a box).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pogs_bt.geometry import yaw_of, yaw_pose
from pogs_bt.sim.render import Geometry
from pogs_bt.sim.scene import SimObject


@dataclass(frozen=True)
class GraspContact:
    obj: SimObject
    width: float  # opening at contact, m
    angle_a: float  # normal vs closing axis, rad (finger A)
    angle_b: float


def _object_geometry(objects: list[SimObject], exclude: SimObject | None = None) -> Geometry:
    g = Geometry()
    for obj in objects:
        if obj is exclude:
            continue
        g.add(obj.world_vertices(), obj.mesh.faces, obj.instance_id, obj.mesh, obj.T_world_obj)
    return g


def grasp_contact(
    objects: list[SimObject],
    T_world_tcp: np.ndarray,
    opening: float,
    friction: float = 0.5,
    pad_half_size: tuple[float, float] = (0.008, 0.018),
) -> GraspContact | None:
    """What the closing fingers would hold, or None.

    Fingers sit at ±opening/2 along the TCP's y axis; pad rays sample a
    ``pad_half_size`` (x, z) patch and travel towards the other finger.
    """
    if not objects:
        return None
    geometry = _object_geometry(objects)
    R, c = T_world_tcp[:3, :3], T_world_tcp[:3, 3]
    y = R[:, 1]
    offsets = [
        (dx, dz)
        for dx in np.linspace(-pad_half_size[0], pad_half_size[0], 3)
        for dz in np.linspace(-pad_half_size[1], pad_half_size[1], 5)
    ]
    hits = {}
    for side in (+1.0, -1.0):
        start = c + side * y * opening / 2
        origins = np.array([start + dx * R[:, 0] + dz * R[:, 2] for dx, dz in offsets])
        dirs = np.tile(-side * y, (len(origins), 1))
        ans = geometry.cast(origins, dirs)
        t = ans["t_hit"]
        ok = np.isfinite(t) & (t <= opening)
        if not ok.any():
            return None
        i = int(np.argmin(np.where(ok, t, np.inf)))
        hits[side] = (int(ans["geometry_ids"][i]), float(t[i]), ans["primitive_normals"][i])
    (ga, ta, na), (gb, tb, nb) = hits[1.0], hits[-1.0]
    if ga != gb:
        return None
    obj = [o for o in objects][ga]
    width = opening - ta - tb
    if width <= 0.002:
        return None
    cone = math.atan(friction)
    # the surface normal at finger A's contact should point back at finger A (+y), B's at -y
    ang_a = math.acos(min(1.0, abs(float(na @ y))))
    ang_b = math.acos(min(1.0, abs(float(nb @ y))))
    if ang_a > cone or ang_b > cone:
        return None
    return GraspContact(obj, width, ang_a, ang_b)


def support_below(
    obj: SimObject, T: np.ndarray, others: list[SimObject], table_z: float, samples: int = 400
) -> float:
    """Height of the highest surface under ``obj``'s footprint at pose ``T`` (the table,
    a shelf top, a box's floor), found by rays cast down from just above its bottom."""
    verts = obj.mesh.transformed(T)
    bottom = verts[verts[:, 2] <= verts[:, 2].min() + 0.02]
    if len(bottom) > samples:
        bottom = bottom[np.linspace(0, len(bottom) - 1, samples).astype(int)]
    # interior probes: the bottom points pulled towards the footprint centre (the bottom of a
    # box has only its corners; star-shaped footprints stay inside themselves)
    centre = T[:2, 3]
    probe_xy = np.concatenate(
        [centre + (bottom[:, :2] - centre) * f for f in (1.0, 0.66, 0.33)] + [centre[None, :]]
    )
    z_bottom = verts[:, 2].min()
    support = np.full(len(probe_xy), table_z)
    movers = [o for o in others if o is not obj]
    if movers:
        geometry = _object_geometry(movers)
        origins = np.column_stack([probe_xy, np.full(len(probe_xy), z_bottom + 0.002)])
        dirs = np.tile([0.0, 0.0, -1.0], (len(origins), 1))
        ans = geometry.cast(origins, dirs)
        t = ans["t_hit"]
        below = np.isfinite(t)
        support = np.where(below, np.maximum(table_z, origins[:, 2] - t), table_z)
    return float(support.max())


def settle(
    obj: SimObject, others: list[SimObject], table_z: float, samples: int = 400
) -> np.ndarray:
    """The resting pose of ``obj`` dropped from where it is: upright, same yaw and x, y."""
    T = obj.T_world_obj
    upright = yaw_pose(T[0, 3], T[1, 3], T[2, 3], yaw_of(T))
    z_bottom = float(obj.mesh.transformed(upright)[:, 2].min())
    upright[2, 3] -= z_bottom - support_below(obj, upright, others, table_z, samples)
    return upright
