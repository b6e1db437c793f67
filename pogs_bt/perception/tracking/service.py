"""The tracking service: runs the tracker beside the tree and publishes what it finds.

The executive calls :meth:`TrackingService.tick` before every tree tick. When a frame is
due (``rate_hz`` on the run's clock) and no tracking step is running, the service reads
the camera and starts one step as a compute job. On the simulated clock a compute job
holds time still (lockstep), so results do not depend on the machine's speed; on the
wall clock the next step starts on the newest frame when the last one finishes, so
stale frames are dropped, never queued.

Per object it publishes ``/tracking/<name>``: pose, xyz, yaw, time, confidence, state.
Lost objects are searched for on the service's own (``auto_relocalize``); the tree can
also ask (:meth:`request_relocalize`, the ``relocalize`` behaviour).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pogs_bt.jobs import JobContext, ThreadJob
from pogs_bt.perception.tracking.tracker import LOST, TRACKING, Tracker, TrackerConfig

Publish = Callable[[str, dict[str, Any]], None]


@dataclass
class TrackingRecord:
    """One published estimate, kept for plots and metrics."""

    t: float
    name: str
    T_world_obj: list
    confidence: float
    state: str
    seconds: float
    T_true: list | None = None  # simulation only: the true pose, in the object's frame


@dataclass
class ServiceSettings:
    rate_hz: float = 5.0
    camera: str = "static"
    auto_relocalize: bool = True
    relocalize_every_s: float = 1.0  # at most this often per lost object, on its own


@dataclass
class TrackingService:
    tracker: Tracker
    camera: Any
    track_jobs: Any  # the run's JobTracker
    clock: Any
    publish: Publish
    settings: ServiceSettings = field(default_factory=ServiceSettings)
    history: list[TrackingRecord] = field(default_factory=list)
    started: bool = False
    stopped: bool = False
    job: ThreadJob | None = None
    next_due: float = 0.0
    step_seconds: list[float] = field(default_factory=list)
    _reloc_request: set[str] | None = None
    _reloc_view: Callable[[], Any] | None = None
    _reloc_refine: bool = False
    _last_reloc: dict[str, float] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock)
    reloc_results: list[dict] = field(default_factory=list)
    reloc_cameras: dict[int, str] = field(default_factory=dict)  # result index -> camera
    _refutes: list[tuple[str, Any, float | None, float | None]] = field(default_factory=list)
    _rests: list[tuple[str, str, Any]] = field(default_factory=list)
    # simulation only, for metrics: the true pose of each tracked object (our frames)
    truth: Callable[[], dict[str, Any]] | None = None
    # predicted poses for the warm start (the held object moves with the arm)
    hint: Callable[[], dict[str, Any]] | None = None
    # pixels of a frame that show no object (the robot itself), or None
    exclude: Callable[[Any], Any] | None = None

    # --- control from the tree --------------------------------------------------------
    @property
    def search_pending(self) -> bool:
        """A search or close look was asked for and its step has not taken it yet: one
        at a time (a second request would replace the first)."""
        return self._reloc_request is not None

    def request_relocalize(
        self,
        names: list[str] | None = None,
        view: Callable[[], Any] | None = None,
        refine_only: bool = False,
    ) -> None:
        """Search for ``names`` (default: the lost ones) on the next step. ``view``: a
        function giving another camera's frame (the wrist camera where the arm has taken
        it) to search in instead of the tracking camera's; the step still tracks on its
        own camera. Its result lands in ``reloc_results`` with the camera's name.
        ``refine_only``: refine the current estimates there, search nowhere else
        (:meth:`Tracker.refine`)."""
        with self._lock:
            self._reloc_request = (
                set(names) if names else {t.name for t in self.tracker.tracks if t.state == LOST}
            )
            self._reloc_view = view
            self._reloc_refine = refine_only

    def refute(
        self, name: str, where: Any, radius: float | None = None, yaw_deg: float | None = None
    ) -> None:
        """The object is not at ``where`` (touch says so): see :meth:`Tracker.refute`.
        Applied before the next step, on the tracking thread."""
        with self._lock:
            self._refutes.append((name, where, radius, yaw_deg))

    def rests_on(self, name: str, other: str, T_world_obj: Any = None) -> None:
        """The robot put ``name`` on or in ``other``: see :meth:`Tracker.rests_on`.
        Applied before the next step, on the tracking thread; objects not tracked are
        left out."""
        tracked = {t.name for t in self.tracker.tracks}
        if name not in tracked or other not in tracked:
            return
        with self._lock:
            self._rests.append((name, other, T_world_obj))

    def refute_pending(self, name: str) -> bool:
        """A refutation not yet applied: the tracked pose is not to be trusted until the
        next step has taken it in (the tree must not grasp at the same air again)."""
        with self._lock:
            return any(r[0] == name for r in self._refutes)

    def stop(self) -> None:
        self.stopped = True
        if self.job is not None and not self.job.state.done:
            self.job.cancel()

    def state(self, name: str) -> str:
        return self.tracker.track(name).state

    # --- the loop -----------------------------------------------------------------------
    def tick(self, now: float) -> None:
        if self.stopped:
            return
        if self.job is not None:
            if not self.job.state.done:
                return
            self._finish(self.job)
            self.job = None
        if now + 1e-9 < self.next_due:
            return
        self.next_due = now + 1.0 / self.settings.rate_hz
        with self._lock:
            reloc, view = self._reloc_request, self._reloc_view
            refine = self._reloc_refine
            self._reloc_request, self._reloc_view, self._reloc_refine = None, None, False
        if reloc is None and self.settings.auto_relocalize and self.started:
            lost = [
                t.name
                for t in self.tracker.tracks
                if t.state == LOST
                and now - self._last_reloc.get(t.name, -1e9) >= self.settings.relocalize_every_s
            ]
            reloc = set(lost) if lost else None
        for n in reloc or ():
            self._last_reloc[n] = now
        self.job = ThreadJob("track", lambda ctx: self._step(ctx, reloc, view, refine))
        self.track_jobs.add(self.job)
        self.job.start()

    def _step(
        self,
        ctx: JobContext,
        reloc: set[str] | None,
        view: Callable[[], Any] | None = None,
        refine: bool = False,
    ) -> dict[str, Any]:
        import time

        t0 = time.perf_counter()
        frame = self.camera.read()
        depth = frame.depth
        if depth is None:
            raise RuntimeError(f"camera {frame.camera} gives no depth; tracking needs depth")
        exclude = self.exclude(frame) if self.exclude is not None else None
        obs = self.tracker.observe(frame, depth, exclude=exclude)
        out: dict[str, Any] = {"t": obs.t}
        if not self.started:
            out["start"] = self.tracker.start(obs)
            self.started = True
        else:
            with self._lock:
                refutes, self._refutes = self._refutes, []
                rests, self._rests = self._rests, []
            for name, other, T in rests:
                self.tracker.rests_on(name, other, T)
            for name, where, radius, yaw_deg in refutes:
                self.tracker.refute(name, where, obs.t, radius, yaw_deg)
                if self.tracker.track(name).state == LOST:
                    reloc = (reloc or set()) | {name}
            self.tracker.step(obs, self.hint() if self.hint is not None else None)
            if reloc and view is not None:
                other = view()
                if other.depth is None:
                    raise RuntimeError(f"camera {other.camera} gives no depth; search needs it")
                ex = self.exclude(other) if self.exclude is not None else None
                seen = self.tracker.observe(other, other.depth, t=obs.t, exclude=ex)
                search = self.tracker.refine if refine else self.tracker.relocalize
                out["relocalized"] = search(seen, sorted(reloc))
                out["relocalized_in"] = other.camera
            elif reloc:
                out["relocalized"] = self.tracker.relocalize(obs, sorted(reloc))
        out["seconds"] = time.perf_counter() - t0
        return out

    def _finish(self, job: ThreadJob) -> None:
        if job.error is not None:
            raise RuntimeError(f"tracking step failed: {job.message}\n{job.error_trace}")
        res = job.result
        if res is None:
            return
        self.step_seconds.append(res["seconds"])
        if "relocalized" in res:
            self.reloc_results.append({"t": res["t"], **res["relocalized"]})
            if "relocalized_in" in res:
                self.reloc_cameras[len(self.reloc_results) - 1] = res["relocalized_in"]
        true = self.truth() if self.truth is not None else {}
        for tr in self.tracker.tracks:
            rec = tr.summary()
            self.publish(tr.name, rec)
            T_true = true.get(tr.name)
            self.history.append(
                TrackingRecord(
                    res["t"],
                    tr.name,
                    tr.T_world_obj.tolist(),
                    tr.confidence,
                    tr.state,
                    res["seconds"],
                    None if T_true is None else T_true.tolist(),
                )
            )

    def all_tracking(self) -> bool:
        return self.started and all(t.state == TRACKING for t in self.tracker.tracks)


def make_service(
    model: Any,
    camera: Any,
    jobs: Any,
    clock: Any,
    publish: Publish,
    settings: ServiceSettings | None = None,
    config: TrackerConfig | None = None,
    names: list[str] | None = None,
) -> TrackingService:
    return TrackingService(
        Tracker(model, config, names), camera, jobs, clock, publish, settings or ServiceSettings()
    )
