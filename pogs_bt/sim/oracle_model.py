"""A scene model built straight from the simulator's meshes (no scan, no training).

For tests and benchmarks of what comes after the model (tracking, grasping, placing):
Gaussians on each mesh surface and on the table, coloured like the renderer's base
colours, with features from the same encoder the tracker uses on live frames (so the
two agree the way a trained model's distilled features do). It is labelled an oracle
everywhere it is used: it knows the true shapes.
"""

from __future__ import annotations

import numpy as np
import torch

from pogs_bt.perception.objects import SceneObject, object_frame
from pogs_bt.perception.scene_model import SceneModel
from pogs_bt.perception.splat.model import GaussianModel
from pogs_bt.perception.splat.sh import rgb_to_sh0


def _lab_of(rgb: np.ndarray) -> np.ndarray:
    import cv2

    lab = cv2.cvtColor(rgb.reshape(-1, 1, 3).astype(np.float32), cv2.COLOR_RGB2Lab).reshape(-1, 3)
    return lab / np.array([100.0, 128.0, 128.0], np.float32)


def oracle_model(
    world, per_object: int = 2500, table_points: int = 6000, seed: int = 0
) -> SceneModel:
    """A SceneModel of ``world`` (a SimWorld) with ``rgb`` features (Lab colour)."""
    import trimesh

    rng = np.random.default_rng(seed)
    pts, cols, normals, gid = [], [], [], []
    objects = []
    for k, o in enumerate(world.objects):
        mesh = trimesh.Trimesh(o.world_vertices(), o.mesh.faces, process=False)
        p, face = trimesh.sample.sample_surface(mesh, per_object, seed=seed + k)
        c = np.clip(np.asarray(o.mesh.colour) * rng.uniform(0.85, 1.15, (len(p), 1)), 0, 1)
        pts.append(p)
        cols.append(c)
        normals.append(mesh.face_normals[face])
        gid.append(np.full(len(p), k))
    x0, y0, x1, y1 = world.table_bounds
    tp = np.column_stack(
        [
            rng.uniform(x0, x1, table_points),
            rng.uniform(y0, y1, table_points),
            np.full(table_points, world.table_z),
        ]
    )
    tc = np.clip(
        np.asarray(world.spec.table.colour) * rng.uniform(0.8, 1.2, (table_points, 1)), 0, 1
    )
    pts.append(tp)
    cols.append(tc)
    normals.append(np.tile([0.0, 0.0, 1.0], (table_points, 1)))
    gid.append(np.full(table_points, -1))
    P = np.concatenate(pts).astype(np.float32)
    C = np.concatenate(cols).astype(np.float32)
    N = np.concatenate(normals)
    G = np.concatenate(gid)
    # flat Gaussians in the surface: rotate z onto the normal, thin along it
    quats = np.zeros((len(P), 4), np.float32)
    z = np.array([0.0, 0.0, 1.0])
    for i, n in enumerate(N):
        n = n / max(np.linalg.norm(n), 1e-9)
        axis = np.cross(z, n)
        s = np.linalg.norm(axis)
        ang = np.arctan2(s, z @ n)
        axis = axis / s if s > 1e-9 else np.array([1.0, 0.0, 0.0])
        quats[i] = [np.cos(ang / 2), *(np.sin(ang / 2) * axis)]
    scales = np.log(np.tile([0.004, 0.004, 0.0008], (len(P), 1))).astype(np.float32)
    scales[G < 0, :2] = np.log(0.012)
    params = {
        "means": torch.tensor(P),
        "quats": torch.tensor(quats),
        "scales": torch.tensor(scales),
        "opacities": torch.full((len(P),), 3.0),
        "sh0": rgb_to_sh0(torch.tensor(C))[:, None, :],
        "shN": torch.zeros(len(P), 0, 3),
        "features": torch.tensor(_lab_of(C)),
    }
    splat = GaussianModel(params, sh_degree=0, group_ids=torch.tensor(G, dtype=torch.long))
    for k, o in enumerate(world.objects):
        idx = np.flatnonzero(k == G)
        T, size = object_frame(P[idx])
        objects.append(SceneObject(k, o.label.replace(" ", "_"), o.label, idx, T, size))
    true = world.truth.object_poses()
    meta = {
        "oracle": True,
        "sim_truth": {
            obj.name: {
                "label": o.label,
                "T_true_obj": (np.linalg.inv(true[o.label]) @ obj.T_world_obj).tolist(),
            }
            for obj, o in zip(objects, world.objects, strict=True)
        },
    }
    return SceneModel(splat, objects, "rgb", {}, None, world.table_z, None, meta)
