"""The self-filter draws the robot into a camera frame from its joint angles."""

from __future__ import annotations

import numpy as np

from pogs_bt.clock import SimClock
from pogs_bt.motion.config import RobotSettings
from pogs_bt.motion.robot_shape import robot_parts
from pogs_bt.perception.self_filter import robot_pixels
from pogs_bt.shapes import box
from pogs_bt.sim.world import SimSettings, SimWorld


def test_robot_pixels_match_what_the_camera_sees_of_the_arm():
    world = SimWorld(RobotSettings(), SimClock(), SimSettings(scene="iron_shelf"), seed=0)
    f = world.cameras["static"].read()
    seen = f.extras["instance"] == -2  # the simulator's own label for robot pixels
    assert seen.sum() > 500  # the arm is in the static camera's view at home
    K = f.intrinsics
    parts = robot_parts(world.robot.kin, world.robot.q, world.gripper.width())
    exact = robot_pixels(parts, f.T_world_camera, K.K, K.width, K.height, pad_px=0)
    assert (exact & seen).sum() / (exact | seen).sum() > 0.95
    padded = robot_pixels(parts, f.T_world_camera, K.K, K.width, K.height, f.depth)
    assert (padded & seen).sum() == seen.sum()  # every robot pixel removed
    objects = f.extras["instance"] > 0
    assert (padded & objects).sum() < 0.01 * objects.sum()


def test_what_stands_in_front_of_the_robot_stays_in_view():
    v, faces = box((0.2, 0.2, 0.2), centre=(0.0, 0.0, 1.0))  # 1 m in front of the camera
    K = np.array([[100.0, 0, 49.5], [0, 100.0, 49.5], [0, 0, 1]])
    depth = np.full((100, 100), 1.05, np.float32)
    depth[45:55, 45:55] = 0.5  # something held up between the camera and the robot
    mask = robot_pixels([(v, faces)], np.eye(4), K, 100, 100, depth, pad_px=0)
    assert mask[41, 50] and mask[50, 41]  # the box's face is the robot
    assert not mask[45:55, 45:55].any()  # the nearer thing is not
    assert not mask[5, 5]  # outside the silhouette
