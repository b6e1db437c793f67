"""Load a mission, make its world, build its tree, run it, write its records."""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pogs_bt import blackboard
from pogs_bt import world as worlds
from pogs_bt.errors import PogsError
from pogs_bt.executive import Executive, RunResult, TickObserver
from pogs_bt.mission import Mission, build, load
from pogs_bt.mission.sections import ExecutiveSettings
from pogs_bt.records import RunRecorder, default_run_dir
from pogs_bt.runtime import Runtime

log = logging.getLogger("pogs_bt")


class Interrupted(BaseException):
    """SIGINT or SIGTERM before the first tick (a run stops cleanly once ticking)."""

    def __init__(self, signum: int) -> None:
        self.signal = signal.Signals(signum).name
        super().__init__(f"interrupted by {self.signal} during start-up")


class SignalRouter:
    """Ctrl-C and SIGTERM for a whole run: before the executive exists they raise
    :class:`Interrupted` (the start-up stops, its records say so); once it exists they
    ask it to stop (the tree is halted, the records are written)."""

    def __init__(self) -> None:
        self.executive: Executive | None = None

    def __call__(self, signum: int, frame: Any) -> None:
        if self.executive is not None:
            if self.executive.stop_requested:  # a second signal: stop waiting, leave now
                raise KeyboardInterrupt
            self.executive.request_stop(f"interrupted by {signal.Signals(signum).name}")
            return
        raise Interrupted(signum)

    def attach(self, executive: Executive) -> None:
        """From now on a signal stops ``executive`` instead of the start-up."""
        self.executive = executive

    @contextmanager
    def installed(self) -> Iterator[SignalRouter]:
        """Route the signals here (main thread only) until the block ends."""
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = {sig: signal.signal(sig, self) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield self
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)


@dataclass
class Run:
    mission: Mission
    runtime: Runtime
    executive: Executive
    recorder: RunRecorder | None
    world: Any


def prepare(
    mission: Mission,
    run_dir: Path | None,
    observers: list[TickObserver] | None = None,
    on_ready: Callable[[Executive], None] | None = None,
) -> Run:
    """Everything up to the first tick: records, world, runtime, blackboard, tree.

    The mission and its tree are recorded first, so a start-up that fails or is
    interrupted (:class:`Interrupted`) still leaves a run directory that says so, and
    closes the world it made. ``on_ready`` is told the executive while a signal still
    ends the start-up (:meth:`SignalRouter.attach`), so no signal falls in between."""
    settings: ExecutiveSettings = mission.section("executive")
    recorder = RunRecorder(run_dir, mission, settings.snapshot_s) if run_dir is not None else None
    world = None
    try:
        world_settings = mission.section("world")
        backend = worlds.backend(world_settings.backend)
        assert backend is not None  # validated by the loader
        clock = world_settings.make_clock()
        world = backend.factory(world_settings.settings, mission, clock)
        runtime = Runtime(clock=clock, world=world, run_dir=run_dir, mission=mission)
        attach = getattr(world, "attach", None)  # a world's observers of the run (truth)
        if attach is not None:
            attach(runtime)
        if world_settings.record and run_dir is not None:
            from pogs_bt.devices.recording import Recorder

            Recorder(world, runtime, run_dir / "recording")
        blackboard.reset()
        for key, value in mission.blackboard.items():
            blackboard.write(blackboard.ROOT_SCOPE.resolve(str(key)), value)
        root = build(mission)
        executive = Executive(
            root=root,
            runtime=runtime,
            rate_hz=settings.rate_hz,
            max_duration_s=settings.max_duration_s,
            max_wall_s=settings.max_wall_s,
            max_ticks=settings.max_ticks,
            observers=list(observers or []),
            cancel_grace_s=settings.cancel_grace_s,
        )
        if recorder is not None:
            recorder.attach(runtime)
            executive.observers.insert(0, recorder)
        if on_ready is not None:
            on_ready(executive)
    except BaseException as exc:
        _close(world)
        if recorder is not None:
            cancelled = isinstance(exc, Interrupted | KeyboardInterrupt)
            why = str(exc) if isinstance(exc, Interrupted | PogsError) else repr(exc)
            recorder.abandon(
                why if cancelled else f"start-up failed: {why}",
                "cancelled" if cancelled else "failed",
            )
        raise
    return Run(mission, runtime, executive, recorder, world)


def _close(world: Any) -> None:
    close = getattr(world, "close", None)
    if callable(close):
        try:
            close()
        except Exception as exc:  # a world half set up must not hide why
            log.warning("closing the world failed: %s", exc)


def execute(run: Run, context: AbstractContextManager[Any] | None = None) -> tuple[RunResult, dict]:
    """Run to the end (inside ``context``, e.g. a live view), close the world, write records.

    A run that does not come back with a result (a second Ctrl-C during the wait for a
    compute job, an error outside the tree) still has its records closed, as cancelled
    or failed, before the exception goes on."""
    result: RunResult | None = None
    try:
        with context or nullcontext():
            result = run.executive.run()
    except BaseException as exc:
        if run.recorder is not None:
            cancelled = isinstance(exc, KeyboardInterrupt | Interrupted)
            run.recorder.end_early(
                run.executive,
                "interrupted again while stopping" if cancelled else f"the run broke: {exc!r}",
                "cancelled" if cancelled else "failed",
            )
        raise
    finally:
        for fin in run.runtime.finalizers:
            try:
                fin()
            except Exception as exc:  # a failed plot must not hide the run's records
                run.runtime.metrics.setdefault("finalizer_errors", []).append(repr(exc))
        collisions = getattr(run.world, "collision_report", None)
        if callable(collisions):
            run.runtime.metrics["simulator"] = collisions()
        _close(run.world)
    assert result is not None
    metrics = run.recorder.finish(run.executive, result) if run.recorder is not None else {}
    return result, metrics


def run_mission(
    path: str | Path,
    overrides: list[str] | None = None,
    out: Path | None = None,
    observers: list[TickObserver] | None = None,
    record: bool = True,
    plugin_modules: tuple[str, ...] | list[str] = (),
    trust_paths: bool = False,
) -> tuple[RunResult, Run]:
    """Load, prepare and execute a mission file in one call (tests, scripts)."""
    mission = load(path, overrides, plugin_modules=plugin_modules, trust_paths=trust_paths)
    run_dir = (out or default_run_dir(mission)) if record else None
    run = prepare(mission, run_dir, observers)
    result, _ = execute(run)
    return result, run
