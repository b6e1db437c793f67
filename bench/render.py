"""Simulator rendering speed: one stereo pair at 640x360 (target: under 60 ms on 2 cores).

Baseline in the same run: open3d's bare ``cast_rays`` for the same rays (what any
ray-cast renderer must pay), so the ratio shows what texturing and shading add.
Also prints SGBM stereo depth on the pair, which the default depth mode adds.

    python bench/render.py [--scene iron_shelf] [--frames 20]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from pogs_bt.clock import SimClock
from pogs_bt.motion.config import RobotSettings
from pogs_bt.sim.world import SimSettings, SimWorld


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scene", default="iron_shelf")
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--camera", default="static")
    args = parser.parse_args()

    world = SimWorld(RobotSettings(), SimClock(), SimSettings(scene=args.scene, depth="none"))
    cam = world.cameras[args.camera]
    K = cam.intrinsics
    world.render_frame(cam, 0.0)  # warm up
    pair_ms, cast_ms, sgbm_ms = [], [], []
    for _i in range(args.frames):
        world.clock.advance(0.05)
        t0 = time.perf_counter()
        frame = world.render_frame(cam, world.clock.now())
        pair_ms.append((time.perf_counter() - t0) * 1e3)
        g = world.geometry()
        T = cam.T_world_camera()
        dirs = world.renderer.camera_rays(K) @ T[:3, :3].T.astype(np.float32)
        t0 = time.perf_counter()
        g.cast(np.broadcast_to(T[:3, 3].astype(np.float32), dirs.shape), dirs)
        g.cast(np.broadcast_to(T[:3, 3].astype(np.float32), dirs.shape), dirs)
        cast_ms.append((time.perf_counter() - t0) * 1e3)
        t0 = time.perf_counter()
        cam._stereo.depth(frame.left, frame.right, K.fx, cam.baseline)
        sgbm_ms.append((time.perf_counter() - t0) * 1e3)
    world.close()
    med = statistics.median
    print(f"scene {args.scene}, camera {args.camera}, {K.width}x{K.height}, {args.frames} frames")
    print(f"{'bare cast_rays, 2 images (baseline)':40s} {med(cast_ms):7.1f} ms")
    print(
        f"{'stereo pair: geometry + RGB/depth/ids':40s} {med(pair_ms):7.1f} ms"
        f"   (target < 60; ratio to bare casts {med(pair_ms) / med(cast_ms):.2f}x)"
    )
    print(
        f"{'SGBM depth on the pair':40s} {med(sgbm_ms):7.1f} ms"
        f"   ({cam._stereo._matcher.getNumDisparities()} disparities)"
    )


if __name__ == "__main__":
    main()
