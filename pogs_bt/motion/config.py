"""The mission's ``robot`` section: arm model, TCP, camera mount, named poses, limits, drivers."""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from pogs_bt.mission.sections import register_section
from pogs_bt.motion.kinematics import UR_MODELS, URKinematics
from pogs_bt.motion.safety import SafetyLimits
from pogs_bt.motion.trajectory import MotionPlanner

Vec6 = tuple[float, float, float, float, float, float]


def pose_matrix(xyz: tuple[float, float, float], rpy: tuple[float, float, float]) -> np.ndarray:
    """4x4 from position (m) and roll-pitch-yaw (rad, fixed axes X then Y then Z)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    T = np.eye(4)
    T[:3, :3] = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    T[:3, 3] = xyz
    return T


class Mount(BaseModel):
    """A rigid offset: position (m) and roll-pitch-yaw (rad)."""

    model_config = ConfigDict(extra="forbid")
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def matrix(self) -> np.ndarray:
        return pose_matrix(self.xyz, self.rpy)


class GripperSettings(BaseModel):
    model_config = ConfigDict(extra="forbid")
    type: Literal["sim", "robotiq"] = Field("sim", description="sim, or robotiq (URCap socket).")
    model: Literal["2f85", "2f140"] = Field("2f85", description="Robotiq 2F-85 or 2F-140.")
    host: str = Field("", description="Robotiq URCap host (default: the robot's host).")
    port: int = Field(63352, description="Robotiq URCap socket port.")
    max_width: float | None = Field(None, gt=0, description="Stroke, m (default by model).")
    speed: float = Field(0.1, gt=0, description="Finger closing speed, m/s.")
    force: float = Field(0.5, ge=0, le=1, description="Grip force, 0..1 of maximum.")
    timeout_s: float = Field(2.0, gt=0, description="Socket timeout, s.")

    @property
    def stroke(self) -> float:
        return self.max_width or {"2f85": 0.085, "2f140": 0.140}[self.model]


class RobotSettings(BaseModel):
    """The arm: which UR, where its TCP and camera are, its poses, limits and driver."""

    model_config = ConfigDict(extra="forbid")

    model: str = Field("ur5e", description="ur5, ur5e or ur10e.")
    driver: Literal["sim", "ur_rtde"] = Field("sim", description="sim, or ur_rtde (real arm).")
    host: str = Field("192.168.1.102", description="UR controller address (ur_rtde).")
    frequency_hz: float | None = Field(
        None, gt=0, description="Streaming rate (default 500 Hz e-series, 125 Hz CB3)."
    )
    tcp: Mount = Field(
        default_factory=lambda: Mount(xyz=(0.0, 0.0, 0.155)),
        description="T_flange_tcp: fingertip centre of the gripper.",
    )
    camera_mount: Mount = Field(
        default_factory=lambda: Mount(xyz=(0.0, -0.08, 0.03), rpy=(0.0, 0.0, 0.0)),
        description="T_flange_camera: wrist camera optical frame (hand-eye).",
    )
    speed_scale: float = Field(0.8, gt=0, le=1, description="Global speed scale, 0..1.")
    named_poses: dict[str, Vec6] = Field(
        default_factory=lambda: {
            "home": (0.0, -1.9, 1.9, -1.571, -1.571, 0.0),
            "observe": (0.0, -1.4, 1.2, -1.371, -1.571, 0.0),
        },
        description="Joint configurations by name, rad.",
    )
    initial_pose: str | Vec6 = Field("home", description="Where the sim arm starts.")
    safety: SafetyLimits = Field(default_factory=SafetyLimits)
    gripper: GripperSettings = Field(default_factory=GripperSettings)
    watchdog_hz: float = Field(10.0, gt=0, description="ur_rtde watchdog: min kick rate, Hz.")
    servo_lookahead_s: float = Field(0.1, ge=0.03, le=0.2, description="servoJ lookahead, s.")
    servo_gain: float = Field(300.0, ge=100, le=2000, description="servoJ gain.")

    @field_validator("model")
    @classmethod
    def _known_model(cls, value: str) -> str:
        key = value.lower().replace("-", "").replace("_", "")
        if key not in UR_MODELS:
            raise ValueError(f"unknown robot model '{value}'; known: {', '.join(UR_MODELS)}")
        return key

    def kinematics(self) -> URKinematics:
        kin = URKinematics.named(
            self.model, T_flange_tcp=self.tcp.matrix(), T_flange_camera=self.camera_mount.matrix()
        )
        kin.joint_min, kin.joint_max = self.safety.joint_bounds(kin.joint_min, kin.joint_max)
        return kin

    def planner(self, kin: URKinematics | None = None) -> MotionPlanner:
        kin = kin or self.kinematics()
        dt = 1.0 / self.frequency_hz if self.frequency_hz else None
        return MotionPlanner(
            kin,
            self.safety,
            self.speed_scale,
            sample_dt=dt,
            finger_half_width=self.gripper.stroke / 2,
        )

    def pose(self, name_or_q: str | Vec6) -> np.ndarray:
        if isinstance(name_or_q, str):
            if name_or_q not in self.named_poses:
                raise KeyError(name_or_q)
            return np.asarray(self.named_poses[name_or_q], float)
        return np.asarray(name_or_q, float)


register_section(
    "robot", RobotSettings, "The arm: model, TCP, camera mount, poses, limits, drivers."
)
