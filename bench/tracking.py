"""Tracking benchmark: our tracker vs point-to-plane ICP (open3d) on the same frames.

Sequences come from the simulator (any scene file, user meshes included): the
scripted human moves objects (tier 1: yaw up to 90 degrees; tier 2: any yaw) while the
static camera records; frames are rendered once and every tracker sees the same ones.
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

import numpy as np
import torch

from pogs_bt.clock import SimClock
from pogs_bt.motion.config import RobotSettings
from pogs_bt.perception.tracking.icp import ICPTracker
from pogs_bt.perception.tracking.se3 import pose_error
from pogs_bt.perception.tracking.tracker import LOST, Tracker, TrackerConfig
from pogs_bt.sim.world import SimSettings, SimWorld


def record(scene: str, tier: int, seconds: float, rate: float, seed: int):
    clock = SimClock()
    world = SimWorld(RobotSettings(), clock, SimSettings(scene=scene), seed)
    cam = world.cameras["static"]
    frames = []
    clock.advance(0.1)
    frames.append((cam.read(), world.truth.object_poses()))
    world.perturb(tier)
    n = int(seconds * rate)
    for _ in range(n):
        clock.advance(1.0 / rate)
        frames.append((cam.read(), world.truth.object_poses()))
    return world, frames


def add_s(points: np.ndarray, T_est: np.ndarray, T_true: np.ndarray) -> float:
    """Symmetric average distance: each estimated point to the nearest true point."""
    from scipy.spatial import cKDTree

    a = points @ T_est[:3, :3].T + T_est[:3, 3]
    b = points @ T_true[:3, :3].T + T_true[:3, 3]
    return float(cKDTree(b).query(a)[0].mean())


def evaluate(name, poses_per_frame, frames, model, offsets, lost_flags=None):
    errs_t, errs_r, adds, within = [], [], [], []
    local = {}
    means = model.splat.params["means"].detach().cpu().numpy()
    for o in model.objects:
        pts = means[o.indices]
        local[o.name] = (pts - o.T_world_obj[:3, 3]) @ o.T_world_obj[:3, :3]
        if len(local[o.name]) > 500:
            local[o.name] = local[o.name][:: len(local[o.name]) // 500]
    for poses, (_, true) in zip(poses_per_frame, frames, strict=True):
        for obj_name, T in poses.items():
            lab, off = offsets[obj_name]
            Tt = true[lab] @ off
            dt, dr = pose_error(T, Tt)
            errs_t.append(dt * 100)
            errs_r.append(math.degrees(dr))
            adds.append(add_s(local[obj_name], T, Tt) * 100)
            within.append(dt < 0.02 and math.degrees(dr) < 10)
    return {
        "tracker": name,
        "trans_cm": float(np.mean(errs_t)),
        "rot_deg": float(np.mean(errs_r)),
        "add_s_cm": float(np.mean(adds)),
        "within": float(np.mean(within)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--scene", default="iron_shelf")
    ap.add_argument("--model", default="", help="a trained scene model (default: oracle)")
    ap.add_argument("--tiers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--rate", type=float, default=5.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--iterations", type=int, default=8)
    ap.add_argument("--width", type=int, default=160)
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    torch.set_num_threads(max(1, torch.get_num_threads()))
    rows = []
    for tier in args.tiers:
        _world, frames = record(args.scene, tier, args.seconds, args.rate, args.seed + tier)
        if args.model:
            from pogs_bt.perception.scene_model import SceneModel

            model = SceneModel.load(args.model, args.device)
            kind = "trained"
        else:
            from pogs_bt.sim.oracle_model import oracle_model

            fresh = SimWorld(
                RobotSettings(), SimClock(), SimSettings(scene=args.scene), args.seed + tier
            )
            model = oracle_model(fresh)
            if args.device != "cpu":
                model.splat.params = model.splat.params.to(args.device)
                model.splat.group_ids = model.splat.group_ids.to(args.device)
            kind = "oracle"
        truth = model.meta.get("sim_truth", {})
        offsets = {n: (v["label"], np.asarray(v["T_true_obj"])) for n, v in truth.items()}
        # ours
        tracker = Tracker(model, TrackerConfig(iterations=args.iterations, width=args.width))
        ours, t_ours, losses = [], [], 0
        for k, (frame, _) in enumerate(frames):
            obs = tracker.observe(frame, frame.depth)
            t0 = time.perf_counter()
            if k == 0:
                tracker.start(obs)
            else:
                tracker.step(obs)
                if any(t.state == LOST for t in tracker.tracks):
                    tracker.relocalize(obs)
            t_ours.append(time.perf_counter() - t0)
            ours.append({t.name: t.T_world_obj.copy() for t in tracker.tracks if t.name in offsets})
        losses = sum(t.losses for t in tracker.tracks)
        recov = sum(t.recoveries for t in tracker.tracks)
        # ICP, initialised like ours (from our first-frame estimate)
        icp = ICPTracker(model)
        for g, n in enumerate(icp.names):
            icp.poses[g] = icp.prev[g] = ours[0][n] if n in ours[0] else icp.poses[g]
        icp_poses, t_icp = [ours[0]], []
        for frame, _ in frames[1:]:
            obs = tracker.observe(frame, frame.depth)
            t0 = time.perf_counter()
            poses = icp.step(obs.points)
            t_icp.append(time.perf_counter() - t0)
            icp_poses.append(
                {n: P.copy() for n, P in zip(icp.names, poses, strict=True) if n in offsets}
            )
        r_ours = evaluate("ours", ours, frames, model, offsets)
        r_icp = evaluate("icp", icp_poses, frames, model, offsets)
        r_ours.update(fps=1 / np.mean(t_ours[1:]), losses=losses, recoveries=recov)
        r_icp.update(fps=1 / np.mean(t_icp), losses=0, recoveries=0)
        for r in (r_ours, r_icp):
            r.update(tier=tier, model=kind, frames=len(frames), objects=len(offsets))
            rows.append(r)
    print(f"scene {args.scene}, {args.seconds:g} s at {args.rate:g} Hz, device {args.device}")
    print(
        f"{'tier':>4} {'model':>8} {'tracker':>8} {'trans cm':>9} {'rot deg':>8} {'ADD-S cm':>9} "
        f"{'<2cm,10d':>9} {'loss':>5} {'recov':>6} {'fps':>6}"
    )
    for r in rows:
        print(
            f"{r['tier']:>4} {r['model']:>8} {r['tracker']:>8} {r['trans_cm']:>9.2f} "
            f"{r['rot_deg']:>8.2f} {r['add_s_cm']:>9.2f} {r['within']:>9.2f} {r['losses']:>5} "
            f"{r['recoveries']:>6} {r['fps']:>6.2f}"
        )
    for tier in args.tiers:
        o = next(r for r in rows if r["tier"] == tier and r["tracker"] == "ours")
        i = next(r for r in rows if r["tier"] == tier and r["tracker"] == "icp")
        print(
            f"tier {tier}: translation error ours/ICP {o['trans_cm'] / i['trans_cm']:.2f}, "
            f"rotation ours/ICP {o['rot_deg'] / i['rot_deg']:.2f}, "
            f"fps ours/ICP {o['fps'] / i['fps']:.2f}"
        )


if __name__ == "__main__":
    main()
