"""Antipodal grasps sampled on an object's Gaussians (its whole 3D shape, hidden parts too).

Each Gaussian gives a point (its mean) and a surface normal (its shortest axis: a splat
flattens onto the surface). Pairs of points whose connecting line runs along both
normals, within the gripper's stroke, are antipodal contacts. Each pair yields a few
gripper frames (TCP y = closing axis, z = approach, turned about y), scored by:

* antipodality (how well both normals line up with the closing axis; normals from the
  local spread of the means, :func:`surface_normals`, or each Gaussian's shortest axis),
* approach (top-down preferred: easier to reach, safer near the table),
* clearance (no Gaussian of the object or its neighbours inside a finger or the palm,
  the fingertips above the table),
* centring (close to the object's centroid: less torque in the grip).

Reachability (IK, joint limits, safety) is checked by the caller against the robot.
numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class GripperGeometry:
    stroke: float  # m, the fingers' full opening (the gripper's own)
    pad_half_x: float = 0.011  # finger pad half width (across the closing axis), m
    pad_half_z: float = 0.018  # pad half height along the approach, m
    finger_thickness: float = 0.012  # m
    palm_half: tuple[float, float, float] = (0.045, 0.06, 0.04)  # x, y, z half sizes
    palm_offset: float = 0.06  # palm centre behind the TCP along -z, m
    table_clearance: float = 0.012  # fingertips stay this far above the table, m
    open_margin: float = 0.02  # open this much wider than the object before closing, m
    # ... or, for an object nearly as wide as the stroke, at least this: a 7 cm shoe heel
    # in an 8.5 cm gripper (the 2 cm margin alone left no grasp on a trained shoe)
    min_open_margin: float = 0.008


@dataclass
class Grasp:
    T_world_tcp: np.ndarray
    width: float  # object width at the contacts, m
    score: float
    terms: dict[str, float] = field(default_factory=dict)
    source: str = "antipodal"  # which sampler found it (antipodal, section), for records

    @property
    def approach(self) -> np.ndarray:
        return self.T_world_tcp[:3, 2]


def gaussian_normals(quats: np.ndarray, log_scales: np.ndarray) -> np.ndarray:
    """Unit normal per Gaussian: the rotation's column of the smallest scale (sign free)."""
    q = quats / np.linalg.norm(quats, axis=1, keepdims=True)
    w, x, y, z = q.T
    R = np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )  # (N, 3, 3)
    k = np.argmin(log_scales, axis=1)
    return R[np.arange(len(q)), :, k]


def surface_normals(points: np.ndarray, k: int = 16) -> np.ndarray:
    """Unit normals (sign free) from the local spread of the means: the direction of
    least variance among each point's k nearest neighbours. Sturdier than single
    Gaussians' axes on a splat trained from noisy stereo, whose Gaussians are not all
    flat on the surface."""
    from scipy.spatial import cKDTree

    k = min(k, len(points))
    _, idx = cKDTree(points).query(points, k=k)
    nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    _, vecs = np.linalg.eigh(cov)
    return vecs[:, :, 0]


