"""The realsense driver without a device: its frame conversions, the real library's
answer when nothing is connected, and the message when the library is missing."""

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
    assert "no RealSense device is connected" in capsys.readouterr().err
