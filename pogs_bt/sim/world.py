"""The ``sim`` world backend: a kinematic UR with a parallel gripper on the simulated clock.

The scene (table, objects, cameras, the scripted human) builds on this world; the
arm part is here so that motion missions run in simulation with nothing else.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict

from pogs_bt.clock import Clock, SimClock
from pogs_bt.motion.config import RobotSettings
from pogs_bt.motion.gripper import SimGripper
from pogs_bt.motion.robot import SimRobot
from pogs_bt.world import WorldBackend, register_backend


class SimSettings(BaseModel):
    model_config = ConfigDict(extra="forbid")


class SimWorld:
    """Services: ``robot``, ``gripper``, ``robot_settings``; ground truth for metrics."""

    def __init__(self, robot_settings: RobotSettings, clock: Clock) -> None:
        if not isinstance(clock, SimClock):
            raise ValueError("the sim world needs the simulated clock (world.clock: auto or sim)")
        self.clock = clock
        self.robot_settings = robot_settings
        kin = robot_settings.kinematics()
        self.robot = SimRobot(
            kin,
            robot_settings.planner(kin),
            clock,
            robot_settings.pose(robot_settings.initial_pose),
        )
        self.gripper = SimGripper(
            clock, robot_settings.gripper.stroke, robot_settings.gripper.speed
        )

    def close(self) -> None:
        """Nothing to release in simulation."""


def _make(settings: SimSettings, mission: Any, clock: Clock) -> SimWorld:
    robot = mission.section("robot") if mission is not None else None
    return SimWorld(robot or RobotSettings(), clock)


register_backend(WorldBackend("sim", SimSettings, _make, "The built-in simulator (CPU)."))
