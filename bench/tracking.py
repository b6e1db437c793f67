"""Tracking benchmark: our tracker vs point-to-plane ICP (open3d) on the same frames.

Sequences come from the simulator (any scene file, user meshes included), rendered once
so that every tracker sees the same frames:

* ``tier1`` / ``tier2``: the scripted human moves an object (tier 1: yaw up to 90
  degrees; tier 2: any yaw, lifted and tilted), static camera;
* ``crossing``: the human carries one object across the front of another (occlusion);
* ``carried``: the arm carries an object in the gripper (the tracker gets the arm's
  motion as its hint, as in the missions), static camera;
* ``wrist``: the camera is the wrist camera on a moving arm while the human moves an
  object.

The robot's own pixels are filtered out (from its joint angles) for both trackers.
Metrics per sequence: translation / rotation error, ADD-S, fraction within 2 cm and 10
degrees, losses and recoveries, tracker frames per second; then the ratios.

    python bench/tracking.py                              # oracle model of iron_shelf
    python bench/tracking.py --model runs/X/model         # a trained scene model
    python bench/tracking.py --scene my_scene.yaml --tiers 1 2 --seconds 8
    python bench/tracking.py --device cuda                # GPU mode (gsplat not needed)

The oracle model (true meshes, Lab-colour features) isolates the tracker from model
quality; a trained model measures the whole chain. Both are labelled in the output.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass

import numpy as np

from pogs_bt.clock import SimClock
from pogs_bt.geometry import pose_error, yaw_of
from pogs_bt.motion.config import RobotSettings
from pogs_bt.motion.robot_shape import robot_parts
from pogs_bt.perception.self_filter import robot_pixels
from pogs_bt.perception.tracking.icp import ICPTracker
from pogs_bt.perception.tracking.tracker import LOST, Hint, Tracker, TrackerConfig
from pogs_bt.sim.world import SimSettings, SimWorld


@dataclass
class Recording:
    name: str
    frames: list  # (StereoFrame, true poses by label, robot pixels, T_world_tcp, held label)


def _tcp_down(kin, xyz: np.ndarray, yaw: float, q_near: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    c, s_ = math.cos(yaw), math.sin(yaw)
    T[:3, :3] = np.array([[c, s_, 0.0], [s_, -c, 0.0], [0.0, 0.0, -1.0]])  # z down
    T[:3, 3] = xyz
    return kin.ik_nearest(T, q_near)


def record(scene: str, kind: str, seconds: float, rate: float, seed: int) -> Recording:
    clock = SimClock()
    world = SimWorld(RobotSettings(), clock, SimSettings(scene=scene), seed)
    cam = world.cameras["wrist" if kind == "wrist" else "static"]
    movable = [o for o in world.objects if o.movable]
    n = int(seconds * rate)
    arm_path: list[np.ndarray] = []
    clock.advance(0.1)
    frames = []

    def grab() -> None:
        f = cam.read()
        K = f.intrinsics
        parts = robot_parts(world.robot.kin, world.robot.q, world.gripper.width())
        robot = robot_pixels(parts, f.T_world_camera, K.K, K.width, K.height, f.depth)
        held = world.held.label if world.held is not None else None
        frames.append((f, world.truth.object_poses(), robot, world.tcp_pose(), held))

    if kind == "carried":  # the arm holds the object from the first frame
        obj = movable[0]
        zs = obj.world_vertices()[:, 2]
        top = obj.T_world_obj[:3, 3] + [0.0, 0.0, 0.5 * float(zs.max() - zs.min())]
        q0 = _tcp_down(world.robot.kin, top, yaw_of(obj.T_world_obj), world.robot.q)
        q1 = _tcp_down(world.robot.kin, top + np.array([0.05, -0.15, 0.15]), 0.6, q0)
        world.robot.q = q0
        world.held, obj.held = obj, True
        world.T_tcp_held = np.linalg.inv(world.tcp_pose()) @ obj.T_world_obj
        arm_path = [q0 + (q1 - q0) * min(1.0, k / (0.7 * n)) for k in range(n + 1)]
    elif kind == "wrist":
        q0 = world.robot.q.copy()
        q1 = q0 + np.array([0.45, 0.1, -0.1, 0.05, 0.0, 0.0])
        arm_path = [q0 + (q1 - q0) * 0.5 * (1 - math.cos(math.pi * k / n)) for k in range(n + 1)]
    grab()
    if kind in ("tier1", "tier2"):
        world.perturb(int(kind[-1]))
    elif kind == "wrist":
        world.perturb(1)
    elif kind == "crossing":
        a, b = movable[0], next(o for o in world.objects if o is not movable[0])
        to_cam = cam.T_world_camera()[:2, 3] - b.T_world_obj[:2, 3]
        to_cam /= np.linalg.norm(to_cam)
        front = b.T_world_obj[:2, 3] + 0.18 * to_cam  # between the camera and b
        x0, y0, x1, y1 = world.table_bounds
        past = np.clip(2 * front - a.T_world_obj[:2, 3], [x0 + 0.1, y0 + 0.1], [x1 - 0.1, y1 - 0.1])
        now = clock.now()
        for xy in (front, past):
            goal = a.T_world_obj.copy()
            goal[:2, 3] = xy
            now = world.human.move(a, goal, now, lift=0.03)
    for k in range(n):
        if arm_path:
            world.robot.q = arm_path[k + 1]
        clock.advance(1.0 / rate)
        if world.held is not None:
            world.held.T_world_obj = world.tcp_pose() @ world.T_tcp_held
        grab()
    return Recording(kind, frames)


def add_s(points: np.ndarray, T_est: np.ndarray, T_true: np.ndarray) -> float:
    """Symmetric average distance: each estimated point to the nearest true point."""
    from scipy.spatial import cKDTree

    a = points @ T_est[:3, :3].T + T_est[:3, 3]
    b = points @ T_true[:3, :3].T + T_true[:3, 3]
    return float(cKDTree(b).query(a)[0].mean())


def evaluate(name, poses_per_frame, frames, model, offsets, lost_flags=None):
    errs_t, errs_r, adds, within = [], [], [], []
    per_object: dict[str, list[tuple[float, float]]] = {}
    local = {}
    means = model.splat.params["means"].detach().cpu().numpy()
    for o in model.objects:
        pts = means[o.indices]
        local[o.name] = (pts - o.T_world_obj[:3, 3]) @ o.T_world_obj[:3, :3]
        if len(local[o.name]) > 500:
            local[o.name] = local[o.name][:: len(local[o.name]) // 500]
    for poses, (_, true, *_rest) in zip(poses_per_frame, frames, strict=True):
        for obj_name, T in poses.items():
            lab, off = offsets[obj_name]
            Tt = true[lab] @ off
            dt, dr = pose_error(T, Tt)
            errs_t.append(dt * 100)
            errs_r.append(math.degrees(dr))
            adds.append(add_s(local[obj_name], T, Tt) * 100)
            within.append(dt < 0.02 and math.degrees(dr) < 10)
            per_object.setdefault(obj_name, []).append((dt * 100, math.degrees(dr)))
    return {
        "per_object": {n: np.mean(v, axis=0).round(2).tolist() for n, v in per_object.items()},
        "tracker": name,
        "trans_cm": float(np.mean(errs_t)),
        "rot_deg": float(np.mean(errs_r)),
        "add_s_cm": float(np.mean(adds)),
        "within": float(np.mean(within)),
    }


def run_ours(model, rec: Recording, args) -> tuple[list[dict], list[float], int, int]:
    """Our tracker over a recording, as the missions run it: self-filtered frames, the
    arm's motion as the hint for a held object, a search whenever something is lost."""
    cfg = TrackerConfig(
        iterations=args.iterations,
        width=args.width,
        yaw_search=args.yaw_search,
        hold_still=args.hold_still,
        keep_upright=args.keep_upright,
    )
    tracker = Tracker(model, cfg)
    names = {t.name for t in tracker.tracks}
    label_of = {n: v["label"] for n, v in model.meta.get("sim_truth", {}).items()}
    poses, times, T_tcp_obj = [], [], {}
    for k, (frame, _true, robot, T_tcp, held) in enumerate(rec.frames):
        obs = tracker.observe(frame, frame.depth, exclude=robot)
        t0 = time.perf_counter()
        if k == 0:
            tracker.start(obs)
            for t in tracker.tracks:  # the grasp offset, from the first estimate
                if held is not None and label_of.get(t.name) == held:
                    T_tcp_obj[t.name] = np.linalg.inv(T_tcp) @ t.T_world_obj
        else:
            grip = {"pivot": T_tcp[:3, 3], "axis": T_tcp[:3, 1]}  # as the missions give it
            tracker.step(obs, {n: Hint(T_tcp @ off, **grip) for n, off in T_tcp_obj.items()})
            if any(t.state == LOST for t in tracker.tracks):
                tracker.relocalize(obs)
        times.append(time.perf_counter() - t0)
        poses.append({t.name: t.T_world_obj.copy() for t in tracker.tracks if t.name in names})
    losses = sum(t.losses for t in tracker.tracks)
    recoveries = sum(t.recoveries for t in tracker.tracks)
    return poses, times, losses, recoveries


