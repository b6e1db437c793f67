"""Planner output always respects the limits (property-based), linear moves stay straight."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pogs_bt.motion.config import RobotSettings
from pogs_bt.motion.safety import SafetyLimits, SafetyViolation, check_trajectory
from pogs_bt.motion.trajectory import JointTrajectory, OnlineServo, PlanningError

SETTINGS = RobotSettings()
KIN = SETTINGS.kinematics()
HOME = SETTINGS.pose("home")


def planner(scale=1.0):
    return SETTINGS.planner(KIN).scaled(scale)


def assert_within_limits(traj: JointTrajectory, limits: SafetyLimits) -> None:
    check_trajectory(traj, KIN, limits)  # raises on any violation
    assert np.all(np.abs(traj.qd) <= np.asarray(limits.max_joint_velocity) * (1 + 1e-6) + 1e-9)
    assert np.all(np.diff(traj.t) > 0)


joint_offsets = st.lists(st.floats(-0.6, 0.6), min_size=6, max_size=6)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(offset=joint_offsets, scale=st.floats(0.1, 1.0))
def test_any_emitted_joint_move_respects_all_limits(offset, scale):
    p = planner(scale)
    goal = HOME + np.asarray(offset)
    try:
        traj = p.joint_move(HOME, goal)
    except (PlanningError, SafetyViolation):
        return  # refusing is allowed; emitting something unsafe is not
    assert_within_limits(traj, SETTINGS.safety)
    assert np.allclose(traj.q[-1], goal, atol=1e-7)
    assert np.allclose(traj.q[0], HOME)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    dx=st.floats(-0.15, 0.15),
    dy=st.floats(-0.15, 0.15),
    dz=st.floats(-0.2, 0.2),
    scale=st.floats(0.2, 1.0),
)
def test_any_emitted_linear_move_respects_limits_and_stays_on_the_line(dx, dy, dz, scale):
    p = planner(scale)
    T0 = KIN.fk(HOME)
    try:
        traj = p.linear_offset(HOME, np.array([dx, dy, dz]))
    except (PlanningError, SafetyViolation):
        return
    assert_within_limits(traj, SETTINGS.safety)
    pts = KIN.fk(traj.q)[:, :3, 3]
    a, b = T0[:3, 3], T0[:3, 3] + [dx, dy, dz]
    d = b - a
    if np.linalg.norm(d) > 1e-6:
        u = np.clip((pts - a) @ d / (d @ d), 0, 1)
        off_line = np.linalg.norm(pts - (a + u[:, None] * d), axis=1)
        assert off_line.max() < 2e-4  # 0.2 mm from the straight line
    assert np.allclose(pts[-1], b, atol=1e-6)
    R = KIN.fk(traj.q)[:, :3, :3]
    assert np.allclose(R, T0[:3, :3], atol=1e-5)  # orientation held


def test_speed_scale_slows_the_move():
    goal = HOME + np.array([0, 0, 0, 0, 0, 1.2])  # wrist 3 only: the TCP-speed limit is idle
    fast, slow = planner(1.0).joint_move(HOME, goal), planner(0.5).joint_move(HOME, goal)
    assert slow.duration > 1.5 * fast.duration


def test_tcp_speed_limit_is_enforced_by_replanning():
    limits = SETTINGS.safety.model_copy(update={"max_tcp_speed": 0.1})
    s = SETTINGS.model_copy(update={"safety": limits})
    p = s.planner(s.kinematics())
    traj = p.joint_move(HOME, HOME + np.array([1.0, 0.3, -0.3, 0, 0, 0]))
    pts = KIN.fk(traj.q)[:, :3, 3]
    speed = np.linalg.norm(np.diff(pts, axis=0), axis=1) / np.diff(traj.t)
    assert speed.max() <= 0.1 * (1 + 1e-6)


def test_violation_names_limit_time_and_value():
    t = np.linspace(0, 1, 11)
    q = np.tile(HOME, (11, 1))
    qd = np.zeros((11, 6))
    qd[7, 2] = 9.0
    traj = JointTrajectory(t, q, qd, np.zeros((11, 6)))
    with pytest.raises(SafetyViolation) as info:
        check_trajectory(traj, KIN, SETTINGS.safety)
    v = info.value
    assert v.limit == "joint velocity of joint 3" and v.t == pytest.approx(0.7) and v.value == 9.0
    assert "did not move" in str(v)


def test_keep_out_plane_rejects_a_dive_into_the_table():
    with pytest.raises(SafetyViolation, match="table keep-out plane"):
        planner().linear_offset(HOME, np.array([0.0, 0.0, -0.35]))


def test_unreachable_linear_target_is_a_planning_error():
    T = KIN.fk(HOME)
    T[:3, 3] = [1.5, 0.0, 0.3]
    with pytest.raises(PlanningError, match="reachable workspace"):
        planner().linear_move(HOME, T)


def test_stop_decelerates_within_limits():
    p = planner()
    traj = p.joint_move(HOME, HOME + 0.8)
    mid = len(traj.t) // 2
    stop = p.stop_from(traj.q[mid], traj.qd[mid], traj.qdd[mid])
    assert np.allclose(stop.qd[-1], 0, atol=1e-9)
    assert np.all(np.abs(stop.qdd) <= np.asarray(SETTINGS.safety.max_joint_acceleration) + 1e-6)


@settings(max_examples=20, deadline=None)
@given(targets=st.lists(joint_offsets, min_size=3, max_size=3))
def test_online_servo_stays_within_limits_while_the_target_jumps(targets):
    p = planner()
    servo = OnlineServo(p, HOME)
    prev_q, _prev_qd = HOME.copy(), np.zeros(6)
    v_max = p.v * (1 + 1e-6)
    a_max = p.a * (1 + 1e-6)
    for target in targets:
        for _ in range(150):
            q, qd, qdd = servo.step(HOME + np.asarray(target))
            assert np.all(np.abs(qd) <= v_max + 1e-9)
            assert np.all(np.abs(qdd) <= a_max + 1e-9)
            assert np.all(np.abs(q - prev_q) <= v_max * servo.dt + 1e-9)
            prev_q, _prev_qd = q, qd


def test_a_motion_starting_just_inside_the_keep_out_band_may_leave_it_not_go_deeper():
    floor = SETTINGS.safety.table_z + SETTINGS.safety.table_clearance
    T = KIN.fk(HOME)
    T[:3, 3] = [-0.5, 0.0, floor - 0.0005]  # settled half a millimetre below the floor
    q_low = KIN.ik_nearest(T, HOME)
    up = T.copy()
    up[2, 3] += 0.08
    planner().linear_move(q_low, up)  # backing out is allowed
    down = T.copy()
    down[2, 3] -= 0.01
    with pytest.raises(SafetyViolation, match="table keep-out plane"):
        planner().linear_move(q_low, down)


def _hanging_tool(length: float = 0.12, half: float = 0.02) -> np.ndarray:
    """Points of a bar held under the TCP, along the TCP's z (the approach, down here)."""
    g = np.linspace(-half, half, 3)
    z = np.linspace(0.0, length, 7)
    return np.array([[x, y, d] for x in g for y in g for d in z])


