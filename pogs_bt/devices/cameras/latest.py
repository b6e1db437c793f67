"""What the SDK-backed drivers (``zed``, ``realsense``) share: a grab thread that
publishes each new frame, and latest-only reads with a timeout."""

from __future__ import annotations

import threading
import time
from abc import abstractmethod
from collections.abc import Callable

import numpy as np

from pogs_bt.clock import Clock
from pogs_bt.perception.cameras import Camera, CameraFault, StereoFrame


class LatestFrameCamera(Camera):
    """A camera whose grab thread (:meth:`grab_once`, run in a loop) publishes finished
    frames; :meth:`read` hands out the newest at most ``timeout_s`` old, or a fault."""

    def __init__(
        self,
        name: str,
        clock: Clock,
        T_world_camera: Callable[[], np.ndarray],
        fps: float,
        timeout_s: float,
    ) -> None:
        self.name, self.clock, self._pose = name, clock, T_world_camera
        self.fps, self.timeout_s = float(fps), float(timeout_s)
        self._newest: StereoFrame | None = None
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self.stopped_why = ""  # the device's last complaint ('' once frames come again)
        self.grabbed = 0  # frames taken from the device
        self.dropped = 0  # frames replaced before anyone read them
        self._read_t: float | None = None  # the stamp of the last frame handed out
        self._thread: threading.Thread | None = None

    def start_grabbing(self) -> None:
        """Start the grab thread (once the device is open)."""
        self._thread = threading.Thread(target=self._loop, name=f"camera {self.name}", daemon=True)
        self._thread.start()

    @abstractmethod
    def grab_once(self) -> StereoFrame | None:
        """Wait for the device's next frame and convert it (:meth:`frame`); None when
        none came (say why in ``stopped_why``)."""

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                frame = self.grab_once()
            except Exception as exc:  # a bad frame or a pose read failing: say so, go on
                self.stopped_why = f"{type(exc).__name__}: {exc}"
                self._stop.wait(0.1)
                continue
            if frame is None:
                continue
            with self._cond:
                if self._newest is not None and self._newest.t != self._read_t:
                    self.dropped += 1
                self._newest, self.stopped_why = frame, ""
                self.grabbed += 1
                self._cond.notify_all()

    def frame(self, left: np.ndarray, right: np.ndarray, depth: np.ndarray | None) -> StereoFrame:
        """A frame stamped now with this camera's pinhole, baseline and pose."""
        return StereoFrame(
            t=self.clock.now(),
            left=left,
            right=right,
            intrinsics=self.intrinsics,
            baseline=self.baseline,
            T_world_camera=self._pose(),
            depth=depth,
            camera=self.name,
        )

    def T_world_camera(self) -> np.ndarray:
        return self._pose()

    def newest_t(self) -> float | None:
        with self._cond:
            return None if self._newest is None else self._newest.t

    def read(self, timeout_s: float | None = None) -> StereoFrame:
        timeout = self.timeout_s if timeout_s is None else float(timeout_s)
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                frame = self._newest
                if frame is not None and self.clock.now() - frame.t <= timeout:
                    self._read_t = frame.t
                    return frame
                left = deadline - time.monotonic()
                if left <= 0:
                    why = f" ({self.stopped_why})" if self.stopped_why else ""
                    raise CameraFault(self.name, f"no frame within {timeout:.2f} s{why}")
                self._cond.wait(min(left, 0.05))

    def stop_grabbing(self) -> None:
        """Stop the grab thread."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
