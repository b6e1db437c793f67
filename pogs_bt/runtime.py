"""What a running mission hands every behaviour: clock, world, jobs, events, metrics.

Behaviours receive it through py_trees ``setup(runtime=...)``; nothing here is
global, so two runs in one process (tests) never share state.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pogs_bt import strict_json
from pogs_bt.belief import Belief
from pogs_bt.clock import Clock, SimClock
from pogs_bt.jobs import JobTracker
from pogs_bt.paths import PathPolicy

log = logging.getLogger("pogs_bt")


# An observer of the domain events: called with each event (before it is recorded) and
# the in-process objects its emitter attached (poses as arrays, the scene model), it
# returns fields to add to the event, or None. The simulator's ground truth is one
# (``pogs_bt.sim.observer``): what the robot believed is recorded by the behaviours, the
# true errors by the observer, and nothing the robot decides on comes from it.
Observer = Callable[[dict[str, Any], Mapping[str, Any]], Mapping[str, Any] | None]


class EventLog:
    """Domain events (``grasped``, ``tracking_refuted`` ...) as JSON lines.

    Kept in memory for metrics and tests, and appended to ``events.jsonl`` when a
    run directory is open. Observers see every event first and may add fields to it;
    an event emitted with ``record=False`` (a tracking step, a servo sample) goes to the
    observers only.
    """

    def __init__(self, clock: Clock) -> None:
        self._clock = clock
        self.events: list[dict[str, Any]] = []
        self.observers: list[Observer] = []
        self._file = None
        self._lock = threading.Lock()

    def open(self, path: Path) -> None:
        self._file = path.open("w", encoding="utf-8")

    def emit(
        self,
        kind: str,
        node: str = "",
        *,
        attach: Mapping[str, Any] | None = None,
        record: bool = True,
        **data: Any,
    ) -> dict[str, Any]:
        """Record the event ``kind`` with ``data`` (JSON values), after the observers
        added theirs; ``attach``: objects for the observers only, never recorded.
        Returns the event as recorded."""
        event = {"t": round(self._clock.now(), 6), "event": kind, "node": node, **data}
        added: dict[str, Any] = {}
        for observer in self.observers:
            more = observer(event, attach or {})
            if more:
                added.update(more)
        event.update(added)
        if not record:
            return event
        with self._lock:
            self.events.append(event)
            if self._file is not None:
                self._file.write(strict_json.dumps(event) + "\n")
                self._file.flush()
        log.debug("event %s %s", kind, data)
        return event

    def of_kind(self, kind: str) -> list[dict[str, Any]]:
        return [e for e in self.events if e["event"] == kind]

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


@dataclass
class Runtime:
    """Everything shared by the behaviours of one run."""

    clock: Clock = field(default_factory=SimClock)
    world: Any = None
    run_dir: Path | None = None
    metrics: dict[str, Any] = field(default_factory=dict)
    jobs: JobTracker = field(default_factory=JobTracker)
    mission: Any = None
    events: EventLog = None  # type: ignore[assignment]
    # services behaviours create during the run (the scene model, the tracker), by name
    services: dict[str, Any] = field(default_factory=dict)
    # what the robot believes about its objects between behaviours (typed)
    belief: Belief = field(default_factory=Belief)
    # tracking services stopped during the run (a restart): their records stay in the run's
    tracking_before: list[Any] = field(default_factory=list)
    # what each camera's consumers last found (camera_ok), by camera
    camera_health: dict[str, Any] = field(default_factory=dict)
    # called with the clock's time before every tree tick (services that run beside the
    # tree, like tracking, start their work here)
    tickers: list[Callable[[float], None]] = field(default_factory=list)
    # called once when the run ends, before metrics are written (plots, summaries)
    finalizers: list[Callable[[], None]] = field(default_factory=list)
    # where behaviours may read (the mission's folders) and write (the run directory)
    paths: PathPolicy = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.events is None:
            self.events = EventLog(self.clock)
        if self.paths is None:
            mission_file = getattr(self.mission, "file", None)
            trusted = bool(getattr(self.mission, "trust_paths", False))
            self.paths = PathPolicy(mission_file, self.run_dir, trusted=trusted)

    def service(self, name: str) -> Any:
        """A named service of the world (robot, gripper, tracker ...), or a clear error."""
        from pogs_bt.errors import PogsError

        if name in self.services:
            return self.services[name]
        world = self.world
        if world is None or not hasattr(world, name):
            raise PogsError(
                f"this mission's world provides no '{name}'; set world.backend to one that does"
            )
        return getattr(world, name)
