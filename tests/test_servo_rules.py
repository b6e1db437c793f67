"""The servo's two guards: when it takes the tracked grip, and how far it raises the goal
to keep a held tool off the table."""

import math

import numpy as np

from pogs_bt.manipulation.tool_servo import adopts_tracked_grip, clearance_lift


def _pose(z: float, pitch_deg: float = 0.0) -> np.ndarray:
    a = math.radians(pitch_deg)
    T = np.eye(4)
    T[:3, :3] = [[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]]
    T[2, 3] = z
    return T


# a drill-like tool: grip at the origin, a battery 14 cm below and 8 cm behind it
TOOL = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.02], [-0.08, 0.0, -0.14], [0.0, 0.0, -0.1]])


def test_adoption_is_relative_to_the_tools_reference_confidence():
    # a tool that never scores above 0.5 even where it is (seed 1's drill): adopted at 0.48
    assert adopts_tracked_grip("tracking", 0.48, 0.6, 0.0, 0.75)
    # the same confidence for a tool that scores 0.8 at its true pose: not sure enough
    assert not adopts_tracked_grip("tracking", 0.48, 0.8, 0.0, 0.75)
    # never while uncertain, or while the arm moves
    assert not adopts_tracked_grip("uncertain", 0.9, 0.6, 0.0, 0.75)
    assert not adopts_tracked_grip("tracking", 0.9, 0.6, 0.2, 0.75)


def test_no_lift_with_room_under_the_tool():
    upright = _pose(0.30)  # the battery 16 cm over a table at z = 0
    assert clearance_lift(TOOL, [upright, upright], 0.0, 0.03) == 0.0


def test_a_turn_that_swings_the_tool_down_raises_the_goal_by_the_missing_clearance():
    turned = _pose(0.17, -30.0)  # turned 30 degrees in the fingers: the battery swings down
    low = float((TOOL @ turned[:3, :3].T + turned[:3, 3])[:, 2].min())
    assert low < 0.03  # within the clearance of the table
    goal = _pose(0.30)
    lift = clearance_lift(TOOL, [turned, goal], 0.0, 0.03)
    assert math.isclose(lift, 0.03 - low, abs_tol=1e-12)
    # raised by that much, the turned tool keeps the clearance exactly
    raised = turned.copy()
    raised[2, 3] += lift
    assert math.isclose(clearance_lift(TOOL, [raised, goal], 0.0, 0.03), 0.0, abs_tol=1e-12)


def test_the_way_and_the_goal_are_kept_clear_and_the_lift_is_bounded():
    low_goal = _pose(0.12)  # a goal that would put the battery 2 cm into the table
    assert math.isclose(clearance_lift(TOOL, [_pose(0.3), low_goal], 0.0, 0.03), 0.05)
    # high at both ends, low on the way (a correction swinging the tool through)
    way = [_pose(0.3), _pose(0.17, -30.0), _pose(0.3)]
    assert clearance_lift(TOOL, way, 0.0, 0.03) > 0.02
    # an estimate far under the table (a bad fit) cannot send the arm flying up
    assert clearance_lift(TOOL, [_pose(-2.0), low_goal], 0.0, 0.03, most=0.2) == 0.2
