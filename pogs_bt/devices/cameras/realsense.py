"""``realsense``: an Intel RealSense D4xx through ``pyrealsense2`` (on the package index:
``pip install pyrealsense2``).

The two infrared imagers are the stereo pair (rectified by the device, 8-bit grey,
handed out as RGB with three equal channels), with the device's own depth, which is
in the left imager's view, so it needs no alignment. The intrinsics and the baseline
are the ones the device reports. The projector's dot pattern helps the depth but shows
in the images the tracker's features are computed on: ``emitter`` chooses. A grab thread
keeps the newest frame only, stamped with the run's clock; no frame within the timeout
is a :class:`~pogs_bt.perception.cameras.CameraFault`.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from typing import Any

import numpy as np

from pogs_bt.clock import Clock
from pogs_bt.devices.cameras.latest import LatestFrameCamera
from pogs_bt.perception.cameras import CameraFault, Intrinsics, StereoFrame

# the infrared modes a D4xx streams at 30 fps, by the names the ZED files use
REALSENSE_RESOLUTIONS: dict[str, tuple[int, int]] = {"HD": (1280, 720), "VGA": (640, 480)}


def import_realsense(camera: str) -> Any:
    """``pyrealsense2``, or a fault that says how to get it."""
    try:
        import pyrealsense2 as rs
    except ImportError:
        raise CameraFault(
            camera, "the realsense driver needs pyrealsense2 (pip install pyrealsense2)"
        ) from None
    return rs


def ir_to_rgb(grey: np.ndarray) -> np.ndarray:
    """An 8-bit infrared image (H, W) as RGB (H, W, 3), the channels equal."""
    if grey.ndim != 2 or grey.dtype != np.uint8:
        raise ValueError(f"an infrared image is H x W uint8, not {grey.shape} {grey.dtype}")
    return np.repeat(grey[:, :, None], 3, axis=2)


def depth_to_metres(z16: np.ndarray, scale: float) -> np.ndarray:
    """The device's 16-bit depth (units of ``scale`` m, 0 = none) in metres (float32)."""
    if z16.ndim != 2 or z16.dtype != np.uint16:
        raise ValueError(f"a depth image is H x W uint16, not {z16.shape} {z16.dtype}")
    if not 0 < scale < 0.1:
        raise ValueError(f"a depth scale of {scale} m per unit is not a RealSense's")
    return z16.astype(np.float32) * np.float32(scale)


class RealSenseCamera(LatestFrameCamera):
    """A RealSense D4xx's infrared pair and depth (see the module docstring); ``source``
    is a device index (in the order the library lists them) or a serial number."""

    def __init__(
        self,
        name: str,
        source: int | str,
        clock: Clock,
        T_world_camera: Callable[[], np.ndarray],
        resolution: str = "HD",
        fps: float = 30.0,
        timeout_s: float = 1.0,
        emitter: bool = True,
    ) -> None:
        rs = import_realsense(name)
        super().__init__(name, clock, T_world_camera, fps, timeout_s)
        devices = list(rs.context().query_devices())
        if not devices:
            raise CameraFault(name, "no RealSense device is connected")
        serials = [d.get_info(rs.camera_info.serial_number) for d in devices]
        if isinstance(source, int):
            if not 0 <= source < len(serials):
                raise CameraFault(name, f"no RealSense device {source}; found {', '.join(serials)}")
            serial = serials[source]
        elif str(source) in serials:
            serial = str(source)
        else:
            raise CameraFault(name, f"no RealSense {source}; found {', '.join(serials)}")
        w, h = REALSENSE_RESOLUTIONS[resolution]
        config = rs.config()
        config.enable_device(serial)
        for index in (1, 2):
            config.enable_stream(rs.stream.infrared, index, w, h, rs.format.y8, int(fps))
        config.enable_stream(rs.stream.depth, w, h, rs.format.z16, int(fps))
        self._pipeline = rs.pipeline()
        try:
            profile = self._pipeline.start(config)
        except RuntimeError as exc:
            raise CameraFault(name, f"RealSense {serial} would not start: {exc}") from None
        try:
            self._configure(rs, profile, emitter)
        except BaseException:  # started but not usable: let the device go
            with contextlib.suppress(RuntimeError):
                self._pipeline.stop()
            raise
        self._wait_ms = int(1000 * max(self.timeout_s, 2.0 / self.fps))
        self.start_grabbing()

    def _configure(self, rs: Any, profile: Any, emitter: bool) -> None:
        """Depth scale, projector, intrinsics and baseline from the started device."""
        sensor = profile.get_device().first_depth_sensor()
        self._scale = float(sensor.get_depth_scale())
        if sensor.supports(rs.option.emitter_enabled):
            sensor.set_option(rs.option.emitter_enabled, 1.0 if emitter else 0.0)
        left = profile.get_stream(rs.stream.infrared, 1).as_video_stream_profile()
        right = profile.get_stream(rs.stream.infrared, 2).as_video_stream_profile()
        k = left.get_intrinsics()
        self.intrinsics = Intrinsics(k.width, k.height, k.fx, k.fy, k.ppx, k.ppy)
        self.baseline = float(abs(left.get_extrinsics_to(right).translation[0]))

    def grab_once(self) -> StereoFrame | None:
        try:
            frames = self._pipeline.wait_for_frames(self._wait_ms)
        except RuntimeError as exc:  # no frame within the wait: unplugged, stopped
            self.stopped_why = str(exc)
            return None
        left = ir_to_rgb(np.asanyarray(frames.get_infrared_frame(1).get_data()))
        right = ir_to_rgb(np.asanyarray(frames.get_infrared_frame(2).get_data()))
        depth = depth_to_metres(np.asanyarray(frames.get_depth_frame().get_data()), self._scale)
        return self.frame(left, right, depth)

    def close(self) -> None:
        """Stop the grab thread and the device's streams."""
        self.stop_grabbing()
        with contextlib.suppress(RuntimeError):  # already stopped (unplugged)
            self._pipeline.stop()
