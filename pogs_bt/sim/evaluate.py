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


def phrasings(label: str) -> list[str]:
    """Ways a person names an object: bare, with articles, the head noun of a compound."""
    words = label.split()
    out = [label, f"the {label}", f"a {label}", f"pick up the {label}"]
    if len(words) > 1:
        out += [words[-1], f"the {words[-1]}"]
    return out


def query_accuracy(model, world, scores: dict, threshold: float = 0.3) -> dict:
    """Resolve phrasings of every true object's label against the model's objects.

    A query is right when the object it resolves to is the one grouping matched to the
    true object (``scores['per_object']``), so the chain clustering -> labels ->
    matching is scored as a whole.
    """
    from pogs_bt.perception.language import NoMatch, resolve

    labels = {o.label: o for o in model.objects if o.label}
    results = []
    for true_label, found in scores["per_object"].items():
        for q in phrasings(true_label):
            try:
                m = resolve(q, list(labels), threshold)
                ok = labels[m.label].id == found["found"]
            except NoMatch:
                ok = False
            results.append({"query": q, "true": true_label, "ok": ok})
    n_ok = sum(r["ok"] for r in results)
    return {
        "query_accuracy": n_ok / max(len(results), 1),
        "queries": len(results),
        "failed": [r["query"] for r in results if not r["ok"]],
    }


def evaluate_scene_model(model, world) -> dict:
    """Grouping and query scores of a scene model against the sim world's truth."""
    means = model.splat.params["means"].detach().cpu().numpy()
    truth, labels = true_object_of_points(means, world.objects, world.table_z)
    scores = grouping_scores(model.splat.group_ids.cpu().numpy(), truth, labels)
    return {**scores, **query_accuracy(model, world, scores)}
