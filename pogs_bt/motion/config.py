"""The mission's ``robot`` section: arm model, TCP, camera mount, named poses, limits, drivers."""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator
from pydantic_core import InitErrorDetails, PydanticCustomError

from pogs_bt.mission.sections import register_check, register_section
from pogs_bt.motion.gate import SafetyGate
from pogs_bt.motion.gripper import ROBOTIQ_STROKES
from pogs_bt.motion.kinematics import UR_MODELS, URKinematics
from pogs_bt.motion.safety import HardwareEnvelope, SafetyLimits, SafetyViolation
from pogs_bt.motion.trajectory import MotionPlanner
from pogs_bt.paths import PathPolicy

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

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    xyz: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="Position, m (each within ±2 m)."
    )
    rpy: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="Roll, pitch, yaw, rad (fixed axes X, Y, Z)."
    )

    @field_validator("xyz")
    @classmethod
    def _near(cls, value: tuple[float, float, float]) -> tuple[float, float, float]:
        if any(abs(v) > 2.0 for v in value):
            raise ValueError(f"an offset of {value} m is not a tool or camera mount")
        return value

    def matrix(self) -> np.ndarray:
        return pose_matrix(self.xyz, self.rpy)


class GripperSettings(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    type: Literal["sim", "robotiq"] = Field("sim", description="sim, or robotiq (URCap socket).")
    model: Literal["2f85", "2f140"] = Field("2f85", description="Robotiq 2F-85 or 2F-140.")
    host: str = Field("", max_length=253, description="Robotiq URCap host (default: the robot's).")
    port: int = Field(63352, ge=1, le=65535, description="Robotiq URCap socket port.")
    max_width: float | None = Field(None, gt=0, le=0.2, description="Stroke, m (default by model).")
    speed: float = Field(0.1, gt=0, le=0.25, description="Finger closing speed, m/s.")
    force: float = Field(0.5, ge=0, le=1, description="Grip force, 0..1 of maximum.")
    timeout_s: float = Field(
        2.0, gt=0, le=30, description="Robotiq: the deadline of one whole command exchange, s."
    )
    motion_timeout_s: float = Field(
        5.0, gt=0, le=60, description="Robotiq: how long a move may take to stop, s."
    )
    closed_pos: int = Field(
        255,
        ge=200,
        le=255,
        description="Robotiq: the position register with the fingers fully closed (0-255).",
    )

    @property
    def stroke(self) -> float:
        return self.max_width or ROBOTIQ_STROKES[self.model]


class RobotSettings(BaseModel):
    """The arm: which UR, where its TCP and camera are, its poses, limits and driver."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    model: str = Field("ur5e", description="ur5, ur5e or ur10e.")
    driver: Literal["sim", "ur_rtde"] = Field("sim", description="sim, or ur_rtde (real arm).")
    host: str = Field(
        "192.168.1.102", max_length=253, description="UR controller address (ur_rtde)."
    )
    frequency_hz: float | None = Field(
        None,
        ge=10,
        le=1000,
        description="Streaming rate, Hz (default 500 Hz e-series, 125 Hz CB3).",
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
    watchdog_hz: float = Field(
        10.0, ge=1, le=500, description="ur_rtde watchdog: the least kick rate, Hz."
    )
    servo_lookahead_s: float = Field(0.1, ge=0.03, le=0.2, description="servoJ lookahead, s.")
    servo_gain: float = Field(300.0, ge=100, le=2000, description="servoJ gain.")

    @field_validator("model")
    @classmethod
    def _known_model(cls, value: str) -> str:
        key = value.lower().replace("-", "").replace("_", "")
        if key not in UR_MODELS:
            raise ValueError(f"unknown robot model '{value}'; known: {', '.join(UR_MODELS)}")
        return key

    @model_validator(mode="after")
    def _safe_as_configured(self) -> RobotSettings:
        """The limits inside the arm's own, the named poses inside the joint range, and
        the pose the arm starts from inside the workspace box and above the table."""
        errors: list[InitErrorDetails] = []

        def problem(loc: tuple, message: str, value: object) -> None:
            errors.append(
                InitErrorDetails(type=PydanticCustomError("unsafe", message), loc=loc, input=value)
            )

        envelope = HardwareEnvelope.of(UR_MODELS[self.model])
        for name, why in envelope.problems(self.safety):
            problem(("safety", name), why, getattr(self.safety, name))
        if errors:
            raise ValidationError.from_exception_data("RobotSettings", errors)
        kin = self.kinematics()
        for name, q in self.named_poses.items():
            if not kin.within_limits(np.asarray(q)):
                problem(("named_poses", name), "outside the joint limits", q)
        if isinstance(self.initial_pose, str) and self.initial_pose not in self.named_poses:
            problem(("initial_pose",), "names no pose under named_poses", self.initial_pose)
        if errors:
            raise ValidationError.from_exception_data("RobotSettings", errors)
        gate = SafetyGate(kin, self.safety, self.gripper.stroke / 2)
        starts = {"initial_pose": self.pose(self.initial_pose)}
        if "home" in self.named_poses and self.initial_pose != "home":
            starts["home"] = self.pose("home")
        for what, q in starts.items():
            try:
                gate.check_pose(q)
            except SafetyViolation as exc:
                loc = ("initial_pose",) if what == "initial_pose" else ("named_poses", "home")
                problem(
                    loc,
                    f"the arm could not stand there within the safety limits ({exc.limit}: "
                    f"{exc.value:.3f}, limit {exc.bound:.3f})",
                    tuple(q),
                )
        if errors:
            raise ValidationError.from_exception_data("RobotSettings", errors)
        return self

    def kinematics(self) -> URKinematics:
        kin = URKinematics.named(
            self.model, T_flange_tcp=self.tcp.matrix(), T_flange_camera=self.camera_mount.matrix()
        )
        kin.joint_min, kin.joint_max = self.safety.joint_bounds(kin.joint_min, kin.joint_max)
        return kin

    def planner(self, kin: URKinematics | None = None) -> MotionPlanner:
        """A planner whose gate holds these limits (robots take the planner's gate)."""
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


def real_cell_check(settings: dict[str, BaseModel], paths: PathPolicy) -> list[tuple[str, str]]:
    """A real arm is driven by ur_rtde, and within the site's floors (the site file,
    :mod:`pogs_bt.motion.site`); the robot section is replaced by the tightened one."""
    from pogs_bt.motion.site import load_site, site_file, tighten

    world, robot = settings["world"], settings["robot"]
    assert isinstance(robot, RobotSettings)
    backend = getattr(world, "backend", "sim")
    if backend == "real" and robot.driver != "ur_rtde":
        return [("robot.driver", "world.backend real drives a real arm: set robot.driver: ur_rtde")]
    if robot.driver == "ur_rtde" and backend != "real":
        return [
            (
                "robot.driver",
                f"ur_rtde drives a real arm: it needs world.backend real, not {backend}",
            )
        ]
    if robot.driver != "ur_rtde":
        return []
    path = site_file()
    if path is None:
        return []
    site = load_site(path)
    tightened, problems = tighten(robot, site.limits)
    if problems:
        cell = f" ({site.limits.cell})" if site.limits.cell else ""
        return [(f"robot.{key}", f"{why}: site file {site.path}{cell}") for key, why in problems]
    settings["robot"] = tightened
    return []


register_check(real_cell_check)
