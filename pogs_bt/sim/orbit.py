"""Synthetic training datasets from the simulator: views on a hemisphere around the table.

For benchmarks and tests of the splat engine without the robot's scan (the ``scan``
behaviour captures through the arm and the wrist camera instead). Depth is the
stereo (SGBM) depth of each view, or the true depth when asked; the seed cloud is
the back-projected depth of all views, voxel-downsampled.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pogs_bt.clock import SimClock
from pogs_bt.motion.config import RobotSettings
from pogs_bt.perception.cameras import Intrinsics, StereoFrame, look_at
from pogs_bt.perception.fusion import backproject
from pogs_bt.perception.scan_plan import hemisphere_eyes
from pogs_bt.perception.splat.dataset import write_frame_files, write_masks, write_transforms
from pogs_bt.perception.splat.ply import write_points
from pogs_bt.perception.stereo import SGBMStereo
from pogs_bt.sim.masks import SimDetector, SimDetectorErrors
from pogs_bt.sim.world import SimSettings, SimWorld


def voxel_downsample(
    points: np.ndarray, colours: np.ndarray, voxel: float
) -> tuple[np.ndarray, np.ndarray]:
    keys = np.floor(points / voxel).astype(np.int64)
    _, _first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    counts = np.bincount(inverse).astype(np.float64)
    mean_p = np.stack([np.bincount(inverse, points[:, i]) for i in range(3)], 1) / counts[:, None]
    mean_c = np.stack([np.bincount(inverse, colours[:, i]) for i in range(3)], 1) / counts[:, None]
    return mean_p.astype(np.float32), mean_c.astype(np.float32)


def hemisphere_poses(
    centre: np.ndarray, n: int, radius: float, elevation_deg: tuple[float, float], seed: int = 0
) -> list[np.ndarray]:
    """Camera poses looking at ``centre`` from a spiral over the hemisphere."""
    return [
        look_at(eye, centre)
        for eye, _, _ in hemisphere_eyes(centre, n, radius, elevation_deg, seed)
    ]


def make_orbit_dataset(
    scene: str,
    out: Path,
    n_views: int = 24,
    radius: float = 0.75,
    elevation_deg: tuple[float, float] = (30.0, 70.0),
    width: int = 320,
    height: int = 180,
    hfov_deg: float = 70.0,
    depth: str = "stereo",
    baseline: float = 0.12,
    seed: int = 0,
    voxel: float = 0.004,
    max_points: int = 40000,
    masks: SimDetectorErrors | None = None,
) -> Path:
    """Render a posed dataset of ``scene``; returns the transforms.json path.

    ``masks``: also write simulated detector masks per view with these errors.
    """
    world = SimWorld(
        RobotSettings(), SimClock(), SimSettings(scene=scene, depth="none", show_robot=False), seed
    )
    out.mkdir(parents=True, exist_ok=True)
    K = Intrinsics.from_fov(width, height, hfov_deg)
    stereo = SGBMStereo(num_disparities=int(math.ceil(K.fx * baseline / 0.3 / 16) * 16))
    t = world.spec.table
    centre = np.array(
        [*np.mean([o.T_world_obj[:2, 3] for o in world.objects], axis=0), t.height + 0.05]
    )
    poses = hemisphere_poses(centre, n_views, radius, elevation_deg, seed)
    frames, all_p, all_c = [], [], []
    detector = SimDetector(masks, seed) if masks is not None else None
    labels = {o.instance_id: o.label for o in world.objects}
    for i, T in enumerate(poses):
        g = world.geometry()
        left = world.renderer.render(g, K, T)
        rgb = world.sensor.apply(left.rgb)
        if depth == "stereo":
            T_r = T.copy()
            T_r[:3, 3] += T[:3, 0] * baseline
            right = world.sensor.apply(world.renderer.render(g, K, T_r).rgb)
            d = stereo.depth(rgb, right, K.fx, baseline)
        else:
            d = left.depth
        frames.append(write_frame_files(out, i, rgb, d))
        if detector is not None:
            frame = StereoFrame(
                0.0,
                rgb,
                rgb,
                K,
                baseline,
                T,
                d,
                extras={"instance": left.instance, "labels": labels},
            )
            dets = detector.detect(frame)
            frames[-1].update(write_masks(out, i, [x.mask for x in dets], [x.label for x in dets]))
        p, c = backproject(d, rgb, K.K, T, stride=2)
        all_p.append(p)
        all_c.append(c)
    pts, cols = np.concatenate(all_p), np.concatenate(all_c)
    x0, y0, x1, y1 = world.table_bounds
    inside = (
        (pts[:, 0] > x0 - 0.02)
        & (pts[:, 0] < x1 + 0.02)
        & (pts[:, 1] > y0 - 0.02)
        & (pts[:, 1] < y1 + 0.02)
        & (pts[:, 2] > t.height - 0.02)
        & (pts[:, 2] < t.height + 0.5)
    )
    pts, cols = voxel_downsample(pts[inside], cols[inside], voxel)
    if len(pts) > max_points:
        keep = np.random.default_rng(seed).choice(len(pts), max_points, replace=False)
        pts, cols = pts[keep], cols[keep]
    write_points(out / "points.ply", pts, cols)
    world.close()
    return write_transforms(
        out,
        frames,
        K.K,
        width,
        height,
        poses,
        "points.ply",
        extra={
            "scene": scene,
            "depth_source": depth,
            "table_plane": [0.0, 0.0, 1.0, -float(t.height)],
        },
    )
