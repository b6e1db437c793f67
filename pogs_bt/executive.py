"""The executive: ticks a tree at a fixed rate on one clock, halts cleanly, records.

Rules it enforces (docs/design.md):
* a fixed tick rate on the run's clock; in simulation, time advances by one period
  per tick, except while a compute job runs, when simulated time holds still (so
  a slow machine changes nothing that happens in the world);
* Ctrl-C / SIGTERM halt every running behaviour (their cancel paths run), the
  records are written and the run ends CANCELLED (exit 130);
* an exception in a behaviour is reported with the node's path, the tree is
  halted and the run ends FAILED;
* exit 0 when the root succeeds, 1 when it fails.
"""

from __future__ import annotations

import enum
import logging
import signal
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any

import py_trees
from py_trees.common import Status

from pogs_bt.clock import SimClock
from pogs_bt.errors import PogsError
from pogs_bt.jobs import ThreadJob
from pogs_bt.runtime import Runtime

log = logging.getLogger("pogs_bt.executive")


class Outcome(enum.Enum):
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"

    @property
    def exit_code(self) -> int:
        return {Outcome.SUCCEEDED: 0, Outcome.FAILED: 1, Outcome.CANCELLED: 130}[self]


@dataclass
class RunResult:
    outcome: Outcome
    message: str
    ticks: int
    sim_time_s: float
    wall_time_s: float
    failed_node: str = ""

    @property
    def exit_code(self) -> int:
        return self.outcome.exit_code


@dataclass
class StatusChange:
    t: float
    tick: int
    path: str
    old: str
    new: str
    feedback: str


TickObserver = Callable[["Executive", list[StatusChange]], None]


@dataclass
class NodeStats:
    ticks: int = 0
    running_s: float = 0.0
    successes: int = 0
    failures: int = 0
    halts: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {
            "ticks": self.ticks,
            "running_s": round(self.running_s, 6),
            "successes": self.successes,
            "failures": self.failures,
            "halts": self.halts,
        }


class _VisitRecorder(py_trees.visitors.VisitorBase):
    """Collects which nodes were ticked this tick (for per-node tick counts)."""

    def __init__(self) -> None:
        super().__init__(full=False)
        self.visited: set[Any] = set()

    def initialise(self) -> None:
        self.visited = set()

    def run(self, behaviour: py_trees.behaviour.Behaviour) -> None:
        self.visited.add(behaviour.id)


