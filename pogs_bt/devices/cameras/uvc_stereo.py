"""``uvc_stereo``: a side-by-side stereo camera through OpenCV ``VideoCapture``.

The ZED 2 and ZED Mini are UVC devices: without the ZED SDK they give one image with
the left eye in its left half and the right eye in its right half. A video file of such
images goes through the same code (it is how the driver is tested, and how a recorded
session is looked at again). A grab thread keeps the newest frame only, stamped with the
run's clock when it arrived; :meth:`UvcStereoCamera.read` rectifies it with the pair's
calibration (:mod:`pogs_bt.devices.cameras.calibration`), computes its depth (SGBM or a
learned network, :mod:`pogs_bt.perception.stereo`) and hands it out as a
:class:`~pogs_bt.perception.cameras.StereoFrame` (RGB, row-aligned), or raises a
:class:`~pogs_bt.perception.cameras.CameraFault` when no frame came within the timeout:
a camera that stopped, was unplugged or reached the end of its file.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from pogs_bt.clock import Clock
from pogs_bt.devices.cameras.calibration import CalibrationError, StereoCalibration
from pogs_bt.perception.cameras import Camera, CameraFault, StereoFrame
from pogs_bt.perception.stereo import StereoDepth


def split_side_by_side(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The left and right eye of a side-by-side image (BGR as OpenCV reads it) as RGB."""
    if image.ndim != 3 or image.shape[2] != 3 or image.shape[1] % 2:
        raise ValueError(f"a side-by-side stereo image is H x 2W x 3, not {image.shape}")
    rgb = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    w = rgb.shape[1] // 2
    return np.ascontiguousarray(rgb[:, :w]), np.ascontiguousarray(rgb[:, w:])


