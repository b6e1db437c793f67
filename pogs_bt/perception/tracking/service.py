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

Only a new, fresh, usable frame is fitted. A step fits nothing, and counts why in
``skipped``, when the frame is no newer than the last one fitted (``not_new``: the
camera had nothing new), when no frame came within ``camera_timeout_s`` (``no_frame``),
when it is older than ``max_frame_age_s`` (``stale``), black or saturated. A fault stays
in ``camera_fault`` until a good frame is fitted, and every verdict goes to
``on_camera``: the tree's ``tracking_ok`` and ``camera_ok`` fail meanwhile, and the
estimates keep their old time.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pogs_bt.jobs import JobContext, ThreadJob
from pogs_bt.perception.cameras import CameraFault
from pogs_bt.perception.frame_checks import ImageQuality, check_fresh, check_image
from pogs_bt.perception.tracking.tracker import LOST, TRACKING, Tracker, TrackerConfig

Publish = Callable[[str, dict[str, Any]], None]
# (camera, the fault, or None for a good frame), on the tick thread
CameraReport = Callable[[str, CameraFault | None], None]


@dataclass
class TrackingRecord:
    """One published estimate, kept for plots and metrics."""

    t: float
    name: str
    T_world_obj: list
    confidence: float
    state: str
    seconds: float
    # the true pose (world frame), filled in by an observer that knows it (the simulator)
    T_true: list | None = None


@dataclass
class ServiceSettings:
    rate_hz: float = 5.0  # tracking steps per second, on the run's clock
    camera: str = "static"
    auto_relocalize: bool = True
    relocalize_every_s: float = 1.0  # at most this often per lost object, on its own
    max_frame_age_s: float = 0.5  # a frame older than this when read is not fitted, s
    camera_timeout_s: float = 1.0  # no frame for this long: the camera is at fault, s
    quality: ImageQuality = field(default_factory=ImageQuality)  # black/saturated frames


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
    # told each step's new records (the run's observers see them: in simulation, the truth)
    on_records: Callable[[list[TrackingRecord]], None] | None = None
    # predicted poses for the warm start (the held object moves with the arm)
    hint: Callable[[], dict[str, Any]] | None = None
    # pixels of a frame that show no object (the robot itself), or None
    exclude: Callable[[Any], Any] | None = None
    # frames not fitted, by why: not_new, no_frame, stale, black, saturated
    skipped: dict[str, int] = field(default_factory=dict)
    camera_fault: str = ""  # why the last frame was skipped ('' once one is fitted)
    on_camera: CameraReport | None = None  # told each verdict on a tracking camera's frame
    _last_frame_t: float | None = None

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
        asked = reloc is not None  # the tree's request: kept for the next frame if skipped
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
        self.job = ThreadJob("track", lambda ctx: self._step(ctx, reloc, view, refine, asked))
        self.track_jobs.add(self.job)
        self.job.start()

    def _skip(
        self,
        kind: str,
        fault: CameraFault | None,
        asked: bool,
        reloc: set[str] | None,
        view: Callable[[], Any] | None,
        refine: bool,
    ) -> dict[str, Any]:
        """A step that fits nothing; the tree's search request waits for the next one."""
        if asked:
            with self._lock:
                if self._reloc_request is None:
                    self._reloc_request, self._reloc_view = reloc, view
                    self._reloc_refine = refine
        return {"t": self.clock.now(), "skipped": kind, "fault": fault}

    def _step(
        self,
        ctx: JobContext,
        reloc: set[str] | None,
        view: Callable[[], Any] | None = None,
        refine: bool = False,
        asked: bool = False,
    ) -> dict[str, Any]:
        import time

        t0 = time.perf_counter()
        s = self.settings
        try:
            frame = self.camera.read(s.camera_timeout_s)
            check_fresh(frame, self.clock.now(), s.max_frame_age_s, "tracking")
            if self._last_frame_t is not None and frame.t <= self._last_frame_t:
                return self._skip("not_new", None, asked, reloc, view, refine)
            self._last_frame_t = frame.t
            check_image(frame, s.quality)
        except CameraFault as exc:
            return self._skip(exc.kind, exc, asked, reloc, view, refine)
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
                try:
                    other = check_image(view(), s.quality)
                except CameraFault as exc:  # nothing to search in: found nowhere there
                    out["relocalized"] = {n: False for n in sorted(reloc)}
                    out["relocalized_in"] = exc.camera
                    out["view_fault"] = exc
                else:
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
        if "skipped" in res:
            kind, fault = res["skipped"], res["fault"]
            self.skipped[kind] = self.skipped.get(kind, 0) + 1
            if fault is not None:
                self.camera_fault = str(fault)
                if self.on_camera is not None:
                    self.on_camera(self.settings.camera, fault)
            return
        self.camera_fault = ""
        if self.on_camera is not None:
            self.on_camera(self.settings.camera, None)
            if "view_fault" in res:
                self.on_camera(res["relocalized_in"], res["view_fault"])
        self.step_seconds.append(res["seconds"])
        if "relocalized" in res:
            self.reloc_results.append({"t": res["t"], **res["relocalized"]})
            if "relocalized_in" in res:
                self.reloc_cameras[len(self.reloc_results) - 1] = res["relocalized_in"]
        records = []
        for tr in self.tracker.tracks:
            self.publish(tr.name, tr.summary())
            records.append(
                TrackingRecord(
                    res["t"],
                    tr.name,
                    tr.T_world_obj.tolist(),
                    tr.confidence,
                    tr.state,
                    res["seconds"],
                )
            )
        if self.on_records is not None:
            self.on_records(records)
        self.history.extend(records)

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
