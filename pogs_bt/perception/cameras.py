"""The camera interface shared by simulated and real stereo cameras.

A camera has pinhole intrinsics, a stereo baseline, a pose ``T_world_camera``
(OpenCV optical frame: x right, y down, z forward; the left camera of the pair)
and ``read()``, which returns the newest timestamped stereo frame. A ZED (pyzed:
``grab`` + ``retrieve_image(LEFT/RIGHT)``, calibration parameters) and a pair of
OpenCV cameras (two ``VideoCapture``s and a stereo calibration) both fit it.

Frames are *latest-only*: ``read()`` hands out the newest frame the camera has, and
two reads within one frame period give the same frame (the same object, the same
``t``). A consumer that needs a new frame compares ``frame.t`` with the last one it
used; one that needs a recent frame checks its age (:mod:`pogs_bt.perception.frame_checks`).
A camera that stops delivering is a :class:`CameraFault`, never a silently old frame.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from pogs_bt.errors import DriverError


class CameraFault(DriverError):
    """A camera gives no usable frame: none within its timeout (stopped, unplugged,
    frozen), or one a consumer refuses (too old, black, saturated).

    ``camera`` names it, ``why`` says what is wrong, ``kind`` is a short tag for counts
    and events (``no_frame`` here; subclasses in :mod:`pogs_bt.perception.frame_checks`
    add ``stale``, ``black`` and ``saturated``). A :class:`~pogs_bt.errors.DriverError`:
    it names the device and what to check, and reaches a user without a traceback.
    """

    def __init__(self, camera: str, why: str, kind: str = "no_frame") -> None:
        self.camera, self.why, self.kind = camera, why, kind
        super().__init__(f"camera '{camera}': {why}")


@dataclass(frozen=True)
class Intrinsics:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float) -> Intrinsics:
        fx = width / 2 / np.tan(np.radians(hfov_deg) / 2)
        return cls(width, height, fx, fx, (width - 1) / 2, (height - 1) / 2)


@dataclass
class StereoFrame:
    """One stereo capture at ``t`` (s on the run's clock). Images are uint8 HxWx3 RGB,
    depth float32 metres (0 = no depth)."""

    t: float
    left: np.ndarray
    right: np.ndarray
    intrinsics: Intrinsics
    baseline: float
    T_world_camera: np.ndarray
    depth: np.ndarray | None = None  # from the camera itself (a sensor model), if it has one
    camera: str = ""
    extras: dict = field(default_factory=dict)  # simulator ground truth lives here, metrics only


def look_at(
    eye: np.ndarray, target: np.ndarray, roll: float = 0.0, up: np.ndarray | None = None
) -> np.ndarray:
    """T_world_camera for an OpenCV camera at ``eye`` looking at ``target``.

    x is horizontal (right of the view direction, world up = +z by default) before
    ``roll`` (rad) turns the camera about its optical axis.
    """
    eye = np.asarray(eye, float)
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, float)
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-6:
        x = np.array([0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = np.cos(roll), np.sin(roll)
    x, y = c * x + s * y, -s * x + c * y
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


class Camera(ABC):
    """A stereo camera on the run's clock (seconds); see the module docstring for
    the latest-only frame semantics."""

    name: str
    intrinsics: Intrinsics
    baseline: float
    fps: float
    timeout_s: float = 1.0  # read()'s default: the oldest newest-frame it hands out, s
    # the frames' camera in the physical camera's frame: a rectifying driver turns it
    T_physical_frame: np.ndarray = np.eye(4)

    @abstractmethod
    def T_world_camera(self) -> np.ndarray:
        """The left camera's pose now (a wrist camera moves with the arm)."""

    @abstractmethod
    def read(self, timeout_s: float | None = None) -> StereoFrame:
        """The newest frame, provided it is at most ``timeout_s`` old (default
        :attr:`timeout_s`); else :class:`CameraFault`, also before the first frame.

        Latest-only: a second read within one frame period returns the same frame
        with the same ``t``; older frames are dropped, never queued. A real driver's
        grab thread keeps the newest frame and ``read`` may wait for one, never past
        ``timeout_s`` after the newest; a simulated camera never waits (simulated time
        stands still while it is read)."""

    @abstractmethod
    def newest_t(self) -> float | None:
        """The capture time (s, run clock) of the newest frame, None before the first;
        at once and without producing an image, for health checks on every tick."""