def run_icp(model, rec: Recording, first: dict, args) -> tuple[list[dict], list[float]]:
    """ICP initialised like ours (from our first-frame estimate), on the same points."""
    prep = Tracker(model, TrackerConfig(width=args.width))  # only to prepare the frames
    icp = ICPTracker(model)
    for g, n in enumerate(icp.names):
        icp.poses[g] = icp.prev[g] = first[n] if n in first else icp.poses[g]
    poses, times = [first], []
    for frame, _true, robot, _tcp, _held in rec.frames[1:]:
        obs = prep.observe(frame, frame.depth, exclude=robot)
        t0 = time.perf_counter()
        out = icp.step(obs.points)
        times.append(time.perf_counter() - t0)
        poses.append({n: P.copy() for n, P in zip(icp.names, out, strict=True)})
    return poses, times


def load_model(args, seed: int):
    if args.model:
        from pogs_bt.perception.scene_model import SceneModel

        return SceneModel.load(args.model, args.device), "trained"
    from pogs_bt.sim.oracle_model import oracle_model

    fresh = SimWorld(RobotSettings(), SimClock(), SimSettings(scene=args.scene), seed)
    model = oracle_model(fresh)
    if args.device != "cpu":
        model.splat.params = model.splat.params.to(args.device)
        model.splat.group_ids = model.splat.group_ids.to(args.device)
    return model, "oracle"


