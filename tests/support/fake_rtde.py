"""A stand-in for ur-rtde's RTDEControlInterface + RTDEReceiveInterface, for driver tests.

Same method names and return types. It records every ``servoJ`` sample, and can be
told to misbehave the ways a real cell does: a protective or emergency stop, a change of
safety mode, a link that drops mid-stream, a watchdog that expires when the kicks stop,
a controller that answers ``False``. ``step_gate`` (a semaphore) makes the streaming
loop take exactly as many control cycles as a test releases, so a servo session is
repeatable.
"""

from __future__ import annotations

import threading
import time

import numpy as np

SAFETY_NORMAL, SAFETY_PROTECTIVE_STOP, SAFETY_SAFEGUARD_STOP = 1, 3, 5


class FakeRTDE:
    def __init__(self, q0):
        self.q = np.asarray(q0, float).copy()
        self.qd = np.zeros(6)
        self.connected = True
        self.protective = False
        self.estop = False
        self.safety_mode = SAFETY_NORMAL
        self.program_running = True
        self.calls: list[str] = []
        self.servo_targets: list[np.ndarray] = []
        self.watchdog = None
        self.kicks = 0
        self.last_kick: float | None = None
        self.reconnects = 0
        self.zeroed = 0
        # faults, by the number of servoJ samples sent before they happen
        self.protective_after: int | None = None
        self.estop_after: int | None = None
        self.safety_mode_after: tuple[int, int] | None = None  # (samples, mode)
        self.disconnect_after: int | None = None
        self.stall_at: int | None = None  # this servoJ call sleeps stall_s first
        self.stall_s = 0.0
        self.servoj_answer: bool | None = None  # what servoJ returns (ur-rtde: a bool)
        self.contact_after: int | None = None  # samples streamed before the TCP touches
        self.step_gate: threading.Semaphore | None = None
        self.cycles = 0

    # --- control ------------------------------------------------------------------------
    def isConnected(self):
        return self.connected

    def reconnect(self):
        self.reconnects += 1
        self.connected = True
        return True

    def isProgramRunning(self):
        return self.program_running

    def setWatchdog(self, hz):
        self.watchdog = hz
        self.calls.append("setWatchdog")

    def kickWatchdog(self):
        now = time.monotonic()
        self._check_watchdog(now)
        self.kicks += 1
        self.last_kick = now

    def _check_watchdog(self, now: float) -> None:
        """The controller stops the control script when the kicks come too late."""
        late = self.last_kick is not None and now - self.last_kick > 1 / (self.watchdog or 1e9)
        if self.watchdog and late:
            self.program_running = False

    def initPeriod(self):
        return time.perf_counter()

    def waitPeriod(self, t0):
        self.cycles += 1
        if self.step_gate is not None and not self.step_gate.acquire(timeout=10.0):
            raise RuntimeError("FakeRTDE: the test released no more cycles")

    def servoJ(self, q, v, a, dt, lookahead, gain):
        n = len(self.servo_targets)
        if self.stall_at is not None and n == self.stall_at:
            time.sleep(self.stall_s)
            self._check_watchdog(time.monotonic())
        if self.disconnect_after is not None and n >= self.disconnect_after:
            self.connected = False
            raise RuntimeError("RTDEControlInterface: not connected to the robot")
        if not self.program_running:
            raise RuntimeError("RTDE control script is not running!")
        self.qd = (np.asarray(q) - self.q) / dt
        self.q = np.asarray(q, float)
        self.servo_targets.append(self.q.copy())
        n += 1
        if self.protective_after is not None and n >= self.protective_after:
            self.protective = True
        if self.estop_after is not None and n >= self.estop_after:
            self.estop = True
        if self.safety_mode_after is not None and n >= self.safety_mode_after[0]:
            self.safety_mode = self.safety_mode_after[1]
        return self.servoj_answer

    def servoStop(self, a=10.0):
        self.calls.append("servoStop")
        self.qd[:] = 0
        return True

    def zeroFtSensor(self):
        self.zeroed += 1
        self.calls.append("zeroFtSensor")

    def getActualTCPForce(self):
        touching = self.contact_after is not None and len(self.servo_targets) >= self.contact_after
        return [0.0, 0.0, 25.0 if touching else 0.5, 0.0, 0.0, 0.0]

    def stopJ(self, a=2.0, asynchronous=False):
        self.calls.append("stopJ")
        self.qd[:] = 0
        return True

    def disconnect(self):
        self.connected = False

    # --- receive ------------------------------------------------------------------------
    def getActualQ(self):
        return list(self.q)

    def getActualQd(self):
        return list(self.qd)

    def getTimestamp(self):
        return time.monotonic()

    def isProtectiveStopped(self):
        return self.protective

    def isEmergencyStopped(self):
        return self.estop

    def getRobotMode(self):
        return 7

    def getSafetyMode(self):
        if self.protective:
            return SAFETY_PROTECTIVE_STOP
        return self.safety_mode
