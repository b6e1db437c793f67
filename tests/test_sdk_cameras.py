"""The SDK camera drivers (realsense, zed) without a device: their frame conversions, the
real pyrealsense2's answer when nothing is connected, the message when a library is
missing, and the latest-only reads they share."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from pogs_bt.clock import WallClock
from pogs_bt.devices.cameras.config import CameraConfig
from pogs_bt.devices.cameras.realsense import (
    RealSenseCamera,
    depth_to_metres,
    import_realsense,
    ir_to_rgb,
)
from pogs_bt.perception.cameras import CameraFault

POSE = np.eye(4).tolist()


def test_infrared_and_depth_images_convert_to_the_frames_the_tracker_reads():
    grey = np.arange(12, dtype=np.uint8).reshape(3, 4)
    rgb = ir_to_rgb(grey)
    assert rgb.shape == (3, 4, 3) and (rgb[..., 0] == grey).all() and (rgb[..., 2] == grey).all()
    z16 = np.array([[0, 1000], [65535, 250]], np.uint16)
    metres = depth_to_metres(z16, 0.001)
    assert metres.dtype == np.float32 and metres[0, 0] == 0.0
    assert np.allclose(metres, [[0.0, 1.0], [65.535, 0.25]])
    with pytest.raises(ValueError, match="H x W uint8"):
        ir_to_rgb(np.zeros((3, 4, 3), np.uint8))
    with pytest.raises(ValueError, match="H x W uint16"):
        depth_to_metres(np.zeros((3, 4), np.float32), 0.001)
    with pytest.raises(ValueError, match="not a RealSense's"):
        depth_to_metres(z16, 1.0)


def test_with_no_device_connected_the_camera_says_so():
    import pyrealsense2  # noqa: F401  a dev dependency: the real library, no device

    with pytest.raises(CameraFault, match="no RealSense device is connected"):
        RealSenseCamera("static", 0, WallClock(), lambda: np.eye(4))


def test_without_the_library_the_fault_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)
    with pytest.raises(CameraFault, match="pip install pyrealsense2"):
        import_realsense("wrist")


def test_a_realsense_needs_no_calibration_file_and_a_side_by_side_camera_does():
    config = CameraConfig(driver="realsense", source="123456789", T_world_camera=POSE)
    assert config.calibration is None and config.emitter
    with pytest.raises(ValueError, match="uvc_stereo needs a calibration file"):
        CameraConfig(source=0, T_world_camera=POSE)
    with pytest.raises(ValueError, match="HD \\(1280x720\\) or VGA"):
        CameraConfig(driver="realsense", source=0, resolution="2K", T_world_camera=POSE)


def test_camera_check_on_a_realsense_that_is_not_there_exits_3(tmp_path, capsys):
    from pogs_bt.cli import main

    mission = tmp_path / "cell.yaml"
    mission.write_text(
        "mission: cell\nrobot: {driver: ur_rtde, host: 127.0.0.1}\n"
        "world:\n  backend: real\n  cameras:\n"
        f"    static: {{driver: realsense, source: 0, T_world_camera: {POSE}}}\n"
        "tree: succeed\n",
        encoding="utf-8",
    )
    assert main(["camera", "check", str(mission), "-o", str(tmp_path / "out")]) == 3
    assert "no RealSense device is connected" in capsys.readouterr().out


# --- the ZED SDK driver and what the SDK-backed drivers share -------------------------


def test_zed_images_and_depth_convert_and_without_the_sdk_the_fault_says_where_it_is(
    monkeypatch,
):
    from pogs_bt.devices.cameras.zed import bgra_to_rgb, import_zed, zed_depth_to_metres

    bgra = np.zeros((2, 3, 4), np.uint8)
    bgra[..., 0], bgra[..., 1], bgra[..., 2], bgra[..., 3] = 10, 20, 30, 255
    rgb = bgra_to_rgb(bgra)
    assert (
        rgb.shape == (2, 3, 3) and rgb.flags["C_CONTIGUOUS"] and (rgb[0, 0] == [30, 20, 10]).all()
    )
    depth = zed_depth_to_metres(np.array([[1.5, np.nan], [np.inf, -np.inf]], np.float32))
    assert depth.tolist() == [[1.5, 0.0], [0.0, 0.0]]
    with pytest.raises(ValueError, match="H x W x 4 uint8"):
        bgra_to_rgb(np.zeros((2, 3, 3), np.uint8))
    monkeypatch.setitem(sys.modules, "pyzed", None)
    monkeypatch.setitem(sys.modules, "pyzed.sl", None)
    with pytest.raises(CameraFault, match=r"needs the ZED SDK's pyzed .*uvc_stereo"):
        import_zed("static")
    config = CameraConfig(driver="zed", source=0, resolution="FHD", T_world_camera=POSE)
    from pogs_bt.devices.cameras.config import open_camera
    from pogs_bt.paths import PathPolicy

    with pytest.raises(CameraFault, match="pyzed"):
        open_camera("static", config, WallClock(), PathPolicy())


def test_the_sdk_drivers_hand_out_the_newest_frame_and_fault_when_frames_stop():
    """The grab loop and latest-only reads they share, on a source of synthetic frames."""
    import threading
    import time

    from pogs_bt.devices.cameras.latest import LatestFrameCamera
    from pogs_bt.perception.cameras import Intrinsics

    class Synthetic(LatestFrameCamera):
        def __init__(self) -> None:
            super().__init__("static", WallClock(), lambda: np.eye(4), fps=50, timeout_s=0.3)
            self.intrinsics, self.baseline = Intrinsics(4, 3, 2.0, 2.0, 1.5, 1.0), 0.12
            self.left_to_give, self.given, self.failed_once = threading.Semaphore(0), 0, False
            self.start_grabbing()

        def grab_once(self):
            if self.given == 0 and not self.failed_once:  # a bad first frame
                self.failed_once = True
                raise RuntimeError("incomplete frameset")
            if not self.left_to_give.acquire(timeout=0.05):
                self.stopped_why = "the device gave nothing"
                return None
            self.given += 1
            img = np.full((3, 4, 3), self.given, np.uint8)
            return self.frame(img, img, np.ones((3, 4), np.float32))

    cam = Synthetic()
    try:
        with pytest.raises(CameraFault, match=r"no frame within 0\.30 s"):
            cam.read()  # nothing yet
        for _ in range(3):
            cam.left_to_give.release()
        deadline = time.monotonic() + 2
        while cam.given < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.1)
        frame = cam.read()  # the grab loop went on past the bad frame
        assert frame.left[0, 0, 0] == 3 and cam.read() is frame  # the newest, the same
        assert cam.grabbed == 3 and cam.dropped == 2  # two replaced before any read
        assert frame.T_world_camera.shape == (4, 4) and cam.newest_t() == frame.t
        time.sleep(0.4)  # no new frame for longer than the timeout
        with pytest.raises(CameraFault, match="the device gave nothing"):
            cam.read()
    finally:
        cam.stop_grabbing()
