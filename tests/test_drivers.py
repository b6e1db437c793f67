"""Drivers: SimRobot on the sim clock, Robotiq over a local socket, URRobot with a fake ur-rtde."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest
from fake_rtde import FakeRTDE
from fake_urcap import FakeURCap

from pogs_bt.clock import SimClock
from pogs_bt.errors import DriverError
from pogs_bt.jobs import JobFailed, JobState
from pogs_bt.motion.config import RobotSettings
from pogs_bt.motion.gripper import RobotiqGripper, SimGripper
from pogs_bt.motion.robot import SimRobot
from pogs_bt.motion.ur_rtde_driver import URRobot

SETTINGS = RobotSettings()
HOME = SETTINGS.pose("home")


def sim_robot():
    clock = SimClock()
    kin = SETTINGS.kinematics()
    return SimRobot(kin, SETTINGS.planner(kin), clock, HOME), clock


def test_sim_robot_follows_the_trajectory_on_the_sim_clock():
    robot, clock = sim_robot()
    goal = SETTINGS.pose("observe")
    job = robot.execute(robot.planner.joint_move(HOME, goal))
    job.start()
    clock.advance(job.traj.duration / 2)
    assert job.poll_at(clock.now()) is JobState.RUNNING
    mid_q, _ = job.traj.at(job.traj.duration / 2)
    assert np.allclose(robot.state().q, mid_q, atol=1e-6)
    clock.advance(job.traj.duration)
    assert job.poll_at(clock.now()) is JobState.SUCCEEDED
    assert np.allclose(robot.state().q, goal)


def test_cancel_decelerates_within_limits_instead_of_freezing():
    robot, clock = sim_robot()
    job = robot.execute(robot.planner.joint_move(HOME, HOME + 0.8))
    job.start()
    clock.advance(job.traj.duration / 2)
    v_before = robot.state().qd.copy()
    assert np.abs(v_before).max() > 0.1
    job.cancel()
    qs = []
    for _ in range(200):
        clock.advance(0.002)
        qs.append(robot.state().q)
    qs = np.array(qs)
    qd = np.diff(qs, axis=0) / 0.002
    qdd = np.diff(qd, axis=0) / 0.002
    assert np.abs(qdd).max() <= np.max(SETTINGS.safety.max_joint_acceleration) * 1.05
    assert not robot.state().moving and np.allclose(robot.state().qd, 0)
    assert job.state is JobState.CANCELLED


def test_sim_robot_rejects_a_trajectory_from_elsewhere():
    robot, _ = sim_robot()
    traj = robot.planner.joint_move(HOME + 0.3, HOME)
    with pytest.raises(JobFailed, match="away from the current joints"):
        robot.execute(traj)


def test_sim_gripper_closes_on_an_object_and_reports_it():
    clock = SimClock()
    g = SimGripper(clock, stroke=0.085, speed=0.1)
    g.contact_width = lambda: 0.04
    job = g.close()
    job.start()
    clock.advance(1.0)
    assert job.poll_at(clock.now()) is JobState.SUCCEEDED
    assert g.width() == pytest.approx(0.04) and g.object_detected()
    g.contact_width = lambda: None
    job = g.open()
    job.start()
    clock.advance(1.0)
    job.poll_at(clock.now())
    job = g.close()
    job.start()
    clock.advance(1.0)
    job.poll_at(clock.now())
    assert g.width() == 0.0 and not g.object_detected()


# --- Robotiq over a real socket ---------------------------------------------------------------


def test_robotiq_activates_closes_on_object_and_reports_width():
    server = FakeURCap(object_at=128)
    try:
        g = RobotiqGripper("127.0.0.1", server.port, stroke=0.085, timeout_s=1.0)
        g.activate()
        assert "SET ACT 1" in server.commands
        job = g.close(speed=0.1, force=0.5)
        job.start()
        assert job.join(5) and job.state is JobState.SUCCEEDED
        assert g.object_detected()
        assert g.width() == pytest.approx(0.085 * (1 - 128 / 255))
        assert {"SET POS 255", "SET GTO 1", "SET FOR 128"} <= set(server.commands)
        job = g.open()
        job.start()
        assert job.join(5) and job.state is JobState.SUCCEEDED
        assert g.width() == pytest.approx(0.085) and not g.object_detected()
    finally:
        server.close()


def test_robotiq_reconnects_after_a_dropped_connection():
    server = FakeURCap(drop_after=2)
    try:
        g = RobotiqGripper("127.0.0.1", server.port, timeout_s=1.0)
        assert g.get("STA") == 0
        assert g.get("OBJ") == 3  # this command's connection is dropped; the driver reconnects
    finally:
        server.close()


def test_robotiq_timeout_and_refused_connection_are_clear_errors():
    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen(1)
    try:
        g = RobotiqGripper("127.0.0.1", silent.getsockname()[1], timeout_s=0.2)
        t0 = time.monotonic()
        with pytest.raises(DriverError, match="failed"):
            g.get("STA")
        assert time.monotonic() - t0 < 3
    finally:
        silent.close()
    free = socket.socket()
    free.bind(("127.0.0.1", 0))
    port = free.getsockname()[1]
    free.close()
    with pytest.raises(DriverError, match=r"cannot connect.*URCap"):
        RobotiqGripper("127.0.0.1", port, timeout_s=0.2).get("STA")


# --- URRobot with a fake ur-rtde ----------------------------------------------------------


def ur_robot(fake):
    kin = SETTINGS.kinematics()
    return URRobot(
        "10.0.0.5",
        kin,
        SETTINGS.planner(kin),
        control_factory=lambda h, f: fake,
        receive_factory=lambda h, f: fake,
        backoff_s=0.0,
    )


def test_ur_streams_every_sample_with_the_watchdog_kicked():
    fake = FakeRTDE(HOME)
    robot = ur_robot(fake)
    traj = robot.planner.joint_move(HOME, SETTINGS.pose("observe"))
    job = robot.execute(traj)
    job.start()
    assert job.join(10) and job.state is JobState.SUCCEEDED, job.message
    assert fake.watchdog == 10.0 and fake.calls[0] == "setWatchdog"
    assert fake.kicks == len(fake.servo_targets) >= int(traj.duration * 500)
    assert np.allclose(fake.q, SETTINGS.pose("observe"), atol=1e-6)
    assert fake.calls[-1] == "servoStop"


def test_ur_cancel_decelerates_then_stops_servoing():
    fake = FakeRTDE(HOME)
    robot = ur_robot(fake)
    fake_wait = threading.Event()
    fake.waitPeriod = lambda t0: fake_wait.wait(0.002)  # real-time pacing
    job = robot.execute(robot.planner.joint_move(HOME, HOME + 0.8))
    job.start()
    time.sleep(0.3)
    job.cancel()
    assert job.join(5)
    assert job.state is JobState.CANCELLED
    assert "servoStop" in fake.calls
    steps = np.diff(np.array(fake.servo_targets), axis=0) / robot.dt
    assert np.abs(steps).max() <= max(SETTINGS.safety.max_joint_velocity) * 1.01


def test_ur_guarded_move_stops_at_contact_and_succeeds():
    """A move with stop_at_force zeroes the force sensor, ends early once the TCP force
    passes the threshold (decelerating within limits), and reports the contact."""
    fake = FakeRTDE(HOME)
    fake.contact_after = 100
    robot = ur_robot(fake)
    traj = robot.planner.joint_move(HOME, HOME + 0.5)
    job = robot.execute(traj, "lower", stop_at_force=10.0)
    job.start()
    assert job.join(10) and job.state is JobState.SUCCEEDED, job.message
    assert job.result["contact"] is True
    assert len(job.result["q_contact"]) == 6
    assert fake.zeroed == 1
    full = int(traj.duration * 500)
    assert len(fake.servo_targets) < full / 2  # stopped well before the end
    steps = np.diff(np.array(fake.servo_targets), axis=0) / robot.dt
    assert np.abs(steps).max() <= max(SETTINGS.safety.max_joint_velocity) * 1.01
    fake2 = FakeRTDE(HOME)  # no contact: the whole move, and it says so
    job = ur_robot(fake2).execute(traj, "lower", stop_at_force=10.0)
    job.start()
    assert job.join(10) and job.result == {"contact": False}
    assert np.allclose(fake2.q, HOME + 0.5, atol=1e-6)


def test_ur_protective_stop_fails_the_motion_and_stops():
    fake = FakeRTDE(HOME)
    fake.protective_after = 50
    robot = ur_robot(fake)
    job = robot.execute(robot.planner.joint_move(HOME, HOME + 0.5))
    job.start()
    assert job.join(10)
    assert job.state is JobState.FAILED and "protective stop" in job.message
    assert "stopJ" in fake.calls
    with pytest.raises(JobFailed, match="protective stop"):
        robot.execute(robot.planner.joint_move(HOME, HOME + 0.1))


def test_ur_reconnects_after_disconnect_and_names_host_when_it_cannot():
    fake = FakeRTDE(HOME)
    robot = ur_robot(fake)
    fake.connected = False
    robot.ensure_connected()
    assert fake.reconnects >= 1 and fake.connected

    def refuse(host, freq):
        raise RuntimeError("connection refused")

    with pytest.raises(DriverError, match=r"UR robot at 10\.0\.0\.5.*Remote Control"):
        URRobot(
            "10.0.0.5",
            SETTINGS.kinematics(),
            SETTINGS.planner(),
            control_factory=refuse,
            receive_factory=refuse,
            backoff_s=0.0,
        )
