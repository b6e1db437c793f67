"""The simulator's ground truth in the robot's frames: for metrics and tests only.

A scene model names its objects and puts their frames where its Gaussians are; the
simulator knows each object by its label and pose. :func:`sim_truth_offsets` ties the
two at scan time (the found object's true label and the fixed transform from the
simulator's object frame to ours), kept in the model's ``meta["sim_truth"]`` so a model
loaded again is scored the same way; :func:`sim_truth_fn` then gives each named
object's true pose in our frame at any moment.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np


def sim_truth_offsets(model: Any, world: Any, scores: dict) -> dict[str, dict]:
    """Each found object's true label and ``T_true_obj`` (the simulator's object frame
    to ours, both at scan time), for the objects :func:`evaluate_scene_model` matched
    (IoU at least 0.3)."""
    true = world.truth.object_poses()
    out = {}
    for label, found in scores["per_object"].items():
        if found["found"] < 0 or found["iou"] < 0.3 or label not in true:
            continue
        obj = next(o for o in model.objects if o.id == found["found"])
        out[obj.name] = {
            "label": label,
            "T_true_obj": (np.linalg.inv(true[label]) @ obj.T_world_obj).tolist(),
        }
    return out


def sim_truth_fn(model: Any, world: Any) -> Callable[[], dict[str, np.ndarray]] | None:
    """A function giving each named object's true pose ``T_world_obj`` in our frame now,
    or None where the model has no truth offsets or the world is not the simulator."""
    truth = model.meta.get("sim_truth") if hasattr(model, "meta") else None
    if not truth or not hasattr(world, "truth"):
        return None
    offsets = {n: (v["label"], np.asarray(v["T_true_obj"])) for n, v in truth.items()}

    def poses() -> dict[str, np.ndarray]:
        true = world.truth.object_poses()
        return {n: true[lab] @ off for n, (lab, off) in offsets.items() if lab in true}

    return poses
