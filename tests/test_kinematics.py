"""UR forward/inverse kinematics: exactness, limits, singularities, nearest selection."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pogs_bt.motion.config import RobotSettings
from pogs_bt.motion.kinematics import UnreachableError, URKinematics, pose_error

MODELS = ["ur5", "ur5e", "ur10e"]


def _tcp_kin(name: str) -> URKinematics:
    T = np.eye(4)
    T[:3, 3] = [0.01, -0.02, 0.155]
    return URKinematics.named(name, T_flange_tcp=T)


@pytest.mark.parametrize("name", MODELS)
def test_fk_of_ik_equals_pose_over_thousands_of_random_poses(name):
    kin = _tcp_kin(name)
    rng = np.random.default_rng(1)
    worst_t = worst_r = 0.0
    for _ in range(1500):
        q = rng.uniform(kin.joint_min, kin.joint_max)
        q[2] = rng.uniform(-math.pi, math.pi)
        T = kin.fk(q)
        sols = kin.ik(T, q)
        assert len(sols) >= 1
        for s in sols:
            dt, dr = pose_error(kin.fk(s), T)
            worst_t, worst_r = max(worst_t, dt), max(worst_r, dr)
            assert kin.within_limits(s)
        # the nearest solution is the configuration the pose came from
        assert np.max(np.abs(sols[0] - q)) < 1e-6
    assert worst_t < 1e-9 and worst_r < 1e-9


def test_up_to_eight_distinct_solutions():
    kin = URKinematics.named("ur5e")
    q = np.array([0.3, -1.2, 1.1, -0.5, 0.7, 0.2])
    sols = kin.ik(kin.fk(q), q)
    assert len(sols) == 8
    assert len({tuple(np.round(s, 6)) for s in sols}) == 8


def test_wrist_singularity_gives_finite_solutions():
    kin = URKinematics.named("ur5e")
    q = np.array([0.2, -1.3, 1.4, -0.3, 0.0, 0.4])  # q5 = 0: wrist singular
    sols = kin.ik(kin.fk(q), q)
    assert len(sols) > 0 and np.all(np.isfinite(sols))
    for s in sols:
        assert pose_error(kin.fk(s), kin.fk(q))[0] < 1e-9


def test_shoulder_singularity_and_out_of_reach_do_not_nan():
    kin = URKinematics.named("ur5e")
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.5]  # wrist centre on the base axis
    sols = kin.ik(T)
    assert np.all(np.isfinite(sols))
    far = np.eye(4)
    far[:3, 3] = [2.0, 0.0, 0.3]
    assert len(kin.ik(far)) == 0
    with pytest.raises(UnreachableError, match="no IK solution"):
        kin.ik_nearest(far, np.zeros(6))


def test_solutions_respect_tighter_limits():
    kin = URKinematics.named(
        "ur5e", joint_min=np.full(6, -1.0) * math.pi, joint_max=np.full(6, 1.0) * math.pi
    )
    kin.joint_min[1], kin.joint_max[1] = -math.pi, 0.0  # shoulder up only
    q = np.array([0.3, -1.2, 1.1, -0.5, 0.7, 0.2])
    sols = kin.ik(kin.fk(q), q)
    assert len(sols) >= 1
    assert np.all(sols[:, 1] <= 0.0)


def test_camera_mount_composes_with_flange():
    T_fc = np.eye(4)
    T_fc[:3, 3] = [0.0, -0.08, 0.03]
    kin = URKinematics.named("ur5e", T_flange_camera=T_fc)
    q = np.array([0.1, -1.5, 1.2, -1.0, -1.57, 0.3])
    assert np.allclose(kin.fk_camera(q), kin.fk_flange(q) @ T_fc)
    assert np.allclose(kin.fk(np.stack([q, q]))[1], kin.fk(q))


def test_tcp_lever_arms_are_the_jacobians_column_norms_and_bound_the_tcp_speed():
    kin = RobotSettings().kinematics()
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = rng.uniform(-3, 3, 6)
        arms = kin.tcp_lever_arms(q)
        h = 1e-6
        J = np.stack(
            [(kin.fk(q + h * np.eye(6)[i])[:3, 3] - kin.fk(q)[:3, 3]) / h for i in range(6)]
        )
        assert np.allclose(arms, np.linalg.norm(J, axis=1), atol=1e-5)
        qd = rng.uniform(-1, 1, 6)
        assert np.linalg.norm(J.T @ qd) <= arms @ np.abs(qd) + 1e-6
