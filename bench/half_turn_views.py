"""Can the tracking camera tell an object from its half turn? One object of a scene put at
``--yaws`` yaws where it stands; the camera's frame judged (confidence, feature gain) at
the truth and at the truth turned half round about the object's centre, as they are and
refined standing as a close look refines them (20 and 40 iterations).

    python bench/half_turn_views.py MODEL_DIR LABEL [--scene iron_shelf] [--camera static]

A near-symmetric object (a box) fills the same depth and silhouette either way; where its
refined half turn scores at or above the refined truth, no rule on these numbers can pick
the truth from that camera.
"""

from __future__ import annotations

import argparse
import math

from pogs_bt.clock import SimClock
from pogs_bt.geometry import rot_z, turn_about, yaw_pose
from pogs_bt.motion.config import RobotSettings
from pogs_bt.motion.robot_shape import robot_parts
from pogs_bt.perception.scene_model import SceneModel
from pogs_bt.perception.self_filter import robot_pixels
from pogs_bt.perception.tracking.tracker import Tracker, TrackerConfig
from pogs_bt.sim.truth import sim_truth_fn
from pogs_bt.sim.world import SimSettings, SimWorld


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("model", help="a trained scene model of the scene (with its sim truth)")
    ap.add_argument("label", help="the object's true label in the scene, e.g. jigsaw")
    ap.add_argument("--scene", default="iron_shelf")
    ap.add_argument("--camera", default="static")
    ap.add_argument("--yaws", type=int, default=12)
    args = ap.parse_args()
    model = SceneModel.load(args.model, "cpu")
    clock = SimClock()
    world = SimWorld(RobotSettings(), clock, SimSettings(scene=args.scene), 0)
    truth = sim_truth_fn(model, world)
    if truth is None:
        raise SystemExit(f"{args.model} has no simulator truth (train it in the simulator)")
    named = [n for n, v in model.meta["sim_truth"].items() if v["label"] == args.label]
    if not named:
        raise SystemExit(f"no object of the model is the scene's '{args.label}'")
    cam, obj = world.cameras[args.camera], world.object(args.label)
    x0, y0, z0 = obj.T_world_obj[:3, 3]
    tracker = Tracker(model, TrackerConfig())
    g = [t.name for t in tracker.tracks].index(named[0])
    print(f"{named[0]} ({args.label}), {args.camera} camera: confidence / feature gain")
    print(" yaw deg | at truth      | half turn     | refined truth | refined half turn")
    for k in range(args.yaws):
        yaw = 2 * math.pi * k / args.yaws
        obj.T_world_obj = yaw_pose(x0, y0, z0, yaw)
        clock.advance(0.2)
        f = cam.read()
        K = f.intrinsics
        parts = robot_parts(world.robot.kin, world.robot.q, world.gripper.width())
        robot = robot_pixels(parts, f.T_world_camera, K.K, K.width, K.height, f.depth)
        obs = tracker.observe(f, f.depth, exclude=robot)
        at = truth()
        poses = [at[t.name] for t in tracker.tracks]
        half = list(poses)
        half[g] = turn_about(tracker.shapes.centre(g, poses[g]), rot_z(math.pi)) @ poses[g]
        e_true, e_half = tracker.fit.assess_sets(obs, [poses, half])
        r_true, _ = tracker.fit.optimise(obs, poses, [g], 20, (g,))
        r_half, _ = tracker.fit.optimise(obs, half, [g], 40, (g,))
        f_true, f_half = tracker.fit.assess_sets(obs, [r_true, r_half])
        cells = [
            f"{e[g]['confidence']:.3f} / {e[g]['features']:.3f}"
            for e in (e_true, e_half, f_true, f_half)
        ]
        flag = "  <- half turn wins" if f_half[g]["confidence"] >= f_true[g]["confidence"] else ""
        print(f" {math.degrees(yaw):7.0f} | " + " | ".join(cells) + flag, flush=True)


if __name__ == "__main__":
    main()
