"""What touch refuted: a pose narrowly, a place wholly, each for a while."""

from __future__ import annotations

import math

import numpy as np

from pogs_bt.geometry import rot_z
from pogs_bt.perception.tracking.refutations import Refutations


def pose(x: float, y: float, yaw_deg: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rot_z(math.radians(yaw_deg))
    T[:3, 3] = [x, y, 0.8]
    return T


def test_a_refuted_pose_bans_its_yaw_there_and_a_refuted_place_every_yaw():
    r = Refutations(valid_s=10.0)
    r.add("iron", pose(0.5, 0.1, 170.0), t=0.0, radius=0.05, yaw_deg=8.0)
    assert not r.refutes("iron", pose(0.52, 0.1, -176.0), 1.0)  # 14 deg, across +-180
    r.add("iron", pose(0.2, 0.1, 178.0), t=0.0, radius=0.05, yaw_deg=8.0)
    assert r.refutes("iron", pose(0.2, 0.1, -178.0), 1.0)  # 4 deg, across +-180
    assert not r.refutes("iron", pose(0.52, 0.1, 150.0), 1.0)  # 20 deg turned: open
    assert r.refutes("iron", pose(0.52, 0.1, 175.0), 1.0)
    assert not r.refutes("iron", pose(0.56, 0.1, 170.0), 1.0)  # outside the radius
    assert not r.refutes("shoe", pose(0.5, 0.1, 170.0), 1.0)  # per object
    r.add("iron", np.array([0.9, 0.0, 0.8]), t=2.0, radius=0.05, yaw_deg=8.0)
    assert all(r.refutes("iron", pose(0.9, 0.02, yaw), 3.0) for yaw in range(-180, 180, 30))


def test_refutations_expire_and_doubt_lasts_as_long():
    r = Refutations(valid_s=10.0)
    assert not r.doubted("iron", 0.0)
    r.add("iron", pose(0.5, 0.1, 0.0), t=5.0, radius=0.05, yaw_deg=8.0)
    assert r.doubted("iron", 15.0) and r.refutes("iron", pose(0.5, 0.1, 0.0), 15.0)
    assert not r.doubted("iron", 15.1) and not r.refutes("iron", pose(0.5, 0.1, 0.0), 15.1)
