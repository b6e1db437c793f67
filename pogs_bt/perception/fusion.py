"""Fusing posed depth maps into one clean point cloud of the workspace (open3d).

Steps, as the POGS capture does: back-project every view's depth (holes skipped),
crop to the workspace box, voxel-downsample, find the table plane with RANSAC,
drop the table's points (kept apart as the support), and remove floaters with a
statistical outlier filter followed by DBSCAN (clusters smaller than a floor are
stereo noise, not objects). The seed cloud for the splat keeps table and objects.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class FusionSettings:
    voxel: float = 0.004  # m
    workspace_min: tuple[float, float, float] = (-1.0, -0.6, -0.05)
    workspace_max: tuple[float, float, float] = (0.0, 0.6, 0.5)
    plane_distance: float = 0.006  # RANSAC inlier distance, m
    plane_iterations: int = 500
    outlier_neighbours: int = 16
    outlier_std: float = 2.0
    cluster_eps: float = 0.012  # DBSCAN radius, m
    cluster_min_points: int = 8
    min_cluster_size: int = 40  # smaller clusters above the table are floaters
    max_depth: float = 2.0
    stride: int = 2  # back-project every n-th pixel
    max_points: int = 60_000  # the splat seed: a random subset beyond this


@dataclass
class FusedCloud:
    points: np.ndarray  # (N, 3) everything kept (table + objects)
    colours: np.ndarray  # (N, 3) in [0, 1]
    is_table: np.ndarray  # (N,) bool
    plane: np.ndarray  # (4,) a, b, c, d with a x + b y + c z + d = 0, normal up
    stats: dict = field(default_factory=dict)

    @property
    def objects(self) -> tuple[np.ndarray, np.ndarray]:
        keep = ~self.is_table
        return self.points[keep], self.colours[keep]


def backproject(
    depth: np.ndarray,
    rgb: np.ndarray,
    K: np.ndarray,
    T_world_camera: np.ndarray,
    stride: int = 1,
    max_depth: float = np.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """World points and colours of the valid depth pixels of one view."""
    ys, xs = np.mgrid[0 : depth.shape[0] : stride, 0 : depth.shape[1] : stride]
    z = depth[ys, xs]
    ok = (z > 0) & (z < max_depth) & np.isfinite(z)
    xs, ys, z = xs[ok], ys[ok], z[ok]
    cam = np.stack([(xs - K[0, 2]) / K[0, 0] * z, (ys - K[1, 2]) / K[1, 1] * z, z], axis=1)
    pts = cam @ T_world_camera[:3, :3].T + T_world_camera[:3, 3]
    col = rgb[ys, xs].astype(np.float32)
    if col.max(initial=0) > 1.0:
        col /= 255.0
    return pts, col


def fuse(
    views: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
    settings: FusionSettings | None = None,
) -> FusedCloud:
    """``views``: (depth m, rgb, K, T_world_camera) per view."""
    import open3d as o3d

    s = settings or FusionSettings()
    parts = [backproject(d, c, K, T, s.stride, s.max_depth) for d, c, K, T in views]
    pts = np.concatenate([p for p, _ in parts]) if parts else np.zeros((0, 3))
    cols = np.concatenate([c for _, c in parts]) if parts else np.zeros((0, 3))
    stats = {"backprojected": len(pts)}
    lo, hi = np.asarray(s.workspace_min), np.asarray(s.workspace_max)
    inside = np.all((pts >= lo) & (pts <= hi), axis=1)
    pts, cols = pts[inside], cols[inside]
    stats["in_workspace"] = len(pts)
    if len(pts) < 100:
        raise ValueError(
            f"only {len(pts)} depth points fall inside the workspace box "
            f"{lo.tolist()}..{hi.tolist()}: "
            "check the camera poses (hand-eye), the depth and the box"
        )
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    cloud.colors = o3d.utility.Vector3dVector(np.clip(cols, 0, 1))
    cloud = cloud.voxel_down_sample(s.voxel)
    stats["voxelised"] = len(cloud.points)
    plane, inliers = cloud.segment_plane(s.plane_distance, 3, s.plane_iterations)
    plane = np.asarray(plane, float)
    if plane[2] < 0:
        plane = -plane
    is_table = np.zeros(len(cloud.points), bool)
    is_table[np.asarray(inliers, int)] = True
    p = np.asarray(cloud.points)
    above = (p @ plane[:3] + plane[3]) > s.plane_distance
    below = (p @ plane[:3] + plane[3]) < -3 * s.plane_distance
    keep = is_table | above
    keep &= ~below
    cloud = cloud.select_by_index(np.flatnonzero(keep))
    is_table = is_table[keep]
    stats["below_table_removed"] = int(below.sum())
    # statistical outliers (stereo speckle)
    cloud, idx = cloud.remove_statistical_outlier(s.outlier_neighbours, s.outlier_std)
    is_table = is_table[np.asarray(idx, int)]
    stats["after_outliers"] = len(cloud.points)
    # DBSCAN on the points above the table: tiny clusters are floaters
    obj_idx = np.flatnonzero(~is_table)
    drop = np.zeros(len(cloud.points), bool)
    if len(obj_idx):
        objects = cloud.select_by_index(obj_idx)
        labels = np.asarray(objects.cluster_dbscan(s.cluster_eps, s.cluster_min_points))
        sizes = np.bincount(labels[labels >= 0]) if (labels >= 0).any() else np.zeros(0, int)
        small = (labels < 0) | np.isin(labels, np.flatnonzero(sizes < s.min_cluster_size))
        drop[obj_idx[small]] = True
        stats["floaters_removed"] = int(small.sum())
        stats["clusters"] = int((sizes >= s.min_cluster_size).sum())
    keep = np.flatnonzero(~drop)
    if len(keep) > s.max_points:
        keep = np.sort(np.random.default_rng(0).choice(keep, s.max_points, replace=False))
    cloud = cloud.select_by_index(keep)
    is_table = is_table[keep]
    stats["kept"] = len(cloud.points)
    return FusedCloud(
        np.asarray(cloud.points, np.float32),
        np.asarray(cloud.colors, np.float32),
        is_table,
        plane,
        stats,
    )
