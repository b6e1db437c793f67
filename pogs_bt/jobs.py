"""Jobs: the slow work behind long-running behaviours.

A behaviour's tick must never block, so anything slower than a few milliseconds
(training, a trajectory, a scan) is a :class:`Job`: started once, polled every
tick, cancelled when the behaviour is halted. Two kinds cover the project:

* :class:`ThreadJob` runs a function on a worker thread (CPU/GPU compute). It is a
  *compute* job: in simulation the executive holds simulated time still while one
  runs, so how long the machine takes never changes what the world does meanwhile.
* :class:`SteppedJob` advances with the clock (a trajectory integrating on the sim
  clock, a wait); it costs no wall time at all in simulation.
"""

from __future__ import annotations

import enum
import threading
import time
import traceback
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any


class JobState(enum.Enum):
    PENDING = "pending"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"

    @property
    def done(self) -> bool:
        return self in (JobState.SUCCEEDED, JobState.FAILED, JobState.CANCELLED)


class JobFailed(Exception):
    """Raised inside a job for an expected failure (the action did not succeed).

    It ends the behaviour with FAILURE and the message as feedback. Any other
    exception is a bug and halts the run naming the node.
    """


class JobCancelled(Exception):
    """Raised inside a job by :meth:`JobContext.check_cancelled` to unwind promptly."""


class Job(ABC):
    """A unit of slow work with progress, a result and cancellation."""

    compute: bool = False

    def __init__(self, name: str) -> None:
        self.name = name
        self.state = JobState.PENDING
        self.progress: float | None = None
        self.message = ""
        self.result: Any = None
        self.error: BaseException | None = None
        self.error_trace = ""

    @abstractmethod
    def start(self) -> None: ...

    @abstractmethod
    def cancel(self) -> None:
        """Ask the job to stop; it must reach a done state promptly."""

    def poll(self) -> JobState:
        return self.state


class JobContext:
    """What a thread job's function gets: cancellation checks and progress reports."""

    def __init__(self, job: ThreadJob) -> None:
        self._job = job

    @property
    def cancelled(self) -> bool:
        return self._job._cancel.is_set()

    def check_cancelled(self) -> None:
        if self._job._cancel.is_set():
            raise JobCancelled()

    def report(self, progress: float | None = None, message: str | None = None) -> None:
        """Progress in [0, 1] and a short human sentence; both optional."""
        if progress is not None:
            self._job.progress = max(0.0, min(1.0, float(progress)))
        if message is not None:
            self._job.message = message


class ThreadJob(Job):
    """Runs ``fn(ctx)`` on a daemon thread; its return value becomes the result."""

    compute = True

    def __init__(self, name: str, fn: Callable[[JobContext], Any]) -> None:
        super().__init__(name)
        self._fn = fn
        self._cancel = threading.Event()
        self._thread: threading.Thread | None = None
        self.finished = threading.Event()

    def start(self) -> None:
        self.state = JobState.RUNNING
        self._thread = threading.Thread(target=self._run, name=f"job:{self.name}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            self.result = self._fn(JobContext(self))
            self.state = JobState.CANCELLED if self._cancel.is_set() else JobState.SUCCEEDED
        except JobCancelled:
            self.state = JobState.CANCELLED
        except JobFailed as exc:
            self.error = exc
            self.message = str(exc)
            self.state = JobState.FAILED
        except BaseException as exc:
            self.error = exc
            self.error_trace = traceback.format_exc()
            self.message = f"{type(exc).__name__}: {exc}"
            self.state = JobState.FAILED
        finally:
            self.finished.set()

    def cancel(self) -> None:
        self._cancel.set()
        if self.state is JobState.PENDING:
            self.state = JobState.CANCELLED
            self.finished.set()

    def join(self, timeout: float | None = None) -> bool:
        return self.finished.wait(timeout)


class SteppedJob(Job):
    """A job advanced by the clock: :meth:`step` is called with the current time.

    Subclasses implement :meth:`step` returning True when finished. The owning
    behaviour calls :meth:`poll_at` each tick, so it advances exactly with the
    run's clock, simulated or wall.
    """

    def start(self) -> None:
        self.state = JobState.RUNNING

    @abstractmethod
    def step(self, now: float) -> bool: ...

    def poll_at(self, now: float) -> JobState:
        if self.state is JobState.RUNNING:
            try:
                if self.step(now):
                    self.state = JobState.SUCCEEDED
            except JobFailed as exc:
                self.error = exc
                self.message = str(exc)
                self.state = JobState.FAILED
        return self.state

    def cancel(self) -> None:
        if not self.state.done:
            self.state = JobState.CANCELLED


class JobTracker:
    """Keeps the live jobs of a run, so the executive can hold sim time and cancel on exit."""

    def __init__(self) -> None:
        self._jobs: list[Job] = []
        self._lock = threading.Lock()

    def add(self, job: Job) -> None:
        with self._lock:
            self._jobs = [j for j in self._jobs if not j.state.done]
            self._jobs.append(job)

    def compute_running(self) -> list[ThreadJob]:
        with self._lock:
            return [j for j in self._jobs if j.compute and not j.state.done]  # type: ignore[misc]

    def wait_compute(self, timeout: float) -> None:
        """Block up to ``timeout`` s for any running compute job to finish."""
        running = self.compute_running()
        if running:
            running[0].join(timeout)

    def cancel_all(self, join_timeout: float = 2.0) -> list[ThreadJob]:
        """Cancel every job and wait up to ``join_timeout`` s in all for the thread jobs
        to reach a cancellation check; the thread jobs still running are returned."""
        with self._lock:
            jobs = list(self._jobs)
        for job in jobs:
            if not job.state.done:
                job.cancel()
        threads = [j for j in jobs if isinstance(j, ThreadJob)]
        deadline = time.monotonic() + join_timeout
        for job in threads:
            job.join(max(0.0, deadline - time.monotonic()))
        return [j for j in threads if not j.finished.is_set()]
