"""Motion behaviours in missions: the demo's run log shows the motions; halting stops the arm."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pogs_bt.runner import run_mission

ROOT = Path(__file__).resolve().parent.parent


def test_motion_demo_moves_through_poses_and_logs_each_motion(tmp_path):
    result, run = run_mission(ROOT / "missions/motion_demo.yaml", out=tmp_path / "run")
    assert result.exit_code == 0, result.message
    events = [json.loads(x) for x in (tmp_path / "run/events.jsonl").read_text().splitlines()]
    motions = [e for e in events if e["event"] == "motion"]
    assert [e["node"].split("/")[-1] for e in motions] == [
        "to_home",
        "to_observe",
        "approach",
        "lift",
        "to_left",
        "sideways",
        "back_home",
    ]
    assert {e["motion"] for e in motions} == {"joint", "linear"}
    rejected = [e for e in events if e["event"] == "motion_rejected"]
    assert len(rejected) == 1 and "table keep-out plane" in rejected[0]["reason"]
    assert np.allclose(run.world.robot.state().q, run.mission.section("robot").pose("home"))
    assert [e["action"] for e in events if e["event"] == "gripper"] == ["open", "close", "open"]


def test_halting_a_move_stops_the_arm_within_limits(write):
    path = write(
        "m.yaml",
        """
mission: halt_move
world: {backend: sim}
robot: {speed_scale: 0.5}
tree:
  parallel:
    policy: one
    children:
      - move_joints: {name: long_move, pose: [1.5, -1.2, 1.2, -1.5, -1.571, 1.0]}
      - wait: {name: deadline, duration: 1.0}
""",
    )
    result, run = run_mission(path, record=False)
    assert result.exit_code == 0
    robot = run.world.robot
    assert run.executive.stats["parallel/long_move"].halts == 1
    assert robot.state().moving  # decelerating, not frozen
    run.runtime.clock.advance(2.0)
    state = robot.state()
    assert not state.moving and np.allclose(state.qd, 0)
    assert not np.allclose(state.q, [1.5, -1.2, 1.2, -1.5, -1.571, 1.0], atol=1e-3)


def test_unknown_named_pose_fails_cleanly(write):
    path = write(
        "m.yaml",
        "mission: p\nworld: {backend: sim}\ntree:\n  move_joints: {name: go, pose: hoem}\n",
    )
    result, _ = run_mission(path, record=False)
    assert result.exit_code == 1 and "no named pose 'hoem'" in result.message


def test_gripper_expect_object_fails_when_nothing_is_held(write):
    path = write(
        "m.yaml",
        "mission: g\nworld: {backend: sim}\ntree:\n"
        "  gripper: {name: grab, action: close, expect: object}\n",
    )
    result, _ = run_mission(path, record=False)
    assert result.exit_code == 1 and "nothing held" in result.message


def test_stop_behaviour_brings_a_servoing_arm_to_rest(write):
    path = write(
        "m.yaml",
        """
mission: stop_demo
world: {backend: sim}
tree:
  sequence:
    children:
      - stop: {name: halt}
""",
    )
    result, run = run_mission(path, record=False)
    assert result.exit_code == 0
    assert not run.world.robot.state().moving
