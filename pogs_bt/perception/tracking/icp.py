"""The baseline an engineer tries first: point-to-plane ICP (open3d) per object on depth.

Each object's model cloud is its Gaussians' means (with normals from each Gaussian's
shortest axis). Per frame, the observed depth points near the object's predicted pose
(constant velocity, as our tracker) and above the table are the target; ICP moves the
object cloud onto them. No features, no occlusion reasoning, no re-localisation (a fit
matching under ``min_fitness`` of the model, or no points at all, holds the last pose):
the benchmark runs it on the same frames as our tracker. open3d is imported lazily.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from pogs_bt.geometry import extrapolate


@dataclass
class ICPConfig:
    max_points: int = 3000  # model points per object
    radius: float = 0.04  # m: observed points within the object's extent plus this
    max_correspondence: float = 0.02  # m
    iterations: int = 30
    voxel: float = 0.004
    min_fitness: float = 0.3  # fraction of model points with a correspondence to accept a fit


class ICPTracker:
    def __init__(self, model, config: ICPConfig | None = None) -> None:
        import open3d as o3d

        self.o3d = o3d
        self.cfg = config or ICPConfig()
        means = model.splat.params["means"].detach().cpu().numpy()
        self.names, self.poses, self.prev, self.clouds, self.extent, self.T0 = (
            [],
            [],
            [],
            [],
            [],
            [],
        )
        rng = np.random.default_rng(0)
        for o in model.objects:
            pts = means[o.indices]
            if len(pts) > self.cfg.max_points:
                pts = pts[rng.choice(len(pts), self.cfg.max_points, replace=False)]
            local = (pts - o.T_world_obj[:3, 3]) @ o.T_world_obj[:3, :3]  # object frame
            pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(local))
            pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.015, max_nn=20))
            self.names.append(o.name)
            self.clouds.append(pc)
            self.extent.append(float(np.linalg.norm(o.size) / 2))
            self.poses.append(o.T_world_obj.copy())
            self.prev.append(o.T_world_obj.copy())
        self.timings: list[float] = []
        self.table_z = model.table_z

    def step(self, points: np.ndarray) -> list[np.ndarray]:
        """``points`` (H, W, 3) world points of the observed depth (nan unknown)."""
        t0 = time.perf_counter()
        o3d = self.o3d
        pts = points.reshape(-1, 3)
        pts = pts[np.isfinite(pts).all(1) & (pts[:, 2] > self.table_z + 0.005)]
        for g in range(len(self.names)):
            guess = extrapolate(self.prev[g], self.poses[g], 1.0)
            near = np.linalg.norm(pts - guess[:3, 3], axis=1) < self.extent[g] + self.cfg.radius
            target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts[near]))
            last = self.poses[g]
            self.prev[g] = last
            if len(target.points) < 20:  # nothing there to fit: hold still, do not coast
                continue
            target = target.voxel_down_sample(self.cfg.voxel)
            target.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.015, max_nn=20))
            reg = o3d.pipelines.registration.registration_icp(
                self.clouds[g],
                target,
                self.cfg.max_correspondence,
                guess,
                o3d.pipelines.registration.TransformationEstimationPointToPlane(),
                o3d.pipelines.registration.ICPConvergenceCriteria(
                    max_iteration=self.cfg.iterations
                ),
            )
            # a fit that matched little of the object is no measurement: hold the last
            # pose (coasting on, or taking the fit, lets the estimate fly off the table)
            if reg.fitness < self.cfg.min_fitness:
                continue
            self.poses[g] = np.asarray(reg.transformation).copy()
        self.timings.append(time.perf_counter() - t0)
        return self.poses
