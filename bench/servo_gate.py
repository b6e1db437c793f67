"""What the safety gate costs a servo cycle: the bare online ruckig step (as servoing was
before the gate) against the step with its TCP-speed governor and the gate's per-sample
check, side by side.

    python bench/servo_gate.py [--cycles 5000] [--rounds 3]

Both loops follow the same random targets near home (a new one every 0.4 s) on one
thread; the budget is the controller's period, 2 ms at 500 Hz.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pogs_bt.motion.config import RobotSettings
from pogs_bt.motion.trajectory import OnlineServo


def targets(home: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return home + rng.uniform(-0.3, 0.3, (n, 6))


def run(cycles: int, checked: bool) -> tuple[float, int]:
    """Seconds per cycle, and how many samples the gate refused."""
    settings = RobotSettings()
    planner = settings.planner()
    home = settings.pose("home")
    servo = OnlineServo(planner, home)
    if not checked:  # the bare ruckig step, as before the gate: no TCP-speed governor
        servo.speed_scale_for = lambda q, target: 1.0  # type: ignore[method-assign]
        servo._brake_if_fast = lambda v_max: v_max  # type: ignore[method-assign]
    goals = targets(home, cycles // 200 + 1)
    q_sent = home.copy()
    refused = 0
    t0 = time.perf_counter()
    for i in range(cycles):
        q, qd, qdd = servo.step(goals[i // 200])
        if checked:
            try:
                planner.gate.check_servo_step(q_sent, q, qd, qdd, servo.dt)
            except Exception:
                refused += 1
        q_sent = q
    return (time.perf_counter() - t0) / cycles, refused


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycles", type=int, default=5000)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    bare, gated = [], []
    for _ in range(args.rounds):  # interleaved, so a load change hits both alike
        bare.append(run(args.cycles, False)[0])
        t, refused = run(args.cycles, True)
        gated.append(t)
    b, g = min(bare), min(gated)
    print(f"servo cycle, the bare ruckig step   {b * 1e6:8.1f} us")
    print(f"servo cycle, governor + safety gate {g * 1e6:8.1f} us  ({g / b:.2f}x)")
    print(f"the added cost, of the 2 ms period  {(g - b) / 2e-3 * 100:8.1f} %")
    print(f"samples refused on these targets    {refused}")


if __name__ == "__main__":
    main()