@dataclass
class Executive:
    """Runs one tree against one runtime."""

    root: py_trees.behaviour.Behaviour
    runtime: Runtime
    rate_hz: float = 20.0
    max_duration_s: float | None = None  # mission clock, s
    max_ticks: int | None = None
    max_wall_s: float | None = None  # wall clock, s, whatever the mission clock
    observers: list[TickObserver] = field(default_factory=list)
    # how long a stopped run waits for its compute jobs before saying it is waiting
    cancel_grace_s: float = 30.0

    def __post_init__(self) -> None:
        self.tree = py_trees.trees.BehaviourTree(self.root)
        self._visits = _VisitRecorder()
        self.tree.visitors.append(self._visits)
        self._stop = threading.Event()
        self._stop_reason = ""
        self.nodes = list(self.root.iterate())
        self._last_status: dict[Any, Status] = {n.id: n.status for n in self.nodes}
        self.stats: dict[str, NodeStats] = {self.path_of(n): NodeStats() for n in self.nodes}
        self.tick_count = 0
        self._last_t = 0.0

    @staticmethod
    def path_of(node: py_trees.behaviour.Behaviour) -> str:
        return getattr(node, "pogs_path", node.name)

    # -- control -------------------------------------------------------------------
    @property
    def stop_requested(self) -> bool:
        return self._stop.is_set()

    def request_stop(self, reason: str = "stop requested") -> None:
        """Thread- and signal-safe: the loop halts the tree before the next tick."""
        self._stop_reason = reason
        self._stop.set()

    def setup(self) -> None:
        self.tree.setup(runtime=self.runtime)

    def run(self, handle_signals: bool = True) -> RunResult:
        wall_start = time.monotonic()
        previous: dict[int, Any] = {}
        if handle_signals and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                previous[sig] = signal.signal(sig, self._on_signal)
        try:
            self.setup()
            result = self._loop()
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            # a compute job (a search, a training step) checks for cancellation between
            # steps of seconds; a thread still in native code when the interpreter exits
            # aborts the process ("terminate called without an active exception", seen)
            left = self.runtime.jobs.cancel_all(join_timeout=self.cancel_grace_s)
            if left:
                self._wait_for(left)
        result.wall_time_s = time.monotonic() - wall_start
        log.info("run %s after %d ticks: %s", result.outcome.value, result.ticks, result.message)
        return result

    @staticmethod
    def _wait_for(jobs: list[ThreadJob]) -> None:
        """Wait for cancelled compute jobs that have not yet reached a cancellation check,
        saying so: a job left running when the run returns is aborted with the
        interpreter, mid-write. The signal handlers are the caller's again, so a second
        Ctrl-C stops the wait."""
        names = ", ".join(f"'{j.name}'" for j in jobs)
        log.warning("waiting for %s to stop (it checks between steps; Ctrl-C again: leave)", names)
        for job in jobs:
            job.join()  # a signal still interrupts the wait

    def _on_signal(self, signum: int, frame: Any) -> None:
        self.request_stop(f"interrupted by {signal.Signals(signum).name}")

    def _loop(self) -> RunResult:
        clock = self.runtime.clock
        period = 1.0 / self.rate_hz
        next_t = clock.now()
        self._last_t = clock.now()
        wall_start = time.monotonic()
        while True:
            if self._stop.is_set():
                self._halt()
                return self._result(Outcome.CANCELLED, self._stop_reason)
            try:
                for ticker in list(self.runtime.tickers):
                    ticker(clock.now())
                self.tree.tick()
            except Exception as exc:
                node = _raising_node(exc.__traceback__)
                path = self.path_of(node) if node is not None else self.path_of(self.root)
                detail = str(exc) if isinstance(exc, PogsError) else f"{type(exc).__name__}: {exc}"
                if not isinstance(exc, PogsError):
                    log.debug("traceback:\n%s", traceback.format_exc())
                self._after_tick()
                self._halt()
                message = detail if detail.startswith(path) else f"{path}: {detail}"
                return self._result(Outcome.FAILED, message, failed_node=path)
            self._after_tick()
            status = self.root.status
            if status == Status.SUCCESS:
                return self._result(Outcome.SUCCEEDED, "root succeeded")
            if status == Status.FAILURE:
                tip = _deepest_failure(self.root)
                why = f"{self.path_of(tip)}: {tip.feedback_message}" if tip is not None else ""
                return self._result(
                    Outcome.FAILED, f"root failed ({why})" if why else "root failed"
                )
            if self.max_ticks is not None and self.tick_count >= self.max_ticks:
                self._halt()
                return self._result(Outcome.FAILED, f"stopped after max_ticks={self.max_ticks}")
            if self.max_duration_s is not None and clock.now() >= self.max_duration_s - 1e-9:
                self._halt()
                return self._result(
                    Outcome.FAILED, f"stopped after max_duration_s={self.max_duration_s:g} s"
                )
            if self.max_wall_s is not None and time.monotonic() - wall_start >= self.max_wall_s:
                self._halt()
                return self._result(
                    Outcome.FAILED, f"stopped after max_wall_s={self.max_wall_s:g} s of wall time"
                )
            if isinstance(clock, SimClock) and self.runtime.jobs.compute_running():
                # Lockstep: simulated time waits for compute; poll it at a modest wall rate.
                self.runtime.jobs.wait_compute(min(period, 0.05))
                continue
            next_t += period
            if self.max_duration_s is not None:  # never wait past the end of the run
                next_t = min(next_t, self.max_duration_s)
            clock.wait_until(next_t, self._stop)

    def _halt(self) -> None:
        self.root.stop(Status.INVALID)
        self._after_tick(halting=True)

    def _after_tick(self, halting: bool = False) -> None:
        now = self.runtime.clock.now()
        dt = now - self._last_t
        self._last_t = now
        if not halting:
            self.tick_count += 1
        changes: list[StatusChange] = []
        for node in self.nodes:
            path = self.path_of(node)
            stats = self.stats[path]
            old = self._last_status[node.id]
            new = node.status
            if old == Status.RUNNING:
                stats.running_s += dt
            if not halting and node.id in self._visits.visited:
                stats.ticks += 1
                # Each visit that ends terminal completes one activation, even if the
                # status equals last tick's (a retried step failing twice in a row).
                if new == Status.SUCCESS:
                    stats.successes += 1
                elif new == Status.FAILURE:
                    stats.failures += 1
            if new == Status.INVALID and old == Status.RUNNING:
                stats.halts += 1
            if new != old:
                changes.append(
                    StatusChange(
                        now, self.tick_count, path, old.value, new.value, node.feedback_message
                    )
                )
                self._last_status[node.id] = new
        if halting:
            self._visits.visited = set()
        for observer in self.observers:
            observer(self, changes)

    def _result(self, outcome: Outcome, message: str, failed_node: str = "") -> RunResult:
        return RunResult(
            outcome=outcome,
            message=message,
            ticks=self.tick_count,
            sim_time_s=self.runtime.clock.now(),
            wall_time_s=0.0,
            failed_node=failed_node,
        )


def _raising_node(tb: TracebackType | None) -> py_trees.behaviour.Behaviour | None:
    """The innermost behaviour whose method was on the stack when the exception was raised."""
    found = None
    while tb is not None:
        candidate = tb.tb_frame.f_locals.get("self")
        if isinstance(candidate, py_trees.behaviour.Behaviour):
            found = candidate
        tb = tb.tb_next
    return found


def _deepest_failure(root: py_trees.behaviour.Behaviour) -> py_trees.behaviour.Behaviour | None:
    """The deepest node that failed with a message: the most useful 'why' for a failed run."""
    best = None
    for node in root.iterate():
        if node.status == Status.FAILURE and node.feedback_message:
            best = node
    return best
