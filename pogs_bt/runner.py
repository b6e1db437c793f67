"""Load a mission, make its world, build its tree, run it, write its records."""

from __future__ import annotations

import logging
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pogs_bt import blackboard
from pogs_bt import world as worlds
from pogs_bt.executive import Executive, RunResult, TickObserver
from pogs_bt.mission import Mission, build, load
from pogs_bt.mission.sections import ExecutiveSettings
from pogs_bt.records import RunRecorder, default_run_dir
from pogs_bt.runtime import Runtime

log = logging.getLogger("pogs_bt")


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
) -> Run:
    """Everything up to the first tick: world, runtime, blackboard, tree, recorder."""
    world_settings = mission.section("world")
    backend = worlds.backend(world_settings.backend)
    assert backend is not None  # validated by the loader
    clock = world_settings.make_clock()
    world = backend.factory(world_settings.settings, mission, clock)
    runtime = Runtime(clock=clock, world=world, run_dir=run_dir, mission=mission)
    blackboard.reset()
    for key, value in mission.blackboard.items():
        blackboard.write(blackboard.ROOT_SCOPE.resolve(str(key)), value)
    root = build(mission)
    settings: ExecutiveSettings = mission.section("executive")
    executive = Executive(
        root=root,
        runtime=runtime,
        rate_hz=settings.rate_hz,
        max_duration_s=settings.max_duration_s,
        max_ticks=settings.max_ticks,
        observers=list(observers or []),
        cancel_grace_s=settings.cancel_grace_s,
    )
    recorder = None
    if run_dir is not None:
        recorder = RunRecorder(run_dir, mission, runtime)
        executive.observers.insert(0, recorder)
    return Run(mission, runtime, executive, recorder, world)


def execute(run: Run, context: AbstractContextManager[Any] | None = None) -> tuple[RunResult, dict]:
    """Run to the end (inside ``context``, e.g. a live view), close the world, write records."""
    try:
        with context or nullcontext():
            result = run.executive.run()
    finally:
        for fin in run.runtime.finalizers:
            try:
                fin()
            except Exception as exc:  # a failed plot must not hide the run's records
                run.runtime.metrics.setdefault("finalizer_errors", []).append(repr(exc))
        collisions = getattr(run.world, "collision_report", None)
        if callable(collisions):
            run.runtime.metrics["simulator"] = collisions()
        close = getattr(run.world, "close", None)
        if callable(close):
            close()
    metrics = run.recorder.finish(run.executive, result) if run.recorder is not None else {}
    return result, metrics


def run_mission(
    path: str | Path,
    overrides: list[str] | None = None,
    out: Path | None = None,
    observers: list[TickObserver] | None = None,
    record: bool = True,
) -> tuple[RunResult, Run]:
    """Load, prepare and execute a mission file in one call (tests, scripts)."""
    mission = load(path, overrides)
    run_dir = (out or default_run_dir(mission)) if record else None
    run = prepare(mission, run_dir, observers)
    result, _ = execute(run)
    return result, run