def _frames(c: np.ndarray, y: np.ndarray, tilts: tuple[float, ...]) -> list[np.ndarray]:
    """Gripper frames at c with closing axis y, approach turned from straight down about y."""
    down = np.array([0.0, 0.0, -1.0])
    z0 = down - (down @ y) * y
    if np.linalg.norm(z0) < 0.3:  # closing nearly vertical: approach sideways instead
        z0 = np.cross(y, [1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.cross(y, [0.0, 1.0, 0.0])
    z0 /= np.linalg.norm(z0)
    out = []
    for a in tilts:
        ca, sa = np.cos(a), np.sin(a)
        z = ca * z0 + sa * np.cross(y, z0)
        x = np.cross(y, z)
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, c
        out.append(T)
    return out


def _points_in_box(points: np.ndarray, T: np.ndarray, centre: np.ndarray, half: np.ndarray) -> int:
    local = (points - T[:3, 3]) @ T[:3, :3] - centre
    return int((np.abs(local) <= half).all(axis=1).sum())


def sample_grasps(
    points: np.ndarray,
    normals: np.ndarray,
    obstacles: np.ndarray,
    table_z: float,
    gripper: GripperGeometry,
    n_seeds: int = 250,
    max_points: int = 2500,
    cone_deg: float = 25.0,
    tilts_deg: tuple[float, ...] = (0.0, -25.0, 25.0, -50.0, 50.0),
    seed: int = 0,
    keep: int = 20,
) -> list[Grasp]:
    """Best ``keep`` grasps on the object (``points``, ``normals``), best first.

    ``obstacles``: every other Gaussian mean near the object (neighbouring objects).
    """
    g = gripper
    rng = np.random.default_rng(seed)
    if len(points) > max_points:
        sel = rng.choice(len(points), max_points, replace=False)
        points, normals = points[sel], normals[sel]
    n = len(points)
    if n < 10:
        return []
    centroid = points.mean(0)
    cos_cone = np.cos(np.radians(cone_deg))
    max_w = g.stroke - min(g.open_margin, g.min_open_margin)
    seeds = rng.choice(n, min(n_seeds, n), replace=False)
    d = points[None, :, :] - points[seeds, None, :]  # (S, N, 3)
    dist = np.linalg.norm(d, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = d / dist[..., None]
    a_i = np.abs((u * normals[seeds, None, :]).sum(-1))
    a_j = np.abs((u * normals[None, :, :]).sum(-1))
    ok = (dist > 0.006) & (dist < max_w) & (a_i > cos_cone) & (a_j > cos_cone)
    si, sj = np.nonzero(ok)
    if len(si) == 0:
        return []
    # one pair per seed: the most antipodal
    antip = (a_i[si, sj] + a_j[si, sj]) / 2
    best: dict[int, int] = {}
    for k in np.argsort(-antip):
        best.setdefault(int(si[k]), int(k))
    grasps: list[Grasp] = []
    tilts = tuple(np.radians(tilts_deg))
    for k in best.values():
        i, j = seeds[si[k]], sj[k]
        p, q = points[i], points[j]
        y = (q - p) / np.linalg.norm(q - p)
        width = float(np.linalg.norm(q - p))
        c = (p + q) / 2
        for T in _frames(c, y, tilts):
            gr = _evaluate(T, width, float(antip[k]), points, obstacles, centroid, table_z, g)
            if gr is not None:
                grasps.append(gr)
    return _spread(grasps, keep)


def _evaluate(
    T: np.ndarray,
    width: float,
    antipodal: float,
    points: np.ndarray,
    others: np.ndarray,
    centroid: np.ndarray,
    table_z: float,
    g: GripperGeometry,
) -> Grasp | None:
    """A gripper frame on contacts ``width`` apart, checked and scored; None where the
    fingertips cannot clear the table or a finger or the palm would hit something."""
    c, y, z = T[:3, 3].copy(), T[:3, 1], T[:3, 2]
    # both fingertips (the pad's far edge, the fingers open to the full stroke as the
    # motion's safety check models them) above the table: back off along -z if needed.
    # The lower finger of a tilted closing axis is what touched the table first on a low
    # shoe (the centre line alone was checked before)
    tip_z = c[2] + z[2] * g.pad_half_z - abs(y[2]) * g.stroke / 2
    lift = max(0.0, table_z + g.table_clearance - tip_z)
    if lift > 0:
        if z[2] > -1e-3:
            return None
        back = lift / -z[2]
        if back > g.pad_half_z * 0.8:  # the contact would leave the pad
            return None
        T = T.copy()
        T[:3, 3] = c - z * back
    open_w = min(g.stroke, width + g.open_margin)
    finger_c = np.array([0.0, open_w / 2 + g.finger_thickness / 2, 0.0])
    finger_h = np.array([g.pad_half_x, g.finger_thickness / 2, g.pad_half_z + 0.02])
    hits = 0
    for side in (1.0, -1.0):
        fc = finger_c * np.array([1.0, side, 1.0]) - np.array([0.0, 0.0, 0.02])
        hits += _points_in_box(points, T, fc, finger_h)
        hits += _points_in_box(others, T, fc, finger_h) if len(others) else 0
    palm_c = np.array([0.0, 0.0, -g.palm_offset])
    palm_h = np.asarray(g.palm_half)
    hits += _points_in_box(points, T, palm_c, palm_h)
    hits += _points_in_box(others, T, palm_c, palm_h) if len(others) else 0
    if hits > 2:  # a couple of stray Gaussians are noise, more is a collision
        return None
    terms = {
        "antipodal": antipodal,
        "approach": float(max(0.0, -T[2, 2])),
        "clearance": 1.0 - hits / 3.0,
        "centring": float(np.exp(-np.linalg.norm(T[:3, 3] - centroid) / 0.05)),
    }
    score = (
        0.4 * terms["antipodal"]
        + 0.3 * terms["approach"]
        + 0.1 * terms["clearance"]
        + 0.2 * terms["centring"]
    )
    return Grasp(T, width, score, terms)


def _spread(grasps: list[Grasp], keep: int) -> list[Grasp]:
    """The best ``keep``, skipping near-duplicates (same place and closing direction)."""
    grasps.sort(key=lambda gr: -gr.score)
    # spread the kept grasps: skip near-duplicates (same place and direction)
    kept: list[Grasp] = []
    for gr in grasps:
        if all(
            np.linalg.norm(gr.T_world_tcp[:3, 3] - o.T_world_tcp[:3, 3]) > 0.01
            or abs(gr.T_world_tcp[:3, 1] @ o.T_world_tcp[:3, 1]) < 0.95
            for o in kept
        ):
            kept.append(gr)
        if len(kept) >= keep:
            break
    return kept


def section_grasps(
    points: np.ndarray,
    normals: np.ndarray,
    obstacles: np.ndarray,
    table_z: float,
    gripper: GripperGeometry,
    slice_step: float = 0.015,
    depths: tuple[float, ...] = (0.015, 0.025, 0.035, 0.045),
    min_points: int = 12,
    keep: int = 20,
) -> list[Grasp]:
    """Top-down grasps across the object's narrow horizontal axis, slice by slice along
    its long one, each a few centimetres below the slice's top: how a person lifts a shoe
    by its heel.

    Pairs of single Gaussians miss these on a curved wall: a trained shoe's normals gave
    one antipodal pair within 25 degrees and none that held, while the simulator's
    friction cone holds the true heel across its width at most heights. A section uses
    every Gaussian in the band the pads would touch: its width is the band's extent
    (2nd to 98th percentile) across the object, its antipodality the mean agreement of
    the normals near both contacts with the closing axis.
    """
    g = gripper
    if len(points) < min_points:
        return []
    centroid = points.mean(0)
    xy = points[:, :2] - centroid[:2]
    _, vecs = np.linalg.eigh(xy.T @ xy)
    minor, major = vecs[:, 0], vecs[:, 1]
    along, across, z = xy @ major, xy @ minor, points[:, 2]
    y = np.array([minor[0], minor[1], 0.0])
    down = np.array([0.0, 0.0, -1.0])
    x = np.cross(y, down)
    max_w = g.stroke - min(g.open_margin, g.min_open_margin)
    lo, hi = np.percentile(along, [2, 98])
    grasps: list[Grasp] = []
    for s in np.arange(lo + slice_step / 2, hi, slice_step):
        in_slice = np.abs(along - s) < slice_step / 2
        if in_slice.sum() < min_points:
            continue
        top = float(np.percentile(z[in_slice], 98))
        for depth in depths:
            zc = top - depth
            band = in_slice & (np.abs(z - zc) < g.pad_half_z)
            if band.sum() < min_points:
                continue
            a, b = np.percentile(across[band], [2, 98])
            width = float(b - a)
            if not 0.006 < width <= max_w:
                continue
            near = band & ((across < a + 0.01) | (across > b - 0.01))
            antipodal = float(np.abs(normals[near] @ y).mean()) if near.any() else 0.0
            T = np.eye(4)
            T[:3, 0], T[:3, 1], T[:3, 2] = x, y, down
            T[:2, 3] = centroid[:2] + s * major + 0.5 * (a + b) * minor
            T[2, 3] = zc
            gr = _evaluate(T, width, antipodal, points, obstacles, centroid, table_z, g)
            if gr is not None:
                gr.source = "section"
                grasps.append(gr)
    return _spread(grasps, keep)
