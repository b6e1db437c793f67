"""Depth from a side-by-side stereo video through the real camera driver, against the
truth: the simulator renders a scene as a ZED 2 at VGA would see it, with the right eye
turned off parallel by a small rotation (as a real pair is), writes the pair as a
side-by-side video and a ZED factory calibration file, and reads it back through
``uvc_stereo`` (rectified, SGBM depth). Printed: the median relative depth error and
the valid fraction, rectified and, as the baseline, the same pair unrectified.

    python bench/camera_depth.py [--scene iron_shelf] [--rotation-deg 0.8]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import cv2
import numpy as np

from pogs_bt.clock import SimClock, WallClock
from pogs_bt.devices.cameras.calibration import from_zed_conf
from pogs_bt.devices.cameras.uvc_stereo import UvcStereoCamera, split_side_by_side
from pogs_bt.motion.config import RobotSettings
from pogs_bt.perception.cameras import Intrinsics
from pogs_bt.perception.stereo import SGBMStereo, disparities_for
from pogs_bt.sim.world import SimSettings, SimWorld

W, H, FX, BASELINE = 672, 376, 340.0, 0.12


def error(depth: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    ok = (depth > 0) & (truth > 0)
    return float(np.median(np.abs(depth[ok] - truth[ok]) / truth[ok])), float(ok.mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="iron_shelf")
    ap.add_argument("--camera", default="static")
    ap.add_argument("--rotation-deg", type=float, default=0.8, help="the right eye's turn")
    a = ap.parse_args()
    world = SimWorld(RobotSettings(), SimClock(), SimSettings(scene=a.scene))
    K = Intrinsics(W, H, FX, FX, (W - 1) / 2, (H - 1) / 2)
    T_world_left = world.cameras[a.camera].T_world_camera()
    g = world.geometry()
    left = world.renderer.render(g, K, T_world_left)
    axis = np.array([0.3, -0.9, 0.25])
    rvec = np.radians(a.rotation_deg) * axis / np.linalg.norm(axis)
    R, _ = cv2.Rodrigues(rvec)
    T_right_left = np.eye(4)
    T_right_left[:3, :3], T_right_left[:3, 3] = R, [-BASELINE, 0.0, 0.0]
    right = world.renderer.render(g, K, T_world_left @ np.linalg.inv(T_right_left))
    img_l, img_r = world.sensor.apply(left.rgb), world.sensor.apply(right.rgb)
    world.close()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        eye = f"fx={FX}\nfy={FX}\ncx={(W - 1) / 2}\ncy={(H - 1) / 2}\n"
        (folder / "SN1.conf").write_text(
            f"[LEFT_CAM_VGA]\n{eye}[RIGHT_CAM_VGA]\n{eye}[STEREO]\nBaseline={1000 * BASELINE}\n"
            f"RX_VGA={rvec[0]}\nCV_VGA={rvec[1]}\nRZ_VGA={rvec[2]}\n",
            encoding="utf-8",
        )
        sbs = cv2.cvtColor(np.hstack([img_l, img_r]), cv2.COLOR_RGB2BGR)
        writer = cv2.VideoWriter(
            str(folder / "v.avi"), cv2.VideoWriter_fourcc(*"FFV1"), 15, (2 * W, H)
        )
        writer.write(sbs)
        writer.release()
        stereo = SGBMStereo(num_disparities=disparities_for(FX, BASELINE, 0.25))
        calib = from_zed_conf(folder / "SN1.conf", "VGA")
        cam = UvcStereoCamera(
            "static", folder / "v.avi", calib, WallClock(), lambda: T_world_left, realtime=False,
            stereo=stereo,
        )  # fmt: skip
        try:
            frame = cam.read(2.0)
        finally:
            cam.close()
    rect_err, rect_valid = error(frame.depth, left.depth)
    raw_l, raw_r = split_side_by_side(sbs)
    raw_err, raw_valid = error(stereo.depth(raw_l, raw_r, FX, BASELINE), left.depth)
    turn = f"right eye turned {a.rotation_deg} deg"
    print(f"scene {a.scene}, {a.camera} camera as a ZED 2 at VGA, {turn}")
    print(f"rectified:   median depth error {100 * rect_err:.2f}%, valid {100 * rect_valid:.1f}%")
    print(f"unrectified: median depth error {100 * raw_err:.2f}%, valid {100 * raw_valid:.1f}%")
    print(
        f"error rectified/unrectified {rect_err / raw_err:.2f}, valid {rect_valid / raw_valid:.2f}"
    )


if __name__ == "__main__":
    main()
