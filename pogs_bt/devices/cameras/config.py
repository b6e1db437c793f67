"""The ``cameras:`` of a real world: which driver, where its images come from, its
calibration file and where it sits, validated with the mission (file:line:col).

.. code-block:: yaml

    world:
      backend: real
      cameras:
        static: {driver: uvc_stereo, source: 0, calibration: calib/SN1234.conf,
                 resolution: HD, T_world_camera: [[...], [...], [...], [0, 0, 0, 1]]}
        wrist:  {driver: uvc_stereo, source: 1, calibration: calib/SN5678.conf,
                 resolution: VGA, carried: true}

A static camera gives ``T_world_camera`` (the robot base is the world frame), the
physical left camera's pose (OpenCV optical frame); a camera the arm carries says
``carried: true`` and is posed by the arm's kinematics and the robot section's hand-eye
``camera_mount`` (one source for the mount, which the scan and the looks use too).
Relative file paths are read from the mission's folder.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from pogs_bt.clock import Clock
from pogs_bt.errors import PogsError
from pogs_bt.paths import PathPolicy

Pose = list[list[float]]


def rigid_problem(T: Any) -> str:
    """Why ``T`` is not a rigid transform (a 4x4 with a rotation and 0 0 0 1 below), or ''."""
    M = np.asarray(T, float)
    if M.shape != (4, 4):
        return f"a pose is 4 x 4, not {' x '.join(str(n) for n in M.shape)}"
    if not np.isfinite(M).all():
        return "a pose's numbers must be finite"
    if not np.allclose(M[3], [0, 0, 0, 1], atol=1e-9):
        return "a pose's last row is 0 0 0 1"
    R = M[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
        return "a pose's upper 3 x 3 must be a rotation (orthonormal, determinant 1)"
    if np.linalg.norm(M[:3, 3]) > 5.0:
        return "a camera more than 5 m from the robot's base or its TCP is not on this cell"
    return ""


class CameraConfig(BaseModel):
    """One stereo camera of a real world."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    driver: Literal["uvc_stereo", "zed", "realsense"] = Field(
        "uvc_stereo",
        description="uvc_stereo: a side-by-side stereo camera through OpenCV (a ZED "
        "without its SDK), or a video file of one; zed: a ZED through the ZED SDK (pyzed), "
        "rectified with its own depth; realsense: an Intel RealSense D4xx's infrared pair "
        "and depth (pyrealsense2).",
    )
    source: int | str = Field(
        description="uvc_stereo: a device index (0, 1 ...) or a side-by-side stereo video "
        "file; zed, realsense: a device index or its serial number."
    )
    calibration: str | None = Field(
        None,
        description="uvc_stereo: the pair's calibration, a ZED factory file "
        "(SN<serial>.conf) or an OpenCV stereo calibration YAML (a RealSense reports "
        "its own).",
    )
    emitter: bool = Field(
        True, description="realsense: the projector on (better depth, dots in the images)."
    )
    resolution: Literal["2K", "FHD", "HD", "VGA"] = Field(
        "HD", description="Per-eye resolution, the ZED's names (a .conf holds each)."
    )
    fps: float = Field(30.0, gt=0, le=120, description="Frames per second asked of the device.")
    timeout_s: float = Field(
        1.0, gt=0, le=10, description="No new frame for this long is a camera fault, s."
    )
    depth: Literal["sgbm", "learned"] = Field(
        "sgbm",
        description="Depth from the pair: sgbm (OpenCV semi-global matching) or learned "
        "(a local stereo network, depth_checkpoint).",
    )
    depth_checkpoint: str | None = Field(
        None,
        description="learned: a torch.export .pt2 (or TorchScript .pt) file taking "
        "(left, right) to disparity.",
    )
    min_depth: float = Field(
        0.25, gt=0.05, le=2, description="Nearest depth SGBM searches for, m (its disparities)."
    )
    T_world_camera: Pose | None = Field(
        None, description="A static camera's pose in the world (the robot base frame)."
    )
    carried: bool = Field(
        False,
        description="The arm carries it: posed by the kinematics and robot.camera_mount "
        "(the hand-eye), not by T_world_camera.",
    )

    @field_validator("source")
    @classmethod
    def _source(cls, value: int | str) -> int | str:
        if isinstance(value, int) and not 0 <= value < 64:
            raise ValueError("a device index is 0 to 63")
        if isinstance(value, str) and not value:
            raise ValueError("give a device index or a video file")
        return value

    @model_validator(mode="after")
    def _one_pose(self) -> CameraConfig:
        if (self.T_world_camera is None) != self.carried:
            raise ValueError("give either T_world_camera (a static camera) or carried: true")
        problem = rigid_problem(self.T_world_camera) if self.T_world_camera is not None else ""
        if problem:
            raise ValueError(problem)
        if self.driver == "uvc_stereo" and self.calibration is None:
            raise ValueError("uvc_stereo needs a calibration file")
        if self.driver == "realsense" and self.resolution not in ("HD", "VGA"):
            raise ValueError("a RealSense streams HD (1280x720) or VGA (640x480)")
        if (self.depth == "learned") != (self.depth_checkpoint is not None):
            raise ValueError("depth: learned takes a depth_checkpoint (and only it does)")
        return self


