"""Scores of perception against the simulator's ground truth (metrics only, never fed back).

* :func:`true_object_of_points`: which true object each point (a Gaussian mean) belongs
  to: the nearest surface among dense samples of each mesh at its true pose and the
  table plane (-1: the table, or nothing near).
* :func:`grouping_scores`: adjusted Rand index of the Gaussian-to-object assignment and,
  per true object, the best-matching found object and its IoU.
"""

from __future__ import annotations

import numpy as np


def true_object_of_points(
    points: np.ndarray,
    objects: list,
    table_z: float,
    tolerance: float = 0.03,
    samples: int = 30000,
    seed: int = 0,
) -> tuple[np.ndarray, list[str]]:
    """Index into ``objects`` (SimObjects) of the nearest true surface, -1 for the table
    (or nothing within ``tolerance``).

    Nearest surface rather than a tight shell: a splat trained on stereo depth spreads
    an object's Gaussians a centimetre or two around its surface, and those are the
    object's all the same (they are what renders it).
    """
    import trimesh
    from scipy.spatial import cKDTree

    best = np.abs(points[:, 2] - table_z)
    owner = np.full(len(points), -1, dtype=np.int64)
    for k, obj in enumerate(objects):
        mesh = trimesh.Trimesh(obj.world_vertices(), obj.mesh.faces, process=False)
        surf, _ = trimesh.sample.sample_surface(mesh, samples, seed=seed + k)
        d, _ = cKDTree(surf).query(points, distance_upper_bound=tolerance)
        closer = d < best
        best[closer] = d[closer]
        owner[closer] = k
    return owner, [o.label for o in objects]


def grouping_scores(found: np.ndarray, truth: np.ndarray, truth_labels: list[str]) -> dict:
    """ARI over all Gaussians, ARI over object Gaussians, and per-object best IoU."""
    from sklearn.metrics import adjusted_rand_score

    per_object = {}
    for k, label in enumerate(truth_labels):
        t = truth == k
        if not t.any():
            continue
        ious = [
            (int(c), float((t & (found == c)).sum() / max((t | (found == c)).sum(), 1)))
            for c in set(found[t].tolist()) - {-1}
        ]
        c, iou = max(ious, key=lambda x: x[1], default=(-1, 0.0))
        per_object[label] = {"found": c, "iou": round(iou, 3)}
    on_objects = truth >= 0
    return {
        "rand": float(adjusted_rand_score(truth, found)),
        "rand_objects": float(adjusted_rand_score(truth[on_objects], found[on_objects]))
        if on_objects.any()
        else 0.0,
        "objects_found": sum(1 for v in per_object.values() if v["iou"] > 0.5),
        "objects_true": len(per_object),
        "per_object": per_object,
    }