class UvcStereoCamera(Camera):
    """A side-by-side stereo camera (``source``: a device index or a video file path).

    A device that gives no image ``DEVICE_RETRIES`` reads in a row is given up; one read
    that fails (a USB hiccup) is retried.

    ``calibration`` is the pair's, scaled to the images it gives; ``T_world_camera`` the
    physical left camera's pose now (a function: a wrist camera moves with the arm). A
    video file is played at its own frame rate (``realtime``) or as fast as it decodes.
    """

    DEVICE_RETRIES = 20

    def __init__(
        self,
        name: str,
        source: int | str | Path,
        calibration: StereoCalibration,
        clock: Clock,
        T_world_camera: Callable[[], np.ndarray],
        fps: float = 30.0,
        timeout_s: float = 1.0,
        realtime: bool = True,
        stereo: StereoDepth | None = None,
    ) -> None:
        self.name, self.source, self.clock = name, source, clock
        self.fps, self.timeout_s, self.realtime = float(fps), float(timeout_s), realtime
        self._pose = T_world_camera
        self._stereo = stereo  # depth of each frame handed out (None: the frames have none)
        self._calibration = calibration
        self._rect = calibration.rectification()
        self.intrinsics = self._rect.intrinsics
        self.baseline = self._rect.baseline
        self.T_physical_frame = self._rect.T_left_rectified()
        # the newest image: (t, image, T_world_camera then, sequence number)
        self._newest: tuple[float, np.ndarray, np.ndarray, int] | None = None
        self._sequence = 0
        self._frame: StereoFrame | None = None  # the last converted frame (read() reuses it)
        self._converted = -1  # its sequence number
        self._cond = threading.Condition()
        self._convert = threading.Lock()
        self._stop = threading.Event()
        self.stopped_why = ""  # why the grab thread ended ('' while it runs)
        self.grabbed = 0  # frames taken from the device
        self.dropped = 0  # frames replaced before anyone read them
        self._capture = self._open()
        self._thread = threading.Thread(target=self._grab, name=f"camera {name}", daemon=True)
        self._thread.start()

    def _open(self) -> cv2.VideoCapture:
        source = self.source
        is_file = not isinstance(source, int)
        if is_file and not Path(source).is_file():
            raise CameraFault(self.name, f"no video file {source}")
        capture = cv2.VideoCapture(str(source) if is_file else int(source))
        if not capture.isOpened():
            raise CameraFault(self.name, f"cannot open {'file' if is_file else 'device'} {source}")
        w, h = self._calibration.size
        if not is_file:  # ask the device for the calibrated size, both eyes side by side
            capture.set(cv2.CAP_PROP_FRAME_WIDTH, 2 * w)
            capture.set(cv2.CAP_PROP_FRAME_HEIGHT, h)
            capture.set(cv2.CAP_PROP_FPS, self.fps)
        else:
            file_fps = capture.get(cv2.CAP_PROP_FPS)
            if file_fps and np.isfinite(file_fps) and file_fps > 0:
                self.fps = float(file_fps)
        got = (
            int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)),
            int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT)),
        )
        if got != (2 * w, h):
            capture.release()
            raise CalibrationError(
                f"camera '{self.name}': {source} gives {got[0]}x{got[1]} images; the "
                f"calibration is for two {w}x{h} eyes side by side ({2 * w}x{h})"
            )
        return capture

    def _grab(self) -> None:
        period = 1.0 / self.fps
        next_at = time.monotonic()
        misses = 0  # a device's reads in a row that gave nothing
        while not self._stop.is_set():
            ok, image = self._capture.read()
            if not ok or image is None:
                if isinstance(self.source, int) and misses < self.DEVICE_RETRIES:
                    misses += 1  # a USB or V4L2 hiccup: try again before giving up
                    self.stopped_why = f"the device gave no image ({misses} in a row)"
                    self._stop.wait(0.05)
                    continue
                self.stopped_why = (
                    "end of the video file"
                    if not isinstance(self.source, int)
                    else "the device gave no image"
                )
                break
            misses = 0
            t = self.clock.now()
            try:
                pose = self.T_world_camera()  # where the camera was when the image came
            except Exception as exc:  # the arm's state not readable now: skip this image
                self.stopped_why = f"no pose for the image: {type(exc).__name__}: {exc}"
                continue
            with self._cond:
                if self._newest is not None and self._converted != self._sequence:
                    self.dropped += 1
                self._sequence += 1
                self._newest = (t, image, pose, self._sequence)
                self.grabbed += 1
                self.stopped_why = ""
                self._cond.notify_all()
            if self.realtime and not isinstance(self.source, int):
                next_at += period
                delay = next_at - time.monotonic()
                if delay > 0:
                    self._stop.wait(delay)
        self._capture.release()

    def T_world_camera(self) -> np.ndarray:
        """The rectified left camera's pose now (the frames' camera)."""
        return self._pose() @ self.T_physical_frame

    def newest_t(self) -> float | None:
        with self._cond:
            return None if self._newest is None else self._newest[0]

    def read(self, timeout_s: float | None = None) -> StereoFrame:
        timeout = self.timeout_s if timeout_s is None else float(timeout_s)
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                newest = self._newest
                if newest is not None and self.clock.now() - newest[0] <= timeout:
                    break
                left = deadline - time.monotonic()
                if left <= 0 or (self.stopped_why and not self._thread.is_alive()):
                    raise CameraFault(self.name, self._silence(newest, timeout))
                self._cond.wait(min(left, 0.05))
        # one consumer converts a frame while the others wait for it (one SGBM matcher)
        with self._convert:
            with self._cond:
                t, image, pose, sequence = self._newest if self._newest is not None else newest
                if self._frame is not None and self._converted == sequence:
                    return self._frame  # latest-only: the same frame until a newer one
            left_img, right_img = split_side_by_side(image)
            left_img, right_img = self._rect.apply(left_img, right_img)
            depth = None
            if self._stereo is not None:
                depth = self._stereo.depth(left_img, right_img, self.intrinsics.fx, self.baseline)
            frame = StereoFrame(
                t=t,
                left=left_img,
                right=right_img,
                intrinsics=self.intrinsics,
                baseline=self.baseline,
                T_world_camera=pose,
                depth=depth,
                camera=self.name,
            )
            with self._cond:
                self._frame, self._converted = frame, sequence
            return frame

    def _silence(self, newest: tuple | None, timeout: float) -> str:
        why = f" ({self.stopped_why})" if self.stopped_why else ""
        if newest is None:
            return f"no frame from {self.source} within {timeout:.2f} s{why}"
        age = self.clock.now() - newest[0]
        return f"the newest frame is {age:.2f} s old (more than {timeout:.2f} s){why}"

    def close(self) -> None:
        """Stop the grab thread and release the device."""
        self._stop.set()
        self._thread.join(timeout=2.0)