def _resolve(text: str, paths: PathPolicy, what: str) -> Path:
    path = Path(text)
    if not path.is_absolute() and paths.mission_file is not None:
        path = Path(paths.mission_file).resolve().parent / path
    return paths.readable(path, what)


def open_camera(
    name: str,
    config: CameraConfig,
    clock: Clock,
    paths: PathPolicy,
    T_world_mount: Callable[[], np.ndarray] | None = None,
    realtime: bool = True,
) -> Any:
    """The camera ``name`` as configured; a carried one is where ``T_world_mount()`` (the
    kinematics times the robot's ``camera_mount``) says."""
    from pogs_bt.devices.cameras.calibration import load_calibration
    from pogs_bt.devices.cameras.uvc_stereo import UvcStereoCamera

    pose = _pose_of(name, config, T_world_mount)
    if config.driver == "zed":  # rectified by the SDK, with its own depth
        from pogs_bt.devices.cameras.zed import ZedCamera

        return ZedCamera(
            name, config.source, clock, pose, config.resolution, config.fps, config.timeout_s
        )
    if config.driver == "realsense":  # rectified by the device, with its own depth
        from pogs_bt.devices.cameras.realsense import RealSenseCamera

        return RealSenseCamera(
            name, config.source, clock, pose, config.resolution, config.fps,
            config.timeout_s, config.emitter,
        )  # fmt: skip
    assert config.calibration is not None
    calibration = load_calibration(
        _resolve(config.calibration, paths, f"camera {name}: calibration"), config.resolution
    )
    source: int | Path = (
        config.source
        if isinstance(config.source, int)
        else _resolve(config.source, paths, f"camera {name}: video")
    )
    stereo = stereo_of(name, config, calibration, paths)
    return UvcStereoCamera(
        name, source, calibration, clock, pose, config.fps, config.timeout_s, realtime, stereo
    )


def _pose_of(
    name: str, config: CameraConfig, T_world_mount: Callable[[], np.ndarray] | None
) -> Callable[[], np.ndarray]:
    """The physical camera's pose now: fixed, or where the arm's mount is."""
    if config.carried:
        if T_world_mount is None:
            raise ValueError(f"camera {name} is carried: it needs the arm's camera mount pose")
        return T_world_mount
    fixed = np.asarray(config.T_world_camera, float)
    return lambda: fixed


def stereo_of(name: str, config: CameraConfig, calibration: Any, paths: PathPolicy) -> Any:
    """The depth method of camera ``name``: SGBM with the disparities its rectified pair
    needs down to ``min_depth``, or the learned network from its local checkpoint."""
    from pogs_bt.perception.stereo import LearnedStereo, SGBMStereo, disparities_for

    if config.depth == "learned":
        assert config.depth_checkpoint is not None
        try:
            return LearnedStereo(_resolve(config.depth_checkpoint, paths, f"camera {name}: depth"))
        except FileNotFoundError as exc:
            raise PogsError(f"camera {name}: {exc}") from None
    rect = calibration.rectification()
    return SGBMStereo(
        num_disparities=disparities_for(rect.intrinsics.fx, rect.baseline, config.min_depth)
    )
