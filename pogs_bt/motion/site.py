"""The site file: the cell's own safety floors, which no mission can loosen on a real arm.

A cell's integrator writes ``/etc/pogs-bt/site.yaml`` (or the file ``POGS_BT_SITE``
names) once, for the arm as it is installed: its table, its workspace, its speeds.
On a real arm (``world.backend: real`` or ``robot.driver: ur_rtde``) every mission's
``robot.safety`` and ``robot.speed_scale`` are then at most as loose as the site's: a
limit the mission does not set takes the site's value where the site's is tighter, and
a limit the mission sets looser than the site's is an error at validation. What the
arm is (its model, its TCP on the flange, the gripper's stroke) decides where the checks
put the TCP and the finger tips, so a mission must match the site's or leave them out.
The simulator ignores the site file (its scenes are not the cell).

Example::

    cell: ur5e-bench-2
    model: ur5e
    tcp_xyz: [0.0, 0.0, 0.155]   # m, the fingertip centre on the flange
    gripper_stroke: 0.085        # m
    max_tcp_speed: 0.25          # m/s
    max_joint_velocity: [1.0, 1.0, 1.0, 2.0, 2.0, 2.0]
    workspace_min: [-0.8, -0.8, -0.02]
    workspace_max: [0.8, 0.8, 0.9]
    table_z: 0.0                 # the table top, m: no mission may put it lower
    table_clearance: 0.005
    speed_scale: 0.5
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from pogs_bt.errors import Loc, MissionError, Problem
from pogs_bt.motion.safety import MAX_CLEARANCE, SafetyLimits, Vec3, Vec6

if TYPE_CHECKING:
    from pogs_bt.motion.config import RobotSettings

SITE_ENV = "POGS_BT_SITE"
DEFAULT_SITE_FILE = Path("/etc/pogs-bt/site.yaml")


class SiteLimits(BaseModel):
    """A cell's floors; every key optional (an absent key sets no floor)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    cell: str = Field("", max_length=200, description="Which cell this file is for, for messages.")
    joint_min: Vec6 | None = Field(None, description="Joint limits no mission may widen, rad.")
    joint_max: Vec6 | None = Field(None, description="Joint limits no mission may widen, rad.")
    max_joint_velocity: Vec6 | None = Field(None, description="Per-joint speed ceiling, rad/s.")
    max_joint_acceleration: Vec6 | None = Field(
        None, description="Per-joint acceleration ceiling, rad/s^2."
    )
    max_joint_jerk: Vec6 | None = Field(None, description="Per-joint jerk ceiling, rad/s^3.")
    max_tcp_speed: float | None = Field(None, gt=0, description="TCP speed ceiling, m/s.")
    max_tcp_acceleration: float | None = Field(
        None, gt=0, description="Linear-move TCP acceleration ceiling, m/s^2."
    )
    max_tcp_jerk: float | None = Field(None, gt=0, description="TCP jerk ceiling, m/s^3.")
    max_tcp_angular_speed: float | None = Field(
        None, gt=0, description="Linear-move TCP turn-rate ceiling, rad/s."
    )
    workspace_min: Vec3 | None = Field(
        None, description="The workspace box's lower corner no mission may lower, m."
    )
    workspace_max: Vec3 | None = Field(
        None, description="The workspace box's upper corner no mission may raise, m."
    )
    table_z: float | None = Field(
        None, ge=-2, le=2, description="The table top, m: no mission may put it lower."
    )
    table_clearance: float | None = Field(
        None, ge=0, le=MAX_CLEARANCE, description="The least TCP and finger clearance, m."
    )
    payload_clearance: float | None = Field(
        None, ge=0, le=MAX_CLEARANCE, description="The least held-object clearance, m."
    )
    speed_scale: float | None = Field(
        None, gt=0, le=1, description="The highest global speed scale, 0..1."
    )
    # what the arm is: the checks place the TCP and the finger tips from these, so a
    # mission must match them (or leave them out)
    model: str | None = Field(None, description="The arm: ur5, ur5e or ur10e.")
    tcp_xyz: Vec3 | None = Field(None, description="T_flange_tcp position, m.")
    tcp_rpy: Vec3 | None = Field(None, description="T_flange_tcp roll, pitch, yaw, rad.")
    gripper_stroke: float | None = Field(
        None, gt=0, le=0.2, description="The gripper's full opening, m."
    )


@dataclass(frozen=True)
class Site:
    """A loaded site file: its floors and where they came from."""

    limits: SiteLimits
    path: Path


# what "looser" means per safety field: a larger ceiling, a lower floor
_CEILINGS = (
    "max_joint_velocity",
    "max_joint_acceleration",
    "max_joint_jerk",
    "max_tcp_speed",
    "max_tcp_acceleration",
    "max_tcp_jerk",
    "max_tcp_angular_speed",
    "workspace_max",
    "joint_max",
)
_FLOORS = ("workspace_min", "joint_min", "table_z", "table_clearance", "payload_clearance")


