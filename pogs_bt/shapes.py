"""Closed mesh primitives (boxes, swept tubes) shared by the simulator's assets and the
robot's self-model (:mod:`pogs_bt.motion.robot_shape`): numpy only."""

from __future__ import annotations

import math

import numpy as np


def box(size: tuple[float, float, float], centre=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    sx, sy, sz = (s / 2 for s in size)
    v = np.array([[x, y, z] for z in (-sz, sz) for y in (-sy, sy) for x in (-sx, sx)]) + centre
    f = np.array(
        [
            [0, 2, 1],
            [1, 2, 3],
            [4, 5, 6],
            [5, 7, 6],
            [0, 1, 4],
            [1, 5, 4],
            [2, 6, 3],
            [3, 6, 7],
            [0, 4, 2],
            [2, 4, 6],
            [1, 3, 5],
            [3, 7, 5],
        ]
    )
    return v, f


def tube(
    path: np.ndarray, radius: float | np.ndarray, segments: int = 16
) -> tuple[np.ndarray, np.ndarray]:
    """A closed tube swept along a polyline (capped at both ends)."""
    path = np.asarray(path, float)
    radii = np.broadcast_to(np.asarray(radius, float), (len(path),))
    keep = np.concatenate([[True], np.linalg.norm(np.diff(path, axis=0), axis=1) > 1e-9])
    path, radii = path[keep], radii[keep]
    if len(path) < 2:  # a degenerate segment: a tiny stub along z keeps the mesh closed
        path = np.array([path[0], path[0] + [0, 0, 1e-4]])
        radii = np.array([radii[0], radii[0]])
    verts, faces = [], []
    prev_normal = None
    for i, p in enumerate(path):
        tangent = path[min(i + 1, len(path) - 1)] - path[max(i - 1, 0)]
        tangent /= np.linalg.norm(tangent)
        if prev_normal is None:
            helper = np.array([0.0, 0.0, 1.0]) if abs(tangent[2]) < 0.9 else np.array([1.0, 0, 0])
            prev_normal = np.cross(tangent, helper)
        normal = prev_normal - tangent * (prev_normal @ tangent)
        normal /= np.linalg.norm(normal)
        binormal = np.cross(tangent, normal)
        prev_normal = normal
        for k in range(segments):
            a = 2 * math.pi * k / segments
            verts.append(p + radii[i] * (math.cos(a) * normal + math.sin(a) * binormal))
    n = len(path)
    for i in range(n - 1):
        for k in range(segments):
            a, b = i * segments + k, i * segments + (k + 1) % segments
            c, d = b + segments, a + segments
            faces += [[a, b, c], [a, c, d]]
    start, end = len(verts), len(verts) + 1
    verts += [path[0], path[-1]]
    for k in range(segments):
        faces.append([start, (k + 1) % segments, k])
        faces.append([end, (n - 1) * segments + k, (n - 1) * segments + (k + 1) % segments])
    return np.asarray(verts), np.asarray(faces)
