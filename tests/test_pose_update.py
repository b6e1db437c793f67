"""The host-side pose math of a tracker iteration: the chain rule written out against
autograd and finite differences, and Adam against torch.optim's."""

import numpy as np
import pytest
import torch

from pogs_bt.geometry import exp_so3
from pogs_bt.perception.tracking.pose_update import HostAdam, PoseFrame, object_motion, quat_exp
from pogs_bt.perception.tracking.se3 import rotmat_to_quat


def _random_poses(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    out = []
    for _ in range(n):
        T = np.eye(4)
        T[:3, :3] = exp_so3(rng.uniform(-2, 2, 3))
        T[:3, 3] = rng.uniform(-0.5, 0.5, 3)
        out.append(T)
    return out


def _loss(motion, A_R, A_t, A_q) -> float:
    """A fixed linear function of the motion: its gradient in (R, t, q) is (A_R, A_t, A_q)."""
    return float((A_R * motion.R).sum() + (A_t * motion.t).sum() + (A_q * motion.q).sum())


@pytest.mark.parametrize("scale", [0.0, 1e-5, 0.3, 2.5])
def test_gradient_matches_finite_differences(scale):
    rng = np.random.default_rng(1)
    G = 3
    frame = PoseFrame.of(_random_poses(rng, G), _random_poses(rng, G))
    w = rng.normal(size=(G, 3)) * scale
    v = rng.normal(size=(G, 3)) * 0.1
    A_R, A_t, A_q = rng.normal(size=(G, 3, 3)), rng.normal(size=(G, 3)), rng.normal(size=(G, 4))
    grad = object_motion(frame, w, v).backward(A_R, A_t, A_q)
    x = np.concatenate([w, v], 1)
    h = 1e-6
    numeric = np.zeros_like(x)
    for i in np.ndindex(x.shape):
        up, down = x.copy(), x.copy()
        up[i] += h
        down[i] -= h
        f_up = _loss(object_motion(frame, up[:, :3], up[:, 3:]), A_R, A_t, A_q)
        f_down = _loss(object_motion(frame, down[:, :3], down[:, 3:]), A_R, A_t, A_q)
        numeric[i] = (f_up - f_down) / (2 * h)
    np.testing.assert_allclose(grad, numeric, atol=1e-6)


def test_motion_takes_the_scan_pose_to_the_updated_pose():
    rng = np.random.default_rng(2)
    poses, scans = _random_poses(rng, 4), _random_poses(rng, 4)
    w, v = rng.normal(size=(4, 3)), rng.normal(size=(4, 3)) * 0.1
    m = object_motion(PoseFrame.of(poses, scans), w, v)
    for g in range(4):
        D = np.eye(4)
        D[:3, :3], D[:3, 3] = exp_so3(w[g]), v[g]
        X = poses[g] @ D @ np.linalg.inv(scans[g])
        np.testing.assert_allclose(m.R[g], X[:3, :3], atol=1e-12)
        np.testing.assert_allclose(m.t[g], X[:3, 3], atol=1e-12)
        q = rotmat_to_quat(X[:3, :3])
        assert abs(abs(float(q @ m.q[g])) - 1.0) < 1e-12  # the same rotation (up to sign)


def test_quat_exp_is_smooth_across_the_small_angle_switch():
    for theta in (0.9e-4, 1.1e-4):  # the series is used below theta^2 = 1e-8
        w = np.array([[theta, 0.0, 0.0]])
        q, J = quat_exp(w)
        np.testing.assert_allclose(q[0], [np.cos(theta / 2), np.sin(theta / 2), 0, 0], atol=1e-15)
        np.testing.assert_allclose(J[0, 1:], 0.5 * np.eye(3), atol=1e-8)


def test_host_adam_takes_torch_adams_steps():
    rng = np.random.default_rng(3)
    grads = rng.normal(size=(8, 3, 6))
    lr = np.repeat([0.02, 0.006], 3)
    gamma = 0.3 ** (1 / 7)
    x = np.zeros((3, 6))
    ours = HostAdam(x.shape, lr, gamma)
    w = torch.zeros(3, 3, dtype=torch.float64, requires_grad=True)
    v = torch.zeros(3, 3, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.Adam([{"params": [w], "lr": 0.02}, {"params": [v], "lr": 0.006}])
    sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma)
    for g in grads:
        ours.step(x, g)
        w.grad, v.grad = torch.tensor(g[:, :3]), torch.tensor(g[:, 3:])
        opt.step()
        sched.step()
        np.testing.assert_allclose(x, torch.cat([w, v], 1).detach().numpy(), atol=1e-12)
    assert np.abs(x).max() > 0.05  # it did move
