"""The UR driver's fault paths against a fake controller: each ends with the arm told to
stop and a clear failure, never a traceback or a motion that runs on."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from fake_rtde import SAFETY_SAFEGUARD_STOP, FakeRTDE

from pogs_bt.errors import DriverError
from pogs_bt.jobs import JobFailed, JobState
from pogs_bt.motion.config import RobotSettings
from pogs_bt.motion.safety import SafetyViolation
from pogs_bt.motion.ur_rtde_driver import URRobot

SETTINGS = RobotSettings()
KIN = SETTINGS.kinematics()
HOME = SETTINGS.pose("home")
GOAL = HOME + np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])  # the base turns: clear of everything


def ur_robot(fake: FakeRTDE, watchdog_hz: float = 10.0) -> URRobot:
    return URRobot(
        "10.0.0.5",
        KIN,
        SETTINGS.planner(KIN),
        watchdog_hz=watchdog_hz,
        control_factory=lambda h, f: fake,
        receive_factory=lambda h, f: fake,
        backoff_s=0.0,
    )


def stream(fake: FakeRTDE, robot: URRobot | None = None):
    robot = robot or ur_robot(fake)
    job = robot.execute(robot.planner.joint_move(HOME, GOAL))
    job.start()
    assert job.join(10)
    return job


def stopped(fake: FakeRTDE) -> bool:
    return "stopJ" in fake.calls and "servoStop" in fake.calls


def test_an_emergency_stop_mid_move_fails_it_and_nothing_more_is_streamed():
    fake = FakeRTDE(HOME)
    fake.estop_after = 40
    job = stream(fake)
    assert job.state is JobState.FAILED and "emergency stop pressed" in job.message
    assert stopped(fake)
    assert len(fake.servo_targets) <= 40 + 10  # seen within one fault check


def test_a_change_of_safety_mode_mid_move_fails_it():
    fake = FakeRTDE(HOME)
    fake.safety_mode_after = (30, SAFETY_SAFEGUARD_STOP)
    job = stream(fake)
    assert job.state is JobState.FAILED and f"safety mode {SAFETY_SAFEGUARD_STOP}" in job.message
    assert stopped(fake)


def test_a_link_that_drops_mid_move_fails_it_cleanly():
    fake = FakeRTDE(HOME)
    fake.disconnect_after = 25
    job = stream(fake)
    assert job.state is JobState.FAILED
    assert "10.0.0.5" in job.message and "watchdog" in job.message
    assert job.error_trace == ""  # a failed action for the tree, not a crash
    assert len(fake.servo_targets) == 25


def test_a_stalled_process_lets_the_watchdog_stop_the_arm_and_the_move_fails():
    fake = FakeRTDE(HOME)
    fake.stall_at, fake.stall_s = 20, 0.3  # no kick for 0.3 s at a 10 Hz watchdog
    job = stream(fake)
    assert not fake.program_running  # the controller stopped the script
    assert job.state is JobState.FAILED and "not running" in job.message
    assert len(fake.servo_targets) == 20


def test_a_controller_that_refuses_servoj_fails_the_move():
    fake = FakeRTDE(HOME)
    fake.servoj_answer = False
    job = stream(fake)
    assert job.state is JobState.FAILED and "refused servoJ" in job.message
    assert len(fake.servo_targets) == 1 and stopped(fake)


def test_a_faulted_arm_refuses_to_start_a_move_and_sends_nothing():
    fake = FakeRTDE(HOME)
    fake.estop = True
    robot = ur_robot(fake)
    with pytest.raises(JobFailed, match="emergency stop"):
        robot.execute(robot.planner.joint_move(HOME, GOAL))
    assert fake.servo_targets == []


def servoing(fake: FakeRTDE, robot: URRobot, seconds: float = 3.0) -> None:
    """Servo towards GOAL until the loop ends on its own (or ``seconds`` pass)."""
    robot.servo(GOAL)
    deadline = time.monotonic() + seconds
    while robot._servo_thread is not None and robot._servo_thread.is_alive():
        assert time.monotonic() < deadline, "the servo loop did not stop"
        time.sleep(0.01)


@pytest.mark.parametrize(
    "fault,message",
    [
        ("protective_after", "protective stop"),
        ("estop_after", "emergency stop"),
        ("disconnect_after", "not connected"),
    ],
)
def test_a_fault_while_servoing_stops_the_arm_and_the_next_target_reports_it(fault, message):
    fake = FakeRTDE(HOME)
    fake.waitPeriod = lambda t0: time.sleep(0.0005)  # about real time, not a busy loop
    setattr(fake, fault, 30)
    robot = ur_robot(fake)
    servoing(fake, robot)
    assert "stopJ" in fake.calls
    sent = len(fake.servo_targets)
    with pytest.raises(DriverError, match=message):
        robot.servo(GOAL)
    time.sleep(0.05)
    assert len(fake.servo_targets) == sent  # nothing more after the fault


def test_a_stalled_servo_loop_lets_the_watchdog_stop_the_arm():
    fake = FakeRTDE(HOME)
    fake.stall_at, fake.stall_s = 15, 0.3
    robot = ur_robot(fake)
    servoing(fake, robot)
    assert not fake.program_running
    with pytest.raises(DriverError, match="not running"):
        robot.servo(GOAL)


def test_stopping_a_servo_session_decelerates_within_the_limits():
    fake = FakeRTDE(HOME)
    gate = threading.Event()
    fake.waitPeriod = lambda t0: gate.wait(0.002)
    robot = ur_robot(fake)
    robot.servo(GOAL)
    time.sleep(0.4)
    robot.end_servo()
    q = np.array(fake.servo_targets)
    assert len(q) > 20 and fake.calls[-1] == "servoStop"
    v = np.abs(np.diff(q, axis=0)) / robot.dt
    assert v.max() <= max(SETTINGS.safety.max_joint_velocity) * 1.01
    assert np.abs(q[-1] - q[-2]).max() / robot.dt < 0.01  # at rest at the end


def test_a_servo_session_ends_before_a_planned_move_streams():
    fake = FakeRTDE(HOME)
    fake.waitPeriod = lambda t0: time.sleep(0.0005)
    robot = ur_robot(fake)
    robot.servo(HOME + np.array([0.2, 0, 0, 0, 0, 0]))
    time.sleep(0.2)
    q_then = np.asarray(fake.getActualQ())
    with pytest.raises(SafetyViolation, match="first sample"):  # the servo's stop moved on
        robot.execute(robot.planner.joint_move(q_then, q_then + 0.1))
    assert robot._servo_thread is None  # only one command source drives the arm
    q_now = np.asarray(fake.getActualQ())
    job = robot.execute(robot.planner.joint_move(q_now, q_now + np.array([0.1, 0, 0, 0, 0, 0])))
    job.start()
    assert job.join(10) and job.state is JobState.SUCCEEDED, job.message
    sent = np.array(fake.servo_targets)
    steps = np.abs(np.diff(sent, axis=0)).max(axis=1) / robot.dt
    assert steps.max() <= max(SETTINGS.safety.max_joint_velocity) * 1.01


def test_a_servo_thread_that_does_not_stop_blocks_every_new_command():
    fake = FakeRTDE(HOME)
    release = threading.Event()
    fake.waitPeriod = lambda t0: release.wait(10)  # a controller call that hangs
    robot = ur_robot(fake)
    robot.takeover_timeout_s = 0.2
    robot.servo(GOAL)
    time.sleep(0.1)
    robot.end_servo()  # the thread is stuck: the arm is told to stop, the thread kept
    assert "stopJ" in fake.calls and robot._servo_thread is not None
    with pytest.raises(DriverError, match="has not stopped"):
        robot.servo(GOAL)
    with pytest.raises(JobFailed, match="has not stopped"):
        robot.execute(robot.planner.joint_move(HOME, GOAL))
    release.set()
    robot._servo_thread.join(5)