SEQUENCES = ("tier1", "tier2", "crossing", "carried", "wrist")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--scene", default="iron_shelf")
    ap.add_argument("--model", default="", help="a trained scene model (default: oracle)")
    ap.add_argument("--sequences", nargs="+", default=list(SEQUENCES), choices=SEQUENCES)
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--rate", type=float, default=5.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--iterations", type=int, default=8)
    ap.add_argument("--width", type=int, default=160)
    ap.add_argument("--device", default="cpu")
    ap.add_argument(
        "--no-yaw-search",
        dest="yaw_search",
        action="store_false",
        help="leave out the search about world up when an object's fit degrades",
    )
    ap.add_argument(
        "--no-hold",
        dest="hold_still",
        action="store_false",
        help="take every frame's fit, also where it explains a still object no better",
    )
    ap.add_argument(
        "--no-upright",
        dest="keep_upright",
        action="store_false",
        help="leave a still object's small tilt as fitted (no upright snap)",
    )
    args = ap.parse_args()
    rows = []
    for i, kind in enumerate(args.sequences):
        rec = record(args.scene, kind, args.seconds, args.rate, args.seed + i)
        model, model_kind = load_model(args, args.seed + i)
        truth = model.meta.get("sim_truth", {})
        offsets = {n: (v["label"], np.asarray(v["T_true_obj"])) for n, v in truth.items()}
        ours, t_ours, losses, recov = run_ours(model, rec, args)
        icp_poses, t_icp = run_icp(model, rec, ours[0], args)
        keep = [{n: P for n, P in f.items() if n in offsets} for f in ours]
        r_ours = evaluate("ours", keep, rec.frames, model, offsets)
        keep = [{n: P for n, P in f.items() if n in offsets} for f in icp_poses]
        r_icp = evaluate("icp", keep, rec.frames, model, offsets)
        r_ours.update(fps=1 / np.mean(t_ours[1:]), losses=losses, recoveries=recov)
        r_icp.update(fps=1 / np.mean(t_icp), losses=0, recoveries=0)
        for r in (r_ours, r_icp):
            r.update(sequence=kind, model=model_kind, frames=len(rec.frames), objects=len(offsets))
            rows.append(r)
        print(f"  {kind}: done ({len(rec.frames)} frames)", flush=True)
    print(f"scene {args.scene}, {args.seconds:g} s at {args.rate:g} Hz, device {args.device}")
    print(
        f"{'sequence':>9} {'model':>7} {'tracker':>7} {'trans cm':>9} {'rot deg':>8} "
        f"{'ADD-S cm':>9} {'<2cm,10d':>9} {'loss':>5} {'recov':>6} {'fps':>6}"
    )
    for r in rows:
        print(
            f"{r['sequence']:>9} {r['model']:>7} {r['tracker']:>7} {r['trans_cm']:>9.2f} "
            f"{r['rot_deg']:>8.2f} {r['add_s_cm']:>9.2f} {r['within']:>9.2f} {r['losses']:>5} "
            f"{r['recoveries']:>6} {r['fps']:>6.2f}"
        )
    for kind in args.sequences:
        o = next(r for r in rows if r["sequence"] == kind and r["tracker"] == "ours")
        i = next(r for r in rows if r["sequence"] == kind and r["tracker"] == "icp")
        print(
            f"{kind}: translation error ours/ICP {o['trans_cm'] / i['trans_cm']:.2f}, "
            f"rotation ours/ICP {o['rot_deg'] / i['rot_deg']:.2f}, "
            f"ADD-S ours/ICP {o['add_s_cm'] / i['add_s_cm']:.2f}, "
            f"fps ours/ICP {o['fps'] / i['fps']:.2f}"
        )
    print("per object, ours (cm / deg):")
    for r in rows:
        if r["tracker"] == "ours":
            per = ", ".join(f"{n} {t:.2f} / {d:.1f}" for n, (t, d) in r["per_object"].items())
            print(f"  {r['sequence']}: {per}")
    o = [r for r in rows if r["tracker"] == "ours"]
    i = [r for r in rows if r["tracker"] == "icp"]
    ot, orot = (float(np.mean([r[k] for r in o])) for k in ("trans_cm", "rot_deg"))
    it, irot = (float(np.mean([r[k] for r in i])) for k in ("trans_cm", "rot_deg"))
    print(
        f"all: ours {ot:.2f} cm {orot:.2f} deg, ICP {it:.2f} cm {irot:.2f} deg; "
        f"ours/ICP {ot / it:.2f} (translation) {orot / irot:.2f} (rotation)"
    )


if __name__ == "__main__":
    main()
