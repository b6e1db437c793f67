"""The one clock a run reads time from.

Real hardware runs on :class:`WallClock`. Simulation runs on :class:`SimClock`:
time only moves when the executive advances it, and everything that lives in
simulated time (the arm integrating a trajectory, the scripted human, cameras
producing frames) is stepped by the clock, so a slow machine produces exactly the
same run as a fast one.
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable

Stepper = Callable[[float, float], None]
"""Called as ``stepper(t_from, t_to)`` whenever simulated time advances, seconds."""


class Clock(ABC):
    """Monotonic time in seconds since the start of the run."""

    simulated: bool = False

    @abstractmethod
    def now(self) -> float: ...

    @abstractmethod
    def wait_until(self, t: float, interrupt: threading.Event) -> None:
        """Return once time ``t`` is reached, or at once when ``interrupt`` is set."""


class WallClock(Clock):
    """Real time from ``time.monotonic``, zero at construction."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0

    def wait_until(self, t: float, interrupt: threading.Event) -> None:
        delay = t - self.now()
        if delay > 0:
            interrupt.wait(delay)


class SimClock(Clock):
    """Simulated time, advanced in fixed sub-steps so steppers integrate stably.

    ``max_step`` bounds the sub-step length (s): a stepper never sees a jump
    longer than that, whatever the executive's tick period.
    """

    simulated = True

    def __init__(self, max_step: float = 0.002) -> None:
        if max_step <= 0:
            raise ValueError("max_step must be positive")
        self._t = 0.0
        self.max_step = max_step
        self._steppers: list[Stepper] = []
        self._lock = threading.RLock()

    def now(self) -> float:
        return self._t

    def add_stepper(self, stepper: Stepper) -> None:
        with self._lock:
            self._steppers.append(stepper)

    def remove_stepper(self, stepper: Stepper) -> None:
        with self._lock:
            if stepper in self._steppers:
                self._steppers.remove(stepper)

    def advance_to(self, t: float) -> None:
        """Move time forward to ``t`` (never backward), running every stepper on the way."""
        with self._lock:
            while self._t < t - 1e-12:
                t_next = min(t, self._t + self.max_step)
                for stepper in list(self._steppers):
                    stepper(self._t, t_next)
                self._t = t_next

    def advance(self, dt: float) -> None:
        self.advance_to(self._t + dt)

    def wait_until(self, t: float, interrupt: threading.Event) -> None:
        if not interrupt.is_set():
            self.advance_to(t)
