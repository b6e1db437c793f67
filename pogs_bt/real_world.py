"""The ``real`` world backend: a UR arm over ur-rtde and its gripper, on the wall clock.

The robot settings reach it already tightened by the site's floors (the loader's
:func:`~pogs_bt.motion.config.real_cell_check`); they are checked against the site file
again here, so a mission built by other means than the loader is held to them too.
"""

from __future__ import annotations

import logging
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from pogs_bt.clock import Clock
from pogs_bt.devices.cameras.config import CameraConfig, open_camera
from pogs_bt.errors import PogsError
from pogs_bt.motion.config import RobotSettings
from pogs_bt.motion.gripper import RobotiqGripper
from pogs_bt.motion.site import DEFAULT_SITE_FILE, SITE_ENV, load_site, site_file, tighten
from pogs_bt.motion.ur_rtde_driver import URRobot
from pogs_bt.paths import PathPolicy
from pogs_bt.world import WorldBackend, register_backend

log = logging.getLogger("pogs_bt.real")


class RealSettings(BaseModel):
    """A real cell: the arm and gripper come from the ``robot`` section; the stereo
    cameras are configured here (:mod:`pogs_bt.devices.cameras.config`)."""

    model_config = ConfigDict(extra="forbid")

    cameras: dict[str, CameraConfig] = Field(
        default_factory=dict,
        description="Stereo cameras by name (static, wrist ...): driver, source, "
        "calibration file, pose.",
    )


class RealWorld:
    """Services: ``robot``, ``gripper`` and, where configured, ``cameras``."""

    def __init__(
        self,
        robot_settings: RobotSettings,
        clock: Clock,
        cameras: dict[str, CameraConfig] | None = None,
        paths: PathPolicy | None = None,
    ) -> None:
        if robot_settings.driver != "ur_rtde":
            raise PogsError("world.backend real needs robot.driver: ur_rtde")
        if clock.simulated:
            raise PogsError("world.backend real runs on the wall clock (world.clock: auto or wall)")
        path = site_file()
        if path is None:
            log.warning(
                "no site file (%s or $%s): the mission's limits, inside the arm's own, are "
                "the only limits on this cell",
                DEFAULT_SITE_FILE,
                SITE_ENV,
            )
        else:
            robot_settings, problems = tighten(robot_settings, load_site(path).limits)
            if problems:
                key, why = problems[0]
                raise PogsError(f"robot.{key}: {why} (site file {path})")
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
            g.host or robot_settings.host,
            g.port,
            g.stroke,
            g.timeout_s,
            g.speed,
            g.force,
            closed_pos=g.closed_pos,
            motion_timeout_s=g.motion_timeout_s,
        )
        self.gripper.activate()
        if cameras:  # no 'cameras' service without any: a mission that needs one says so
            try:
                self.cameras = self._open_cameras(cameras, paths or PathPolicy())
            except BaseException:  # the arm and gripper are connected: let them go
                self.robot.close()
                self.gripper.close_connection()
                raise

    def _open_cameras(self, configs: dict[str, CameraConfig], paths: PathPolicy) -> dict:
        """Every configured camera, opened (a carried one is posed by the kinematics and
        the robot's camera_mount); one that fails to open closes those opened before it."""
        robot = self.robot
        opened: dict = {}
        try:
            for name, config in configs.items():
                opened[name] = open_camera(
                    name, config, self.clock, paths, lambda: robot.kin.fk_camera(robot.state().q)
                )
        except BaseException:
            for camera in opened.values():
                camera.close()
            raise
        return opened

    def close(self) -> None:
        for camera in getattr(self, "cameras", {}).values():
            camera.close()
        self.robot.close()
        self.gripper.close_connection()


def _make(settings: RealSettings, mission: Any, clock: Clock) -> RealWorld:
    paths = PathPolicy(mission.file, trusted=getattr(mission, "trust_paths", False))
    robot = mission.section("robot") or RobotSettings(driver="ur_rtde")
    return RealWorld(robot, clock, settings.cameras, paths)


register_backend(
    WorldBackend(
        "real",
        RealSettings,
        _make,
        "A real UR arm (ur-rtde).",
        simulated=False,
        clocks=("auto", "wall"),
        provides=lambda settings: frozenset(
            {"robot", "gripper", "robot_settings", *(["cameras"] if settings.cameras else [])}
        ),
    )
)
