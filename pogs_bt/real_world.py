"""The ``real`` world backend: a UR arm over ur-rtde and its gripper, on the wall clock."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict

from pogs_bt.clock import Clock
from pogs_bt.errors import PogsError
from pogs_bt.motion.config import RobotSettings
from pogs_bt.motion.gripper import RobotiqGripper
from pogs_bt.motion.ur_rtde_driver import URRobot
from pogs_bt.world import WorldBackend, register_backend


class RealSettings(BaseModel):
    model_config = ConfigDict(extra="forbid")


class RealWorld:
    def __init__(self, robot_settings: RobotSettings, clock: Clock) -> None:
        if robot_settings.driver != "ur_rtde":
            raise PogsError("world.backend real needs robot.driver: ur_rtde")
        if clock.simulated:
            raise PogsError("world.backend real runs on the wall clock (world.clock: auto or wall)")
        self.clock = clock
        self.robot_settings = robot_settings
        kin = robot_settings.kinematics()
        self.robot = URRobot(
            robot_settings.host,
            kin,
            robot_settings.planner(kin),
            robot_settings.frequency_hz,
            robot_settings.watchdog_hz,
            robot_settings.servo_lookahead_s,
            robot_settings.servo_gain,
        )
        g = robot_settings.gripper
        self.gripper = RobotiqGripper(
            g.host or robot_settings.host, g.port, g.stroke, g.timeout_s, g.speed, g.force
        )
        self.gripper.activate()

    def close(self) -> None:
        self.robot.close()
        self.gripper.close_connection()


def _make(settings: RealSettings, mission: Any, clock: Clock) -> RealWorld:
    return RealWorld(mission.section("robot") or RobotSettings(driver="ur_rtde"), clock)


register_backend(
    WorldBackend("real", RealSettings, _make, "A real UR arm (ur-rtde).", simulated=False)
)
