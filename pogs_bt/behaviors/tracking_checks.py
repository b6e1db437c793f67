"""Questions to the tracking service: ``tracking_ok`` (is an object followed well now?)
and ``relocalize`` (search for objects, wait for the result)."""

from __future__ import annotations

from py_trees.common import Status
from pydantic import Field

from pogs_bt.behaviors.base import Condition, NodeParams, PogsBehaviour
from pogs_bt.behaviors.tracking import service_of
from pogs_bt.plugins import behavior


@behavior
class TrackingOk(Condition):
    type_name = "tracking_ok"
    summary = (
        "Holds while the object is tracked with at least the given confidence, from a "
        "camera without a fault."
    )

    class Params(NodeParams):
        object: str = Field(description="Object name, e.g. '{target.name}'.")
        min_confidence: float = Field(0.5, ge=0, le=1, description="Lowest confidence that holds.")
        allow_uncertain: bool = Field(
            False, description="Also hold while 'uncertain' (briefly unseen)."
        )

    def update(self) -> Status:
        p = self.params()
        svc = service_of(self)
        if svc is None:
            self.feedback_message = "tracking is not running"
            return Status.FAILURE
        try:
            tr = svc.tracker.track(p.object)
        except KeyError as exc:
            self.feedback_message = str(exc)
            return Status.FAILURE
        if svc.refute_pending(p.object):
            self.feedback_message = f"{p.object}: not where tracked (a grasp found nothing)"
            return Status.FAILURE
        if svc.camera_fault:
            self.feedback_message = f"{p.object}: not followed now, {svc.camera_fault}"
            return Status.FAILURE
        ok_states = {"tracking", "uncertain"} if p.allow_uncertain else {"tracking"}
        ok = tr.state in ok_states and (
            tr.confidence >= p.min_confidence or tr.state == "uncertain"
        )
        self.feedback_message = f"{p.object}: {tr.state} ({tr.confidence:.2f})"
        return Status.SUCCESS if ok else Status.FAILURE


@behavior
class Relocalize(PogsBehaviour):
    type_name = "relocalize"
    summary = "Ask the tracker to search for objects (default: the lost ones); wait for it."

    class Params(NodeParams):
        objects: list[str] | None = Field(None, description="Objects to search (default: lost).")
        attempts: int = Field(3, ge=1, le=20, description="Searches before giving up.")

    def initialise(self) -> None:
        self._asked = 0
        self._seen = 0
        self._names: list[str] | None = None

    def update(self) -> Status:
        p = self.params()
        svc = service_of(self)
        if svc is None or not svc.started:
            self.feedback_message = "tracking is not running"
            return Status.FAILURE
        if self._names is None:
            # only searches from now on count (an old result may be from before a grasp
            # found the object missing)
            self._seen = len(svc.reloc_results)
            self._names = p.objects or [t.name for t in svc.tracker.tracks if t.state == "lost"]
            if not self._names:
                self.feedback_message = "nothing is lost"
                return Status.SUCCESS
        if len(svc.reloc_results) > self._seen:
            new = svc.reloc_results[self._seen :]
            self._seen = len(svc.reloc_results)
            found = {n for r in new for n, ok in r.items() if n != "t" and ok}
            self._names = [n for n in self._names if n not in found]
            if not self._names:
                self.emit("relocalized", attempts=self._asked)
                self.feedback_message = f"found after {self._asked} search(es)"
                return Status.SUCCESS
        if (
            self._asked >= p.attempts
            and len(svc.reloc_results) >= self._seen
            and (not svc.search_pending and (svc.job is None or svc.job.state.done))
        ):
            self.feedback_message = f"not found after {p.attempts} searches: {self._names}"
            self.emit("relocalize_failed", objects=self._names)
            return Status.FAILURE
        if not svc.search_pending and self._asked < p.attempts:
            svc.request_relocalize(self._names)
            self._asked += 1
        self.feedback_message = f"searching for {', '.join(self._names)} ({self._asked})"
        return Status.RUNNING