def site_file() -> Path | None:
    """The site file in force: ``$POGS_BT_SITE`` if set (it must exist), else
    ``/etc/pogs-bt/site.yaml`` if present, else None."""
    named = os.environ.get(SITE_ENV)
    if named:
        return Path(named)
    return DEFAULT_SITE_FILE if DEFAULT_SITE_FILE.is_file() else None


def _looser(name: str, mission: Any, site: Any) -> bool:
    if isinstance(site, tuple):
        pairs = zip(mission, site, strict=True)
        return any((m > s) if name in _CEILINGS else (m < s) for m, s in pairs)
    return mission > site if name in _CEILINGS else mission < site


def _tightest(name: str, a: Any, b: Any) -> Any:
    if isinstance(a, tuple):
        pick = min if name in _CEILINGS else max
        return tuple(pick(x, y) for x, y in zip(a, b, strict=True))
    return min(a, b) if name in _CEILINGS else max(a, b)


def tighten(robot: RobotSettings, site: SiteLimits) -> tuple[RobotSettings, list[tuple[str, str]]]:
    """The mission's robot settings under the site's floors: ``(settings, problems)``.

    A value the mission set looser than the site's is a problem ``(key, message)``, the
    key under ``robot``; a value it left at its default takes the tighter of the two."""
    safety = robot.safety
    problems: list[tuple[str, str]] = []
    update: dict[str, Any] = {}
    for name in (*_CEILINGS, *_FLOORS):
        floor = getattr(site, name)
        if floor is None:
            continue
        value = getattr(safety, name)
        if value is None:  # joint_min/max unset: the arm's range less a margin
            update[name] = floor
            continue
        if _looser(name, value, floor):
            if name in safety.model_fields_set:
                problems.append((f"safety.{name}", f"{value} is looser than the site's {floor}"))
                continue
            update[name] = _tightest(name, value, floor)
    scale = robot.speed_scale
    if site.speed_scale is not None and scale > site.speed_scale:
        if "speed_scale" in robot.model_fields_set:
            problems.append(("speed_scale", f"{scale} is above the site's {site.speed_scale}"))
        scale = site.speed_scale
    geometry = _geometry(robot, site, problems)
    if problems:
        return robot, problems
    try:
        merged = SafetyLimits.model_validate({**safety.model_dump(exclude_unset=True), **update})
        tightened = robot.model_validate(
            {
                **robot.model_dump(exclude_unset=True),
                **geometry,
                "safety": merged.model_dump(exclude_unset=True),
                "speed_scale": scale,
            }
        )
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"]) or "safety"
        return robot, [(where, f"under the site's floors: {err['msg']}")]
    return tightened, []


def _geometry(robot: RobotSettings, site: SiteLimits, problems: list[tuple[str, str]]) -> dict:
    """The site's arm model, TCP and gripper stroke as robot settings; a mission that
    names others is a problem (the keep-out would be checked at the wrong fingers)."""
    out: dict[str, Any] = {}
    if site.model is not None:
        if "model" in robot.model_fields_set and robot.model != site.model.lower():
            problems.append(("model", f"{robot.model} is not the site's arm, {site.model}"))
        out["model"] = site.model
    tcp = robot.tcp.model_dump()
    for key, value in (("xyz", site.tcp_xyz), ("rpy", site.tcp_rpy)):
        if value is None:
            continue
        if "tcp" in robot.model_fields_set and not np.allclose(tcp[key], value, atol=1e-6):
            problems.append((f"tcp.{key}", f"{tcp[key]} is not the site's TCP, {value}"))
        tcp[key] = value
        out["tcp"] = tcp
    if site.gripper_stroke is not None:
        stroke, gripper = robot.gripper.stroke, robot.gripper
        named = {"model", "max_width"} & gripper.model_fields_set
        if named and abs(stroke - site.gripper_stroke) > 1e-4:
            problems.append(
                (
                    "gripper",
                    f"a {stroke} m stroke is not the site's gripper, {site.gripper_stroke} m",
                )
            )
        out["gripper"] = {
            **gripper.model_dump(exclude_unset=True),
            "max_width": site.gripper_stroke,
        }
    return out


def load_site(path: Path) -> Site:
    """Read and validate a site file; its problems are a :class:`MissionError` with
    file:line:col, like a mission's."""
    from pogs_bt.mission.yamlpos import PosDict, load_yaml_file, locate_errors

    raw = load_yaml_file(path)
    if not isinstance(raw, PosDict):
        raise MissionError(
            [Problem("a site file must be a mapping of limits", Loc(str(path), 1, 1))]
        )
    try:
        return Site(SiteLimits.model_validate(dict(raw)), path)
    except ValidationError as exc:
        raise MissionError(locate_errors(exc, raw, "site")) from None
