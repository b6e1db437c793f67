"""Motion planning speed: 1000 random point-to-point moves and 100 straight-line moves.

Prints medians, and as the baseline the bare ruckig ``calculate`` on the same
inputs, so the ratio shows what our planner adds (sampling at the controller
rate, the TCP-speed check and the full safety check of every sample).

    python bench/motion.py [--ptp 1000] [--linear 100] [--model ur5e]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from ruckig import InputParameter, Ruckig, Trajectory

from pogs_bt.motion.config import RobotSettings
from pogs_bt.motion.safety import SafetyViolation
from pogs_bt.motion.trajectory import OnlineServo, PlanningError


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--ptp", type=int, default=1000)
    parser.add_argument("--linear", type=int, default=100)
    parser.add_argument("--model", default="ur5e")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    settings = RobotSettings(model=args.model)
    kin = settings.kinematics()
    planner = settings.planner(kin)
    home = settings.pose("home")
    rng = np.random.default_rng(args.seed)

    raw_us, ptp_ms, samples, refused = [], [], [], 0
    for _ in range(args.ptp):
        goal = home + rng.uniform(-0.8, 0.8, 6)
        otg, inp, traj = Ruckig(6), InputParameter(6), Trajectory(6)
        inp.current_position, inp.target_position = list(home), list(goal)
        inp.max_velocity, inp.max_acceleration = list(planner.v), list(planner.a)
        inp.max_jerk = list(planner.j)
        t0 = time.perf_counter()
        otg.calculate(inp, traj)
        raw_us.append((time.perf_counter() - t0) * 1e6)
        t0 = time.perf_counter()
        try:
            out = planner.joint_move(home, goal)
            samples.append(len(out.t))
        except (PlanningError, SafetyViolation):
            refused += 1
        ptp_ms.append((time.perf_counter() - t0) * 1e3)

    lin_ms, lin_refused = [], 0
    for _ in range(args.linear):
        offset = rng.uniform([-0.15, -0.15, -0.2], [0.15, 0.15, 0.15])
        t0 = time.perf_counter()
        try:
            planner.linear_offset(home, offset)
        except (PlanningError, SafetyViolation):
            lin_refused += 1
        lin_ms.append((time.perf_counter() - t0) * 1e3)

    servo = OnlineServo(planner, home)
    step_us = []
    for i in range(5000):
        target = home + (0.3 if (i // 500) % 2 else -0.3)
        t0 = time.perf_counter()
        servo.step(target)
        step_us.append((time.perf_counter() - t0) * 1e6)

    ik_us = []
    for _ in range(1000):
        q = home + rng.uniform(-0.5, 0.5, 6)
        T = kin.fk(q)
        t0 = time.perf_counter()
        kin.ik(T, q)
        ik_us.append((time.perf_counter() - t0) * 1e6)

    med = statistics.median
    raw_ms = med(raw_us) / 1e3
    print(f"model {args.model}, controller {kin.model.controller_hz:.0f} Hz, seed {args.seed}")
    print(f"{'what':44s} {'median':>12s}")
    print(f"{'ruckig calculate, 6 DoF (baseline)':44s} {med(raw_us):9.1f} us")
    print(
        f"{'point-to-point plan, sampled + checked':44s} {med(ptp_ms):9.2f} ms"
        f"   ({med(samples):.0f} samples; {refused}/{args.ptp} refused by safety)"
    )
    print(f"{'  ratio to bare ruckig':44s} {med(ptp_ms) / raw_ms:9.0f} x")
    print(f"{'  per sample (one control period)':44s} {med(ptp_ms) / med(samples) * 1e3:9.2f} us")
    print(
        f"{'linear move plan (IK every 2 mm), checked':44s} {med(lin_ms):9.2f} ms"
        f"   ({lin_refused}/{args.linear} refused)"
    )
    print(f"{'online servo step (ruckig update)':44s} {med(step_us):9.1f} us")
    print(f"{'analytic IK, all solutions + verification':44s} {med(ik_us):9.1f} us")


if __name__ == "__main__":
    main()
