"""``track``: start (or stop) the tracking service (``tracking_ok`` and ``relocalize``
are :mod:`pogs_bt.behaviors.tracking_checks`; the wrist camera's looks
:mod:`pogs_bt.behaviors.looks`).

The service (:mod:`pogs_bt.perception.tracking.service`) runs beside the tree and
publishes ``/tracking/<object>`` = {pose, xyz, yaw, t, confidence, state}; these
behaviours start it, ask it questions and ask it to search.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from py_trees.common import Status
from pydantic import Field, model_validator

from pogs_bt import blackboard
from pogs_bt.behaviors.base import NodeParams, PogsBehaviour
from pogs_bt.behaviors.cameras import report_camera
from pogs_bt.behaviors.tracker_settings import TrackerSettings, tracker_config
from pogs_bt.belief import BeliefUse
from pogs_bt.blackboard import declare_key
from pogs_bt.perception.tracking.warm_start import HeldWarmStart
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


@behavior
class Track(PogsBehaviour):
    type_name = "track"
    services = ("cameras",)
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

        self._warm = HeldWarmStart()  # the held object's warm start, frame to frame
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
            "tracking_step", record=False, attach={"records": records, "model": model}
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
        """Warm starts for the next frame: an object just put down is where it was put
        (one frame); the held object is carried by the arm
        (:class:`~pogs_bt.perception.tracking.warm_start.HeldWarmStart`)."""
        out: dict[str, Any] = dict(self.rt.belief.hints)
        self.rt.belief.hints.clear()
        held = self.rt.belief.held
        if not held:
            self._warm.forget()
            return out
        robot, svc, p = self.rt.service("robot"), service_of(self), self.params()
        try:
            track = svc.tracker.track(held.name) if svc is not None else None
        except KeyError:
            track = None
        T_tcp = robot.kin.fk(robot.state().q)
        out[held.name], left = self._warm.hint(
            held.name, held.T_tcp_obj, T_tcp, track, p.grip_slip, p.grip_tilt_deg
        )
        if left is not None:  # news only when the estimate leaves the grip
            self.emit("held_estimate_regripped", object=held.name, **left)
        return out

    @property
    def regrips(self) -> int:
        """Warm starts put back to the grasp's grip (the carried estimate left it)."""
        return self._warm.regrips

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
