"""Tracking behaviours: ``track`` (start/stop the service), ``tracking_ok``, ``relocalize``
(the wrist camera's looks are :mod:`pogs_bt.behaviors.looks`).

The service (:mod:`pogs_bt.perception.tracking.service`) runs beside the tree and
publishes ``/tracking/<object>`` = {pose, xyz, yaw, t, confidence, state}; these
behaviours start it, ask it questions and ask it to search.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from py_trees.common import Status
from pydantic import Field, model_validator

from pogs_bt import blackboard
from pogs_bt.behaviors.base import Condition, NodeParams, PogsBehaviour
from pogs_bt.behaviors.cameras import report_camera
from pogs_bt.behaviors.tracker_settings import TrackerSettings, tracker_config
from pogs_bt.belief import BeliefUse
from pogs_bt.blackboard import declare_key
from pogs_bt.plugins import behavior

declare_key(
    "/tracking",
    dict,
    "Per tracked object: pose (4x4), xyz, yaw, t, confidence [0, 1], state "
    "(tracking, uncertain, lost).",
    prefix=True,
)


def service_of(behaviour: PogsBehaviour) -> Any:
    return behaviour.rt.services.get("tracking")


def grip_offset(
    T_world_obj: np.ndarray, T_world_tcp: np.ndarray, T_tcp_obj: np.ndarray
) -> tuple[float, float]:
    """How far the fingers at ``T_world_tcp`` are from holding the object at
    ``T_world_obj`` as the grasp holds it (``T_tcp_obj``): the TCP's distance (m) from
    where the grasp has it in the object, and the grip axis' tilt (deg) there.

    A tool turns in the fingers about the grip axis (TCP y) through the TCP, which
    changes neither; it may slide and tilt a little. Much more is the estimate, not the
    tool."""
    T_obj_tcp_now = np.linalg.inv(T_world_obj) @ T_world_tcp
    T_obj_tcp_grasp = np.linalg.inv(T_tcp_obj)
    slip = float(np.linalg.norm(T_obj_tcp_now[:3, 3] - T_obj_tcp_grasp[:3, 3]))
    a, b = T_obj_tcp_now[:3, 1], T_obj_tcp_grasp[:3, 1]
    # atan2, not acos: exact near zero, where acos turns rounding into a visible angle;
    # the fingers close on either side, so the axis may read either way round
    return slip, math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), abs(float(a @ b))))


@behavior
class Track(PogsBehaviour):
    type_name = "track"
    summary = "Start (or stop) the tracking service; start succeeds once the first frame is in."

    belief = BeliefUse(reads=("held", "hints"), writes=("hints",))

    class Params(NodeParams):
        action: str = Field("start", description="start or stop.")
        camera: str = Field("static", description="Camera to track from.")
        rate_hz: float = Field(5.0, gt=0, le=60, description="Tracking frames per second.")
        iterations: int | None = Field(
            None,
            ge=1,
            le=100,
            description="Optimiser steps per frame (settings.iterations when not given).",
        )
        width: int | None = Field(
            None,
            ge=32,
            le=1280,
            description="Tracking image width, px (settings.width when not given).",
        )
        settings: TrackerSettings | None = Field(  # type: ignore[valid-type]
            None,
            description="Any of the tracker's settings by name, e.g. "
            "{catch_up_iterations: 4} (docs/behaviours.md lists them with units and "
            "defaults); the rest keep their defaults.",
        )
        objects: list[str] | None = Field(None, description="Objects to track (default: all).")
        auto_relocalize: bool = Field(True, description="Search for lost objects on its own.")
        self_filter: bool = Field(
            True,
            description="Leave out the pixels that show the robot (drawn from its joint "
            "angles), so the arm is never mistaken for an object.",
        )
        grip_slip: float = Field(
            0.10,
            gt=0,
            description="How far (m) a held object's tracked pose may put the grip from "
            "where the grasp holds it before its warm start goes back to the grasp: a "
            "bound on a runaway estimate, not a tracker (the grasp's own estimate of the "
            "grip is seen 5 cm off).",
        )
        grip_tilt_deg: float = Field(
            30.0,
            gt=0,
            le=90,
            description="... and how far (deg) it may tilt the grip axis in the object.",
        )
        max_frame_age_s: float = Field(
            0.5, gt=0, description="A frame older than this when read is not fitted, s."
        )
        camera_timeout_s: float = Field(
            1.0,
            gt=0,
            description="No frame from the camera for this long is a camera fault, s "
            "(tracking_ok and camera_ok fail until a good frame is fitted).",
        )

        @model_validator(mode="after")
        def _each_setting_once(self) -> Track.Params:
            given = self.settings.model_fields_set if self.settings is not None else set()
            for name in ("iterations", "width"):
                if getattr(self, name) is not None and name in given:
                    raise ValueError(f"{name} is given twice: here and in settings")
            return self

    def initialise(self) -> None:
        p = self.params()
        if p.action == "stop":
            return
        from pogs_bt.perception.tracking.service import ServiceSettings, make_service

        self._tcp_then: tuple[str, np.ndarray] | None = None  # (held name, TCP at last hint)
        self._in_grip = True  # the held object's last carried estimate was in the grip
        self.regrips = 0  # warm starts put back to the grasp's grip (see grip_offset)
        old = service_of(self)
        if old is not None:
            old.stop()
            if old.tick in self.rt.tickers:
                self.rt.tickers.remove(old.tick)
            # a restart (after a retrain) keeps the records of the tracking before it:
            # the run's plot and metrics cover the whole run, not the last stretch
            self.rt.tracking_before.append(old)
        model = self.rt.services.get("scene_model")
        if model is None:
            self._error = "no scene model yet: run 'train' or 'load_model' first"
            return
        cameras = self.rt.service("cameras")
        if p.camera not in cameras:
            self._error = f"no camera '{p.camera}'; cameras: {', '.join(cameras)}"
            return
        self._error = ""

        def publish(name: str, record: dict[str, Any]) -> None:
            blackboard.write(f"/tracking/{name}", record)

        svc = make_service(
            model,
            cameras[p.camera],
            self.rt.jobs,
            self.rt.clock,
            publish,
            ServiceSettings(
                p.rate_hz,
                p.camera,
                p.auto_relocalize,
                max_frame_age_s=p.max_frame_age_s,
                camera_timeout_s=p.camera_timeout_s,
            ),
            tracker_config(p.settings, iterations=p.iterations, width=p.width),
            p.objects,
        )
        svc.on_records = lambda records: self.emit(
            "tracking_step", record=False, attach={"records": records}
        )
        svc.hint = self.held_hint
        svc.on_camera = lambda camera, fault: report_camera(self, camera, fault)
        if p.self_filter:
            svc.exclude = self._robot_pixels
        self.rt.services["tracking"] = svc
        self.rt.tickers.append(svc.tick)
        if self._write_records not in self.rt.finalizers:
            self.rt.finalizers.append(self._write_records)
        self.emit("tracking_started", objects=[t.name for t in svc.tracker.tracks])

    def update(self) -> Status:
        p = self.params()
        svc = service_of(self)
        if p.action == "stop":
            if svc is not None:
                svc.stop()
                if svc.tick in self.rt.tickers:
                    self.rt.tickers.remove(svc.tick)
            return Status.SUCCESS
        if self._error:
            self.feedback_message = self._error
            return Status.FAILURE
        if svc is None or not svc.started or not svc.history:
            fault = f": {svc.camera_fault}" if svc is not None and svc.camera_fault else ""
            self.feedback_message = "waiting for the first frame" + fault
            return Status.RUNNING
        states = {t.name: t.state for t in svc.tracker.tracks}
        self.feedback_message = ", ".join(f"{n}: {s}" for n, s in states.items())
        return Status.SUCCESS

    def held_hint(self) -> dict[str, np.ndarray]:
        """Warm starts: the held object moves with the arm; a just-placed object is where
        it was put down (one frame, then tracking carries on).

        The held object's last tracked pose is carried by the arm's motion since that
        frame (``T_tcp_now @ inv(T_tcp_then) @ T_tracked``), not reset to the grip
        recorded at the grasp: a tool turned in the hand stays turned in the warm start,
        so the tracker follows a 30-degree turn over frames instead of restarting from
        the old grip every frame. Lost, not yet tracked, or carried out of the grip
        (:func:`grip_offset` past ``grip_slip`` or ``grip_tilt_deg``): the recorded
        grip: the fingers cannot let a tool go that far, and an estimate left to drift
        off a held tool does not come back (bench/RESULTS.md, 2026-12-17). The held
        object's hint carries the grip axis (TCP y, the line between the finger pads,
        through the TCP): the one axis a tool can turn about in the fingers, which the
        tracker searches when the fit degrades."""
        from pogs_bt.perception.tracking.tracker import Hint

        out: dict[str, Any] = dict(self.rt.belief.hints)
        self.rt.belief.hints.clear()
        held = self.rt.belief.held
        if not held:
            self._tcp_then = None
            return out
        robot = self.rt.service("robot")
        T_tcp = robot.kin.fk(robot.state().q)
        hint = T_tcp @ held.T_tcp_obj
        svc = service_of(self)
        then = self._tcp_then
        if svc is not None and then is not None and then[0] == held.name:
            try:
                tr = svc.tracker.track(held.name)
                if tr.state != "lost":
                    carried = T_tcp @ np.linalg.inv(then[1]) @ tr.T_world_obj
                    p = self.params()
                    slip, tilt = grip_offset(carried, T_tcp, held.T_tcp_obj)
                    if slip <= p.grip_slip and tilt <= p.grip_tilt_deg:
                        hint = carried
                    else:
                        self.regrips += 1
                        if self._in_grip:  # news only when it leaves the grip
                            self.emit(
                                "held_estimate_regripped",
                                object=held.name,
                                slip_m=round(slip, 4),
                                tilt_deg=round(tilt, 1),
                            )
                    self._in_grip = hint is carried
            except KeyError:
                pass
        self._tcp_then = (held.name, T_tcp)
        out[held.name] = Hint(hint, pivot=T_tcp[:3, 3].copy(), axis=T_tcp[:3, 1].copy())
        return out

    def _robot_pixels(self, frame: Any) -> np.ndarray:
        """The robot's pixels in ``frame``, from the joint angles at the frame's time."""
        from pogs_bt.motion.robot_shape import robot_parts
        from pogs_bt.perception.self_filter import robot_pixels

        robot, gripper = self.rt.service("robot"), self.rt.service("gripper")
        parts = robot_parts(robot.kin, robot.state().q, gripper.width())
        K = frame.intrinsics
        return robot_pixels(parts, frame.T_world_camera, K.K, K.width, K.height, frame.depth)

    def _write_records(self) -> None:
        svc = service_of(self)
        services = [*self.rt.tracking_before, *([svc] if svc else [])]
        history = [h for s in services for h in s.history]
        # steps that fitted nothing, by why (not_new, no_frame, stale, black, saturated)
        skipped: dict[str, int] = {}
        for s in services:
            for kind, n in s.skipped.items():
                skipped[kind] = skipped.get(kind, 0) + n
        if not history:
            if skipped:  # never started: the camera gave nothing to fit
                self.rt.metrics["tracking"] = {"frames": 0, "skipped_frames": skipped}
            return
        from pogs_bt.viz.tracking_plot import tracking_plot

        steps = [x for s in services for x in s.step_seconds]
        losses: dict[str, int] = {}
        recoveries: dict[str, int] = {}
        for s in services:
            for t in s.tracker.tracks:
                losses[t.name] = losses.get(t.name, 0) + t.losses
                recoveries[t.name] = recoveries.get(t.name, 0) + t.recoveries
        metrics: dict[str, Any] = {
            "frames": len(steps),
            "mean_step_s": round(float(np.mean(steps)), 4) if steps else None,
            "losses": losses,
            "recoveries": recoveries,
            "restarts": len(services) - 1,
            "held_regrips": self.regrips,
            # close looks (Tracker.refine) that turned an estimate half round / stood it up
            "look_half_turns": sum(s.tracker.close_look.half_turns_found for s in services),
            "look_levelled": sum(s.tracker.close_look.levelled_found for s in services),
            # frames fitted with more iterations after an object was seen moving
            "catch_up_frames": sum(s.tracker.catch_ups for s in services),
            "skipped_frames": skipped,
        }
        # in simulation the observer adds the errors against the truth ("truth")
        metrics.update(self.emit("tracking_ended", record=False, attach={"history": history}))
        if self.rt.run_dir is not None:
            import json

            path = self.rt.run_dir / "tracking.jsonl"
            with path.open("w", encoding="utf-8") as fh:
                for h in history:
                    fh.write(json.dumps(h.__dict__) + "\n")
            metrics["plot"] = str(tracking_plot(history, self.rt.run_dir / "tracking.png"))
        self.rt.metrics["tracking"] = metrics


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
