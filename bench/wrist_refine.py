"""Refining an object's pose from the wrist camera vs from the static camera.

The grasp's look (``grasp`` with ``look: true``) stands the wrist camera above the
object and refines its tracked pose there. This measures, on the same displaced
estimate, the error left after :meth:`Tracker.refine` in the static camera's frame and
in wrist frames at several heights (oracle model of iron_shelf; the wrist camera looks
down at the object from a little to the side)::

    python bench/wrist_refine.py [--heights 0.25 0.35 0.45] [--offset-cm 2 -1] [--yaw-deg 10]

Stereo from the 6 cm wrist pair is biased when the object is closer than about 35 cm,
which is why the look stands back.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from pogs_bt.clock import SimClock
from pogs_bt.geometry import exp_so3, pose_error
from pogs_bt.motion.config import RobotSettings
from pogs_bt.motion.kinematics import invert
from pogs_bt.motion.robot_shape import robot_parts
from pogs_bt.perception.cameras import look_at
from pogs_bt.perception.self_filter import robot_pixels
from pogs_bt.perception.tracking.tracker import Tracker
from pogs_bt.sim.oracle_model import oracle_model
from pogs_bt.sim.truth import sim_truth_fn
from pogs_bt.sim.world import SimSettings, SimWorld


def _observe(tracker: Tracker, world: SimWorld, camera: str):
    frame = world.cameras[camera].read()
    K = frame.intrinsics
    parts = robot_parts(world.robot.kin, world.robot.q, world.gripper.width())
    robot = robot_pixels(parts, frame.T_world_camera, K.K, K.width, K.height, frame.depth)
    return tracker.observe(frame, frame.depth, exclude=robot)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--object", default="clothes_iron")
    ap.add_argument("--heights", type=float, nargs="+", default=[0.25, 0.35, 0.45])
    ap.add_argument("--offset-cm", type=float, nargs=2, default=[2.0, -1.0])
    ap.add_argument("--yaw-deg", type=float, default=10.0)
    ap.add_argument("--iterations", type=int, default=20)
    args = ap.parse_args()

    clock = SimClock()
    world = SimWorld(RobotSettings(), clock, SimSettings(scene="iron_shelf"), seed=0)
    model = oracle_model(world)
    truth = sim_truth_fn(model, world)
    tracker = Tracker(model)
    tracker.cfg.relocalize_iterations = args.iterations
    clock.advance(0.1)
    tracker.start(_observe(tracker, world, "static"))
    T_true = truth()[args.object]
    off = T_true.copy()
    off[:2, 3] += np.asarray(args.offset_cm) / 100
    off[:3, :3] = exp_so3(np.array([0.0, 0.0, math.radians(args.yaw_deg)])) @ off[:3, :3]
    track = tracker.track(args.object)
    e0 = pose_error(off, T_true)
    print(f"{args.object}: start {e0[0] * 100:.2f} cm / {math.degrees(e0[1]):.1f} deg off")
    print(f"{'view':>16} {'trans cm':>9} {'rot deg':>8} {'conf':>6}  vs static (trans, rot)")

    def refine(obs) -> tuple[float, float, float]:
        track.T_world_obj = track.T_prev = off.copy()
        tracker.refine(obs, [args.object])
        e = pose_error(track.T_world_obj, T_true)
        return e[0] * 100, math.degrees(e[1]), track.confidence

    base = refine(_observe(tracker, world, "static"))
    print(f"{'static':>16} {base[0]:9.2f} {base[1]:8.1f} {base[2]:6.2f}")
    kin = world.robot.kin
    T_camera_tcp = invert(kin.T_flange_camera) @ kin.T_flange_tcp
    for h in args.heights:
        eye = T_true[:3, 3] + np.array([0.05, 0.0, h])
        T_tcp = look_at(eye, T_true[:3, 3], 0.0) @ T_camera_tcp
        world.robot.q = kin.ik_nearest(T_tcp, world.robot.q)
        clock.advance(0.1)
        r = refine(_observe(tracker, world, "wrist"))
        print(
            f"{f'wrist {h:.2f} m up':>16} {r[0]:9.2f} {r[1]:8.1f} {r[2]:6.2f}"
            f"  {r[0] / max(base[0], 1e-9):.2f}, {r[1] / max(base[1], 1e-9):.2f}"
        )


if __name__ == "__main__":
    main()
