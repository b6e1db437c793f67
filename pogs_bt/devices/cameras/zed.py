"""``zed``: a Stereolabs ZED 2 / ZED Mini through the ZED SDK's ``pyzed`` (installed with
the SDK, not from the package index; without it, ``uvc_stereo`` reads the same camera).

The SDK rectifies the pair and computes its own depth (``NEURAL`` mode, metres); the
intrinsics and baseline are the ones it reports for the rectified left camera. Images
come as BGRA and are handed out as RGB; depth the SDK could not measure (NaN, +-inf)
becomes 0, as everywhere in pogs-bt. A grab thread keeps the newest frame only; no
frame within the timeout is a :class:`~pogs_bt.perception.cameras.CameraFault`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from pogs_bt.clock import Clock
from pogs_bt.devices.cameras.latest import LatestFrameCamera
from pogs_bt.perception.cameras import CameraFault, Intrinsics, StereoFrame

# the SDK's resolution names for the per-eye resolutions of the calibration files
ZED_SDK_RESOLUTIONS = {"2K": "HD2K", "FHD": "HD1080", "HD": "HD720", "VGA": "VGA"}


def import_zed(camera: str) -> Any:
    """``pyzed.sl``, or a fault that says where it comes from."""
    try:
        import pyzed.sl as sl
    except ImportError:
        raise CameraFault(
            camera,
            "the zed driver needs the ZED SDK's pyzed (installed with the SDK; or use "
            "driver: uvc_stereo with the camera's SN<serial>.conf)",
        ) from None
    return sl


def bgra_to_rgb(bgra: np.ndarray) -> np.ndarray:
    """An SDK image (H, W, 4) BGRA uint8 as RGB (H, W, 3), a copy the SDK cannot reuse."""
    if bgra.ndim != 3 or bgra.shape[2] != 4 or bgra.dtype != np.uint8:
        raise ValueError(f"a ZED image is H x W x 4 uint8, not {bgra.shape} {bgra.dtype}")
    return np.ascontiguousarray(bgra[:, :, 2::-1])


def zed_depth_to_metres(depth: np.ndarray) -> np.ndarray:
    """The SDK's depth (float32 m; NaN, +-inf or <= 0 where it measured none) with 0 for
    none, as the tracker and the scan read depth."""
    if depth.ndim != 2:
        raise ValueError(f"a ZED depth map is H x W, not {depth.shape}")
    out = np.asarray(depth, np.float32).copy()
    out[~np.isfinite(out) | (out <= 0)] = 0.0
    return out


class ZedCamera(LatestFrameCamera):
    """A ZED through its SDK (see the module docstring); ``source`` is a camera index or
    its serial number."""

    def __init__(
        self,
        name: str,
        source: int | str,
        clock: Clock,
        T_world_camera: Callable[[], np.ndarray],
        resolution: str = "HD",
        fps: float = 30.0,
        timeout_s: float = 1.0,
    ) -> None:
        sl = import_zed(name)
        super().__init__(name, clock, T_world_camera, fps, timeout_s)
        init = sl.InitParameters()
        init.camera_resolution = getattr(sl.RESOLUTION, ZED_SDK_RESOLUTIONS[resolution])
        init.camera_fps = int(fps)
        init.depth_mode = sl.DEPTH_MODE.NEURAL
        init.coordinate_units = sl.UNIT.METER
        if isinstance(source, int):
            init.set_from_camera_id(source)
        elif str(source).isdigit():
            init.set_from_serial_number(int(source))
        else:
            raise CameraFault(name, f"a ZED is a camera index or a serial number, not {source!r}")
        self._zed = sl.Camera()
        status = self._zed.open(init)
        if status != sl.ERROR_CODE.SUCCESS:
            raise CameraFault(name, f"the ZED {source} would not open: {status}")
        config = self._zed.get_camera_information().camera_configuration
        left = config.calibration_parameters.left_cam
        size = config.resolution
        self.intrinsics = Intrinsics(size.width, size.height, left.fx, left.fy, left.cx, left.cy)
        self.baseline = float(config.calibration_parameters.get_camera_baseline())
        self._sl = sl
        self._runtime = sl.RuntimeParameters()
        self._mats = {"left": sl.Mat(), "right": sl.Mat(), "depth": sl.Mat()}
        self.start_grabbing()

    def grab_once(self) -> StereoFrame | None:
        sl, mats = self._sl, self._mats
        status = self._zed.grab(self._runtime)
        if status != sl.ERROR_CODE.SUCCESS:
            self.stopped_why = str(status)
            time.sleep(0.5 / self.fps)  # nothing new (or unplugged): read() times out
            return None
        self._zed.retrieve_image(mats["left"], sl.VIEW.LEFT)
        self._zed.retrieve_image(mats["right"], sl.VIEW.RIGHT)
        self._zed.retrieve_measure(mats["depth"], sl.MEASURE.DEPTH)
        return self.frame(
            bgra_to_rgb(mats["left"].get_data()),
            bgra_to_rgb(mats["right"].get_data()),
            zed_depth_to_metres(mats["depth"].get_data()),
        )

    def close(self) -> None:
        """Stop the grab thread and close the camera."""
        self.stop_grabbing()
        self._zed.close()
