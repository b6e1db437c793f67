"""The site file: a real cell's floors that no mission, override or default can loosen."""

from __future__ import annotations

import pytest

from pogs_bt.clock import WallClock
from pogs_bt.errors import MissionError, PogsError
from pogs_bt.mission import load
from pogs_bt.motion.config import RobotSettings
from pogs_bt.real_world import RealWorld

SITE = """
cell: bench-2
max_tcp_speed: 0.25
max_joint_velocity: [1.0, 1.0, 1.0, 2.0, 2.0, 2.0]
workspace_min: [-0.8, -0.8, -0.02]
workspace_max: [0.8, 0.8, 0.9]
table_z: 0.0
table_clearance: 0.005
speed_scale: 0.5
"""
REAL = "mission: cell\nworld: {backend: real}\nrobot:\n  driver: ur_rtde\n"


@pytest.fixture
def site(tmp_path, monkeypatch):
    path = tmp_path / "site.yaml"
    path.write_text(SITE)
    monkeypatch.setenv("POGS_BT_SITE", str(path))
    return path


def problems(exc: pytest.ExceptionInfo) -> list[str]:
    return [str(p) for p in exc.value.problems]


def test_a_real_mission_takes_the_sites_floors_where_it_sets_nothing(write, site):
    mission = load(write("m.yaml", REAL + "tree: succeed\n"))
    robot = mission.section("robot")
    assert robot.safety.max_tcp_speed == 0.25
    assert robot.safety.max_joint_velocity == (1.0, 1.0, 1.0, 1.5, 1.5, 1.5)  # the tighter
    assert robot.safety.table_clearance == 0.005
    assert robot.speed_scale == 0.5


def test_a_mission_that_loosens_a_floor_is_refused_where_it_does(write, site):
    path = write(
        "m.yaml",
        REAL + "  safety:\n    max_tcp_speed: 0.4\n    table_z: -0.1\ntree: succeed\n",
    )
    with pytest.raises(MissionError) as info:
        load(path)
    found = problems(info)
    assert any(
        "m.yaml:6:20" in p and "robot.safety.max_tcp_speed" in p and str(site) in p for p in found
    ), found
    assert any("m.yaml:7:14" in p and "robot.safety.table_z" in p for p in found), found


def test_an_override_cannot_loosen_a_floor_either(write, site):
    path = write("m.yaml", REAL + "tree: succeed\n")
    with pytest.raises(MissionError) as info:
        load(path, ["robot.safety.workspace_max=[2.0, 2.0, 1.5]", "robot.speed_scale=1.0"])
    found = problems(info)
    assert any(p.startswith("--set") and "workspace_max" in p for p in found), found
    assert any(p.startswith("--set") and "speed_scale" in p for p in found), found


def test_a_mission_may_tighten_below_the_site(write, site):
    path = write("m.yaml", REAL + "  safety: {max_tcp_speed: 0.1}\ntree: succeed\n")
    assert load(path).section("robot").safety.max_tcp_speed == 0.1


def test_a_site_file_named_but_missing_or_wrong_is_a_located_error(write, tmp_path, monkeypatch):
    path = write("m.yaml", REAL + "tree: succeed\n")
    monkeypatch.setenv("POGS_BT_SITE", str(tmp_path / "nope.yaml"))
    with pytest.raises(MissionError, match=r"nope\.yaml"):
        load(path)
    bad = tmp_path / "bad.yaml"
    bad.write_text("cell: x\nmax_tcp_speed: .nan\nspeed: 3\n")
    monkeypatch.setenv("POGS_BT_SITE", str(bad))
    with pytest.raises(MissionError) as info:
        load(path)
    found = problems(info)
    assert any("bad.yaml:2:16" in p and "finite" in p for p in found), found
    assert any("bad.yaml:3:1" in p and "unknown key" in p for p in found), found


def test_the_simulator_ignores_the_site_file(write, site):
    mission = load(write("m.yaml", "mission: sim\nworld: {backend: empty}\ntree: succeed\n"))
    assert mission.section("robot").safety.max_tcp_speed == 0.5


def test_the_real_world_holds_a_mission_built_around_the_loader_to_the_site(site):
    loose = RobotSettings(driver="ur_rtde", safety={"max_tcp_speed": 0.8})
    with pytest.raises(PogsError, match=r"max_tcp_speed.*site"):
        RealWorld(loose, WallClock())  # refused before it connects to anything


def test_a_real_arm_needs_the_real_world_and_back(write):
    with pytest.raises(MissionError, match=r"robot\.driver"):
        load(write("a.yaml", "mission: a\nworld: {backend: real}\ntree: succeed\n"))
    with pytest.raises(MissionError, match=r"needs world\.backend real"):
        load(write("b.yaml", "mission: b\nrobot: {driver: ur_rtde}\ntree: succeed\n"))


def test_a_mission_cannot_move_the_tcp_or_change_the_arm_the_site_names(
    write, tmp_path, monkeypatch
):
    path = tmp_path / "site.yaml"
    path.write_text("model: ur5e\ntcp_xyz: [0.0, 0.0, 0.155]\ngripper_stroke: 0.085\n")
    monkeypatch.setenv("POGS_BT_SITE", str(path))
    bad = write(
        "m.yaml",
        REAL + "  model: ur10e\n  tcp: {xyz: [0.0, 0.0, -0.3]}\n"
        "  gripper: {max_width: 0.001}\ntree: succeed\n",
    )
    with pytest.raises(MissionError) as info:
        load(bad)
    found = " ".join(problems(info))
    assert "robot.model" in found and "robot.tcp.xyz" in found and "robot.gripper" in found
    robot = load(write("ok.yaml", REAL + "tree: succeed\n")).section("robot")
    assert robot.model == "ur5e" and robot.tcp.xyz == (0.0, 0.0, 0.155)
    assert robot.gripper.stroke == 0.085


def test_the_run_records_the_limits_in_force_not_the_missions(write, site):
    mission = load(
        write(
            "m.yaml",
            REAL
            + "  safety: {max_tcp_speed: 0.4}\n  speed_scale: 0.3\ntree: succeed\n".replace(
                "0.4", "0.2"
            ),
        )
    )
    assert mission.resolved["robot"]["safety"]["max_tcp_speed"] == 0.2
    assert mission.resolved["robot"]["safety"]["workspace_max"] == [0.8, 0.8, 0.9]  # the site's