def _tcp_at(height: float) -> np.ndarray:
    T = KIN.fk(HOME)
    T[:3, 3] = [-0.5, 0.0, height]
    return T


def test_a_held_object_is_kept_out_of_the_table_where_the_fingers_alone_are_clear():
    """The TCP 15 cm up with a 12 cm bar hanging under it; a move 6 cm down keeps the TCP
    and finger tips well clear but takes the bar 3 cm into the table: refused with a
    payload, allowed without. A force-guarded descent planned past the surface
    (``into_contact``) may end there; a move that only backs out is always allowed."""
    T = _tcp_at(0.15)
    q = KIN.ik_nearest(T, HOME)
    down = T.copy()
    down[2, 3] -= 0.06
    assert KIN.fk(q)[:3, 2] @ np.array([0, 0, -1.0]) > 0.99  # the bar hangs straight down
    p = SETTINGS.planner(KIN)
    p.linear_move(q, down)  # nothing held: the TCP stays 9 cm up
    p.payload.hold("bar", _hanging_tool())
    with pytest.raises(SafetyViolation, match="held bar height") as info:
        p.linear_move(q, down)
    assert info.value.value < 0.0  # the bar's lowest point under the table
    p.linear_move(q, down, into_contact=True)  # guarded: stops at contact
    low_q = KIN.ik_nearest(down, q)
    up = down.copy()
    up[2, 3] += 0.04
    p.linear_move(low_q, up)  # starting in it, it may leave (not go deeper)
    p.payload.release()
    p.linear_move(q, down)


def test_a_guarded_descent_may_end_in_contact_but_not_dip_lower_on_the_way():
    """down and back up, checked as one motion into contact: the middle is lower than
    where it ends, so it is refused."""
    T = _tcp_at(0.15)
    q = KIN.ik_nearest(T, HOME)
    down = T.copy()
    down[2, 3] -= 0.06
    p = SETTINGS.planner(KIN)
    d = p.linear_move(q, down)
    t = np.concatenate([d.t, d.t[-1] + d.t[1:]])
    qs = np.concatenate([d.q, d.q[::-1][1:]])
    v = np.zeros_like(qs)
    there_and_back = JointTrajectory(t, qs, v, v, "linear")
    payload = type(p.payload)()
    payload.hold("bar", _hanging_tool(0.10))  # starts and ends 5 cm up, dips 1 cm under
    check_trajectory(there_and_back, KIN, SETTINGS.safety)
    with pytest.raises(SafetyViolation, match="held bar height"):
        check_trajectory(there_and_back, KIN, SETTINGS.safety, payload=payload, into_contact=True)


def test_the_payload_is_shared_by_scaled_planners_and_kept_as_its_hull():
    p = SETTINGS.planner(KIN)
    slow = p.scaled(0.3)
    assert slow.payload is p.payload and not p.payload
    rng = np.random.default_rng(0)
    cloud = rng.uniform(-0.05, 0.05, (500, 3))
    p.payload.hold("box", cloud)
    assert slow.payload and slow.payload.name == "box"
    hull = slow.payload.points_tcp
    assert len(hull) < 100  # the hull's vertices, not the cloud
    for d in rng.normal(size=(20, 3)):  # the lowest point in any pose is on the hull
        assert np.isclose(np.min(cloud @ d), np.min(hull @ d))
    p.payload.release()
    assert not slow.payload
