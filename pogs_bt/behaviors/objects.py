"""What the manipulation behaviours know of objects: where each is (tracked, or where the
robot put it down), its surface Gaussians at a pose, the payload the safety check keeps
out of the table while it is held."""

from __future__ import annotations

from typing import Any

import numpy as np

from pogs_bt.behaviors.motion import drop_payload, robot_planner
from pogs_bt.blackboard import declare_key

declare_key("/held", dict, "What the gripper holds: name and T_tcp_obj (from tracking).")
declare_key("/placed", dict, "The last placement: object, target, intended T_world_obj.")


def object_pose(rt: Any, name: str, moved_tolerance: float = 0.04) -> np.ndarray:
    """Where an object is: tracked (live), else its scan pose.

    One exception, the robot's own knowledge: an object it put down itself is where it
    was released until tracking sees it move (more than ``moved_tolerance`` from where
    tracking placed it after the release) or a person moves things. Tracking on a
    splat trained in minutes is good to a few centimetres; the release pose is better.
    """
    svc = rt.services.get("tracking")
    tracked = None
    if svc is not None and svc.started:
        try:
            tracked = svc.tracker.track(name).T_world_obj.copy()
        except KeyError:
            tracked = None
    placed = rt.belief.put_down.get(name)
    if placed is not None:
        T_goal, T_seen = placed.T_goal, placed.T_seen
        if tracked is None or T_seen is None:
            return T_goal.copy()
        if np.linalg.norm(tracked[:3, 3] - T_seen[:3, 3]) < moved_tolerance:
            return T_goal.copy()
    if tracked is not None:
        return tracked
    return rt.services["scene_model"].object(name).T_world_obj.copy()


def hold_payload(rt: Any, name: str, T_tcp_obj: np.ndarray) -> None:
    """Tell the safety check what the gripper now holds: the object's surface Gaussians
    where the grasp put them in the hand, so no later motion swings them through the
    table (:class:`~pogs_bt.motion.safety.Payload`)."""
    planner, model = robot_planner(rt), rt.services.get("scene_model")
    if planner is None or model is None:
        return
    planner.payload.hold(name, model_means(model, model.object(name), T_tcp_obj))


def open_gripper(rt: Any, gripper: Any) -> Any:
    """Open the gripper, and from now on plan without a payload."""
    drop_payload(rt)
    return gripper.open()


def forget_placements(rt: Any, name: str | None = None) -> None:
    """Objects moved by someone else (or picked up): tracking is the truth again."""
    placed = rt.belief.put_down
    if name is None:
        placed.clear()
    else:
        placed.pop(name, None)


def surface_indices(model: Any, obj: Any) -> np.ndarray:
    """The object's Gaussians that show a surface: opacity 0.1 or more (all of them where
    fewer than 30 are)."""
    idx = obj.indices
    opac = 1 / (1 + np.exp(-model.splat.params["opacities"].detach().cpu().numpy()[idx]))
    return idx[opac > 0.1] if (opac > 0.1).sum() >= 30 else idx


def object_points(rt: Any, name: str) -> tuple[np.ndarray, np.ndarray]:
    """The object's Gaussian means and surface normals, moved to its current pose (world).

    Faint Gaussians (opacity < 0.1) are left out: they do not show a surface."""
    model = rt.services["scene_model"]
    return model_points(model, model.object(name), object_pose(rt, name))


def model_means(model: Any, obj: Any, T_world_obj: np.ndarray) -> np.ndarray:
    """The object's surface Gaussian means (see :func:`surface_indices`) at ``T_world_obj``
    (no normals: what a shape check needs)."""
    idx = surface_indices(model, obj)
    means = model.splat.params["means"].detach().cpu().numpy()[idx]
    T = T_world_obj @ np.linalg.inv(obj.T_world_obj)
    return means @ T[:3, :3].T + T[:3, 3]


def model_points(model: Any, obj: Any, T_world_obj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`object_points` of object ``obj`` of ``model`` at pose ``T_world_obj``."""
    from pogs_bt.perception.grasping.antipodal import gaussian_normals, surface_normals

    p = model.splat.params
    idx = surface_indices(model, obj)
    means = p["means"].detach().cpu().numpy()[idx]
    normals = surface_normals(means)
    # where a Gaussian is clearly flat its shortest axis is the surface normal, sharper
    # than the neighbourhood's spread on curved parts (a drill's body): use it there
    log_s = p["scales"].detach().cpu().numpy()[idx]
    srt = np.sort(log_s, axis=1)
    flat = srt[:, 0] < srt[:, 1] + np.log(0.3)
    if flat.any():
        own = gaussian_normals(p["quats"].detach().cpu().numpy()[idx], log_s)
        normals[flat] = own[flat]
    T = T_world_obj @ np.linalg.inv(obj.T_world_obj)
    return means @ T[:3, :3].T + T[:3, 3], normals @ T[:3, :3].T


def others_points(rt: Any, name: str, centre: np.ndarray, radius: float = 0.2) -> np.ndarray:
    """Every other object's surface points within ``radius`` (xy) of ``centre``, where
    each is now: what a grasp's fingers or a placed object must not run into."""
    model = rt.services["scene_model"]
    pts = []
    for o in model.objects:
        if o.name == name:
            continue
        m, _ = object_points(rt, o.name)
        pts.append(m[np.linalg.norm(m[:, :2] - centre[:2], axis=1) < radius])
    return np.concatenate(pts) if pts else np.zeros((0, 3))
