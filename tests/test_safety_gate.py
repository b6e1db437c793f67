"""The one safety gate: limits that cannot be switched off, and nothing unsafe ever sent.

The property tests drive a servo with adversarial targets (NaN, infinities, huge values,
poses under the table and far outside the workspace) and check every sample that
reached the arm with a checker written here, independently of the gate: in the
simulator every state the arm passed through, on the UR driver every servoJ the fake
controller recorded.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time

import numpy as np
import pytest
from fake_rtde import FakeRTDE
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from pogs_bt.clock import SimClock
from pogs_bt.errors import DriverError, PogsError
from pogs_bt.motion.config import RobotSettings
from pogs_bt.motion.gate import SafetyGate, UnsafeLimits
from pogs_bt.motion.robot import SimRobot
from pogs_bt.motion.safety import Payload, SafetyLimits, SafetyViolation, check_trajectory
from pogs_bt.motion.trajectory import JointTrajectory
from pogs_bt.motion.ur_rtde_driver import URRobot

SETTINGS = RobotSettings()
KIN = SETTINGS.kinematics()
HOME = SETTINGS.pose("home")
LIMITS = SETTINGS.safety
FLOOR = LIMITS.table_z + LIMITS.table_clearance
HALF = SETTINGS.gripper.stroke / 2
SAMPLES_CHECKED = {"sim": 0, "ur": 0}


# --- an independent checker of what reached the arm ----------------------------------------


def unsafe_steps(qs: np.ndarray, dt: float, q_start: np.ndarray, slack: float = 1e-6) -> list[str]:
    """What is wrong with a sequence of joint samples ``dt`` apart starting after
    ``q_start``: each must be finite, in the joint range, within the joint speed, the TCP
    speed, the workspace box and above the table keep-out for the TCP and both finger
    tips (or no lower than the sample before, backing out)."""
    if len(qs) == 0:
        return []
    qs = np.vstack([q_start, qs])
    if not np.all(np.isfinite(qs)):
        return ["non-finite sample"]
    wrong = []
    lo, hi = KIN.joint_min, KIN.joint_max
    if np.any(qs < lo - 1e-9) or np.any(qs > hi + 1e-9):
        wrong.append("joint range")
    v = np.abs(np.diff(qs, axis=0)) / dt
    if np.any(v > np.asarray(LIMITS.max_joint_velocity) * (1 + slack) + 1e-6):
        wrong.append(f"joint speed {v.max():.3f}")
    T = KIN.fk(qs)
    p = T[:, :3, 3]
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / dt
    if np.any(speed > LIMITS.max_tcp_speed * (1 + slack) + 1e-6):
        wrong.append(f"TCP speed {speed.max():.3f}")
    if np.any(p < np.asarray(LIMITS.workspace_min) - 1e-6) or np.any(
        p > np.asarray(LIMITS.workspace_max) + 1e-6
    ):
        wrong.append("workspace box")
    y = T[:, :3, 1]
    for name, z in (
        ("TCP", p[:, 2]),
        ("finger A", p[:, 2] + HALF * y[:, 2]),
        ("finger B", p[:, 2] - HALF * y[:, 2]),
    ):
        allowed = np.minimum(FLOOR, z[:-1])  # from inside the band: only back out
        if np.any(z[1:] < allowed - 1e-6):
            wrong.append(f"{name} below the table keep-out ({z.min():.4f} m)")
    return wrong


# --- adversarial servo targets ------------------------------------------------------------

HOSTILE = [math.nan, math.inf, -math.inf, 1e300, -1e300, 1e6]
near_home = st.lists(st.floats(-1.6, 1.6), min_size=6, max_size=6).map(
    lambda d: HOME + np.asarray(d)
)
hostile = st.tuples(
    st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6),
    st.integers(0, 5),
    st.sampled_from(HOSTILE),
).map(lambda t: np.where(np.arange(6) == t[1], t[2], HOME + np.asarray(t[0])))
far = st.lists(st.floats(-7.0, 7.0), min_size=6, max_size=6).map(np.asarray)
wrong_shape = st.lists(st.floats(-1, 1), min_size=0, max_size=9).filter(lambda x: len(x) != 6)
targets = st.lists(
    st.tuples(st.one_of(near_home, near_home, hostile, far, wrong_shape), st.integers(1, 150)),
    min_size=1,
    max_size=5,
)


TURNING = [  # found by hypothesis: a new target while moving fast turned the TCP over its
    # speed limit (refused), and the stop after the refusal skipped a period
    (HOME + np.array([0.0, 0.0, 0.0, 0.0, 1.0, 0.0]), 70),
    (HOME + np.array([0.0, 0.0, 0.0, 0.0, 1.0, 0.0]), 108),
    (HOME + np.array([1.0, 0.0, 0.0, 1.0, 0.0, 0.0]), 124),
]


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sequence=targets)
@example(sequence=TURNING)
def test_no_servo_target_moves_the_simulated_arm_anywhere_unsafe(sequence):
    clock = SimClock()
    robot = SimRobot(KIN, SETTINGS.planner(KIN), clock, HOME)
    states: list[np.ndarray] = []
    clock.add_stepper(lambda t0, t1: states.append(robot.q.copy()))
    for target, cycles in sequence:
        # refused: a hostile target, or the last session was stopped by the gate
        with contextlib.suppress(SafetyViolation):
            robot.servo(target)
        clock.advance(cycles * 0.002)
    robot.end_servo()
    clock.advance(1.5)  # every stop to rest
    qs = np.array(states)
    SAMPLES_CHECKED["sim"] += len(qs)
    # the arm's braking after a refusal is the controller's, outside the sample stream;
    # the gate's look-ahead keeps it off the table: 1 mm of slack for its approximation
    wrong = unsafe_steps(qs, 0.002, HOME, slack=0.02)
    assert not wrong, wrong
    assert not robot.state().moving


class SteppedFake(FakeRTDE):
    """A fake controller whose streaming loop runs only the cycles a test releases."""

    def __init__(self, q0):
        super().__init__(q0)
        self.step_gate = threading.Semaphore(0)


def ur_robot(fake: FakeRTDE) -> URRobot:
    return URRobot(
        "10.0.0.5",
        KIN,
        SETTINGS.planner(KIN),
        control_factory=lambda h, f: fake,
        receive_factory=lambda h, f: fake,
        backoff_s=0.0,
    )


def run_cycles(robot: URRobot, fake: SteppedFake, n: int) -> None:
    """Release ``n`` control cycles of the servo loop and wait for them (or its end)."""
    goal = fake.cycles + n
    fake.step_gate.release(n)
    deadline = time.monotonic() + 10
    while fake.cycles < goal and time.monotonic() < deadline:
        thread = robot._servo_thread
        if thread is None or not thread.is_alive():
            return
        time.sleep(0.0005)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sequence=targets)
def test_no_servo_target_makes_the_ur_driver_send_anything_unsafe(sequence):
    fake = SteppedFake(HOME)
    robot = ur_robot(fake)
    for target, cycles in sequence:
        try:
            robot.servo(target)
        except (SafetyViolation, DriverError):
            continue
        run_cycles(robot, fake, cycles)
    fake.step_gate.release(100_000)  # let the loop see the stop and stream its stop
    robot.end_servo()
    sent = np.array(fake.servo_targets)
    SAMPLES_CHECKED["ur"] += len(sent)
    wrong = unsafe_steps(sent, robot.dt, HOME)
    assert not wrong, wrong


def test_the_property_tests_checked_many_samples():
    """Run after the two property tests (file order): they looked at real streams."""
    print(f"servo samples checked: {SAMPLES_CHECKED}")
    assert SAMPLES_CHECKED["sim"] > 5_000 and SAMPLES_CHECKED["ur"] > 500


# --- refusals and what follows them -----------------------------------------------------


def under_the_table() -> np.ndarray:
    T = KIN.fk(HOME)
    T[2, 3] = LIMITS.table_z - 0.10
    T[:3, :3] = KIN.fk(HOME)[:3, :3]
    return KIN.ik_nearest(T, HOME)


def test_a_servo_target_under_the_table_is_refused_and_the_arm_stops_above_it():
    clock = SimClock()
    robot = SimRobot(KIN, SETTINGS.planner(KIN), clock, HOME)
    lows: list[float] = []
    clock.add_stepper(lambda t0, t1: lows.append(float(KIN.fk(robot.q)[2, 3])))
    robot.servo(under_the_table())
    clock.advance(4.0)
    with pytest.raises(SafetyViolation, match="table keep-out"):
        robot.servo(under_the_table())
    assert not robot.state().moving
    assert min(lows) >= FLOOR - 1e-3  # braked from the refusal, short of the keep-out
    assert min(lows) < KIN.fk(HOME)[2, 3] - 0.1  # it did servo down towards it first


def test_a_servo_target_that_swings_a_held_object_into_the_table_is_refused():
    clock = SimClock()
    planner = SETTINGS.planner(KIN)
    robot = SimRobot(KIN, planner, clock, HOME)
    hanging = np.array([[0, 0, 0.25], [0.02, 0, 0.25], [0, 0.02, 0.25], [0, 0, 0.0]], float)
    planner.payload.hold("drill", hanging)  # 25 cm under the fingers, along the tool axis
    T = KIN.fk(HOME)
    T[2, 3] = LIMITS.table_z + 0.2  # the TCP stays 20 cm above the table
    robot.servo(KIN.ik_nearest(T, HOME))
    clock.advance(5.0)
    with pytest.raises(SafetyViolation, match="held drill height"):
        robot.servo(KIN.ik_nearest(T, HOME))
    assert KIN.fk(robot.q)[2, 3] > LIMITS.table_z + 0.2


@pytest.mark.parametrize("bad", [math.nan, math.inf, 1e300])
def test_a_non_finite_or_huge_target_is_refused_or_clipped_never_followed(bad):
    clock = SimClock()
    robot = SimRobot(KIN, SETTINGS.planner(KIN), clock, HOME)
    target = HOME.copy()
    target[1] = bad
    if math.isfinite(bad):  # huge: clipped to the joint range, then stopped by the gate
        robot.servo(target)
        clock.advance(3.0)
        assert np.all(np.isfinite(robot.q)) and KIN.within_limits(robot.q)
        return
    with pytest.raises(SafetyViolation, match="not a finite number"):
        robot.servo(target)
    assert np.array_equal(robot.q, HOME)


def test_a_far_servo_target_is_followed_under_the_tcp_speed_limit():
    clock = SimClock()
    robot = SimRobot(KIN, SETTINGS.planner(KIN), clock, HOME)
    goal = SETTINGS.pose("observe")
    qs: list[np.ndarray] = []
    clock.add_stepper(lambda t0, t1: qs.append(robot.q.copy()))
    robot.servo(goal)
    clock.advance(6.0)
    robot.servo(goal)  # not refused on the way
    assert np.allclose(robot.q, goal, atol=1e-4)
    p = KIN.fk(np.array(qs))[:, :3, 3]
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / 0.002
    assert speed.max() <= LIMITS.max_tcp_speed
    assert speed.max() > 0.25 * LIMITS.max_tcp_speed  # not crawling


def test_the_ur_servo_refusal_stops_the_arm_with_the_controllers_stop():
    fake = SteppedFake(HOME)
    robot = ur_robot(fake)
    robot.servo(under_the_table())
    run_cycles(robot, fake, 3000)
    fake.step_gate.release(10_000)
    robot._servo_thread.join(5)
    assert "stopJ" in fake.calls and "servoStop" in fake.calls
    with pytest.raises(SafetyViolation, match="table keep-out"):
        robot.servo(HOME)
    assert not unsafe_steps(np.array(fake.servo_targets), robot.dt, HOME)


def test_the_ur_driver_sends_nothing_for_a_nan_target():
    fake = SteppedFake(HOME)
    robot = ur_robot(fake)
    with pytest.raises(SafetyViolation, match="not a finite number"):
        robot.servo(np.array([0, math.nan, 0, 0, 0, 0]))
    assert fake.servo_targets == [] and robot._servo_thread is None


# --- trajectories ------------------------------------------------------------------------


@pytest.mark.parametrize("field", ["q", "qd", "qdd", "t"])
def test_a_trajectory_with_a_non_finite_sample_is_refused(field):
    t = np.linspace(0, 1, 11)
    arrays = {
        "t": t,
        "q": np.tile(HOME, (11, 1)),
        "qd": np.zeros((11, 6)),
        "qdd": np.zeros((11, 6)),
    }
    arrays[field] = arrays[field].copy()
    if field == "t":
        arrays["t"][5] = math.nan
    else:
        arrays[field][5, 2] = math.nan
    traj = JointTrajectory(arrays["t"], arrays["q"], arrays["qd"], arrays["qdd"])
    with pytest.raises(SafetyViolation, match="not a finite number"):
        check_trajectory(traj, KIN, LIMITS)


def test_the_ur_driver_refuses_a_trajectory_it_was_handed_unchecked():
    fake = FakeRTDE(HOME)
    robot = ur_robot(fake)
    n = 200
    dive = np.linspace(HOME, under_the_table(), n)
    traj = JointTrajectory(np.linspace(0, 4, n), dive, np.zeros((n, 6)), np.zeros((n, 6)))
    with pytest.raises(SafetyViolation, match="table keep-out"):
        robot.execute(traj)
    assert fake.servo_targets == []


# --- limits that cannot be switched off ---------------------------------------------------


@pytest.mark.parametrize(
    "change",
    [
        {"table_z": math.nan},
        {"workspace_min": (math.nan,) * 3},
        {"max_tcp_speed": math.inf},
        {"tolerance": 1e9},
        {"max_joint_velocity": (-1.0,) * 6},
        {"workspace_min": (0.5, 0.5, 0.5), "workspace_max": (0.0, 0.0, 0.0)},
        {"max_joint_jerk": (1e9,) * 6},
    ],
)
def test_limits_that_would_not_hold_are_refused(change):
    with pytest.raises(ValidationError):
        SafetyLimits.model_validate({**LIMITS.model_dump(), **change})
    # a copy made without validation is refused where it would be used
    sneaky = LIMITS.model_copy(update=change)
    with pytest.raises(UnsafeLimits):
        SafetyGate(KIN, sneaky, HALF)


@pytest.mark.parametrize(
    "robot,where",
    [
        ({"safety": {"max_joint_velocity": [9.0] * 6}}, ("safety", "max_joint_velocity")),
        ({"safety": {"max_tcp_speed": 5.0}}, ("safety", "max_tcp_speed")),
        ({"safety": {"joint_max": [7.0] * 6}}, ("safety", "joint_max")),
        ({"safety": {"workspace_min": [0.0, 0.0, 0.5]}}, ("initial_pose",)),
        ({"safety": {"table_z": 0.4}}, ("initial_pose",)),  # home's TCP is 0.31 m up
        ({"frequency_hz": 1e8}, ("frequency_hz",)),
        ({"initial_pose": "nowhere"}, ("initial_pose",)),
    ],
)
def test_robot_settings_beyond_the_arm_or_not_containing_home_are_refused(robot, where):
    with pytest.raises(ValidationError) as info:
        RobotSettings.model_validate(robot)
    assert any(tuple(e["loc"]) == where for e in info.value.errors()), info.value.errors()


def test_limits_cannot_be_changed_once_validated():
    with pytest.raises(ValidationError):
        LIMITS.table_z = -5.0  # type: ignore[misc]


def test_a_gate_holds_its_own_joint_range():
    kin = SETTINGS.kinematics()
    gate = SafetyGate(kin, LIMITS, HALF)
    kin.joint_max[:] = 100.0  # someone widens the kinematics' range afterwards
    assert np.all(gate.kin.joint_max < 7.0)
    bad = kin.joint_min.copy()
    bad[0] = -math.inf
    kin.joint_min = bad
    with pytest.raises(UnsafeLimits):
        SafetyGate(kin, LIMITS, HALF)


def test_payload_points_that_are_not_finite_are_dropped():
    p = Payload()
    p.hold("thing", np.array([[0, 0, 0.1], [math.nan, 0, 0], [0, 0, 0.2]]))
    assert np.all(np.isfinite(p.points_tcp)) and len(p.points_tcp) == 2


def test_the_unsafe_limits_error_is_a_clean_user_error():
    assert issubclass(UnsafeLimits, PogsError)


def test_a_trajectory_that_declares_no_speed_but_jumps_is_refused():
    n = 5
    q = np.tile(HOME, (n, 1))
    q[2:, 5] += 0.5  # 0.5 rad in one 2 ms step, declared motionless
    traj = JointTrajectory(np.arange(n) * 0.002, q, np.zeros((n, 6)), np.zeros((n, 6)))
    with pytest.raises(SafetyViolation, match="joint speed of joint 6 \\(the step sent\\)"):
        check_trajectory(traj, KIN, LIMITS)
    qd = np.zeros(6)
    with pytest.raises(SafetyViolation, match="the step sent"):
        SafetyGate(KIN, LIMITS, HALF).check_servo_step(HOME, q[2], qd, qd, 0.002)


def test_a_move_that_does_not_start_where_the_arm_is_is_refused_on_the_ur():
    fake = FakeRTDE(HOME)
    robot = ur_robot(fake)
    planned_from = HOME + np.array([0, 0, 0, 0, 0, 0.005])  # 5 mrad: 2.5 rad/s at 500 Hz
    traj = robot.planner.joint_move(planned_from, planned_from + 0.1)
    with pytest.raises(SafetyViolation, match="first sample of joint 6"):
        robot.execute(traj)
    assert fake.servo_targets == []


def test_a_servo_target_beyond_the_joint_range_is_followed_to_the_edge_without_refusal():
    clock = SimClock()
    robot = SimRobot(KIN, SETTINGS.planner(KIN), clock, HOME)
    for joint in (0, 5):
        target = HOME.copy()
        target[joint] = 50.0  # clipped to the joint range, then braked into it
        robot.servo(target)
        clock.advance(12.0)
        robot.servo(target)  # not refused on the way
        assert robot.q[joint] == pytest.approx(KIN.joint_max[joint], abs=1e-4)
        robot.end_servo()
        clock.advance(1.0)
        robot.servo(HOME)
        clock.advance(12.0)


def test_the_stop_a_servo_sample_is_checked_with_starts_from_its_acceleration():
    gate = SafetyGate(KIN, LIMITS, HALF)
    qd = np.full(6, 1.0)
    coasting = gate.stop_trajectory(HOME, qd, np.zeros(6))
    speeding_up = gate.stop_trajectory(HOME, qd, np.full(6, 3.0))
    slowing = gate.stop_trajectory(HOME, qd, np.full(6, -3.0))
    far = [np.asarray(t.at_time(t.duration)[0]) - HOME for t in (coasting, speeding_up, slowing)]
    assert np.all(far[1] > far[0]) and np.all(far[2] < far[0])


def test_the_gate_keeps_to_the_limits_own_joint_range():
    narrow = LIMITS.model_copy(update={"joint_min": (-1.0,) * 6, "joint_max": (1.0,) * 6})
    from pogs_bt.motion.kinematics import URKinematics

    gate = SafetyGate(URKinematics.named("ur5e"), narrow, HALF)  # the arm's ±2π kinematics
    assert np.all(gate.kin.joint_max <= 1.0) and np.all(gate.kin.joint_min >= -1.0)
