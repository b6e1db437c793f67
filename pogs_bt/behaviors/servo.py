"""``servo``: keep a held tool's tip on a target seen as an ArUco marker.

The job looks for the marker every camera period (a thread: the camera's newest frame,
:class:`~pogs_bt.manipulation.marker_watch.MarkerCamera`), asks the marker watch whether
the pose it has is fresh enough to follow, and steps the tool servo controller
(:class:`~pogs_bt.manipulation.tool_servo.ToolServo`), which has the rules; this module
gives them what they read from the runtime (the tracked tool, its points, the cameras)
and records the summary in the metrics.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from py_trees.common import Status
from pydantic import Field

from pogs_bt.behaviors.base import JobBehaviour, NodeParams
from pogs_bt.behaviors.cameras import report_camera
from pogs_bt.belief import BeliefUse
from pogs_bt.jobs import Job, JobFailed, SteppedJob
from pogs_bt.manipulation.marker_watch import (
    MarkerCamera,
    MarkerLooks,
    MarkerWatch,
    lost_message,
)
from pogs_bt.manipulation.tool_servo import ToolServo
from pogs_bt.plugins import behavior


class ServoJob(SteppedJob):
    """The servo as a job: looks for the marker, the marker watch's decision each step,
    then one step of the controller; ends after ``duration_s``."""

    def __init__(self, b: Servo, p: Any) -> None:
        super().__init__("servo")
        self.b, self.p = b, p
        rt = b.rt
        self.robot = rt.service("robot")
        camera = rt.service("cameras")[p.camera]
        self.tool = p.tool
        self.ctl = ToolServo(p, self.robot, rt.belief.held, self._tracked_tool, self._tool_geometry)
        marker = MarkerCamera(
            camera, p.marker_id, p.marker_size, lambda: self.ctl.bodies(rt.service("gripper"))
        )
        self.looks = MarkerLooks(
            marker, 1.0 / p.camera_hz, rt.jobs, lambda fault: report_camera(b, p.camera, fault)
        )
        self.t0: float | None = None
        self._geometry: tuple[np.ndarray, float] | None = None  # the tool's points, table z
        self.holding = False  # the arm was stopped on a stale marker pose
        b.emit("servo_started", record=False, tool=self.tool)  # a new episode for observers

    def _tracked_tool(self) -> Any | None:
        """The tool's track now, or None without tracking or without that track."""
        svc = self.b.rt.services.get("tracking")
        if svc is None or not svc.started:
            return None
        try:
            return svc.tracker.track(self.tool)
        except KeyError:
            return None

    def _tool_geometry(self) -> tuple[np.ndarray, float] | None:
        """The tool's points in its own frame and the table's height, from the scene
        model the tracker runs on (None without tracking: no clearance rule then)."""
        if self._geometry is None:
            svc = self.b.rt.services.get("tracking")
            if svc is None or not svc.started:
                return None
            try:
                pts = svc.tracker.object_points(self.tool)
            except KeyError:
                return None
            self._geometry = (pts, float(svc.tracker.model.table_z))
        return self._geometry

    def step(self, now: float) -> bool:
        p, looks = self.p, self.looks
        if self.t0 is None or looks.watch is None:
            self.t0 = now
            hidden_max = math.inf if p.marker_hidden_max_s is None else p.marker_hidden_max_s
            looks.watch = MarkerWatch(p.marker_max_age_s, p.marker_lost_s, now, hidden_max)
        looks.poll(now)
        decision = looks.watch.update(now)
        if decision == "lost":
            self.robot.end_servo()
            raise JobFailed(lost_message(looks.watch, p, now, looks.camera_fault))
        if decision == "wait":
            self.message = "looking for the marker"
            return False
        if decision == "hold":
            if not self.holding:  # no new targets: the arm comes to rest within its limits
                self.robot.end_servo()
                self.holding = True
            self.message = (
                f"holding still: marker {p.marker_id} last seen "
                f"{looks.watch.unseen_for(now):.2f} s ago by the {p.camera} camera"
                + (f" ({looks.camera_fault})" if looks.camera_fault else "")
            )
            return self._end_if_due(now, inside=False)
        self.holding = False
        assert looks.T_world_marker is not None
        aim = self.ctl.measure(now, looks.T_world_marker)
        # the run's observers see each step's goal (in simulation: the true errors)
        self.b.emit(
            "servo_sample",
            record=False,
            attach={
                "t": now,
                "tool": self.tool,
                "tip": self.ctl.tip,
                "axis": self.ctl.axis,
                "goal_tip": aim.goal_tip,
                "goal_axis": aim.goal_axis,
            },
        )
        inside = self.ctl.command(now, aim)
        self.message = self.ctl.message
        return self._end_if_due(now, inside)

    def _end_if_due(self, now: float, inside: bool) -> bool:
        """After ``duration_s``: stop, and succeed when the tip ended inside the tolerance."""
        assert self.t0 is not None
        self.progress = min(1.0, (now - self.t0) / self.p.duration_s)
        if now - self.t0 < self.p.duration_s:
            return False
        self.robot.end_servo()
        self.ctl.finish()
        self.result = self.summary(inside)
        refused, self.robot.servo_error = self.robot.servo_error, None
        if refused is not None:  # stopped on its own since the last target: not a success
            raise JobFailed(f"servo stopped: {refused}")
        if not inside:
            raise JobFailed(f"servo ended off target: {self.message}")
        return True

    def summary(self, inside: bool) -> dict:
        """Metrics: the controller's summary (perturbations judged on the errors against
        the believed tool pose) and the marker looks' counts; in simulation the observer
        judges them on the tool's true pose instead (``judged_on: true``, and
        ``mean_true_error_cm``)."""
        out = self.ctl.summary(inside, self.b.rt.metrics.get("perturbations", []))
        out.update(self.looks.summary())
        asked = {"tolerance_m": self.p.tolerance, "tolerance_deg": self.p.tolerance_deg}
        observed = self.b.emit("servo_done", record=False, **asked)
        out.update({k: v for k, v in observed.items() if k not in asked})
        return out

    def cancel(self) -> None:
        self.robot.end_servo()
        super().cancel()


@behavior
class Servo(JobBehaviour):
    type_name = "servo"
    belief = BeliefUse(reads=("held",), writes=("held",), needs=("held",))
    services = ("robot", "gripper", "cameras")
    summary = "Servo a held tool's tip onto an ArUco target, correcting for the tool turning."

    class Params(NodeParams):
        tool: str = Field(description="The held tool's object name.")
        tip: list[float] = Field(description="Tool tip in the tool's object frame, m.")
        axis: list[float] = Field([1.0, 0.0, 0.0], description="Tool axis in its frame.")
        marker_id: int = Field(7, ge=0, description="ArUco id (DICT_4X4_50).")
        marker_size: float = Field(0.08, gt=0, description="Marker side, m.")
        offset: list[float] = Field(
            [0.0, 0.0, 0.06], description="Goal for the tip in the marker frame, m."
        )
        direction: list[float] = Field(
            [0.0, 0.0, -1.0], description="Where the tool axis points, in the marker frame."
        )
        camera: str = Field("static", description="Camera that sees the marker.")
        camera_hz: float = Field(5.0, gt=0, le=60, description="Marker detections per second.")
        tolerance: float = Field(0.03, gt=0, description="Tip position tolerance, m.")
        tolerance_deg: float = Field(5.0, gt=0, description="Tool axis tolerance, deg.")
        duration_s: float = Field(20.0, gt=0, description="How long to servo, s.")
        adopt_of_reference: float = Field(
            0.75,
            gt=0,
            le=1.5,
            description="Adopt the tracked grip at this fraction of the tool's reference "
            "confidence or more (and while the arm is still).",
        )
        clearance: float = Field(
            0.03,
            ge=0,
            description="Keep the held tool's lowest point this far above the table, m "
            "(the goal is raised meanwhile); 0: no rule.",
        )
        marker_max_age_s: float = Field(
            0.5,
            gt=0,
            description="Follow the marker pose while it is at most this old, s; older, "
            "hold still (longer than a look's period, 1 / camera_hz).",
        )
        marker_lost_s: float = Field(
            2.0,
            gt=0,
            description="Fail when the marker stays unseen this long, s (at least "
            "marker_max_age_s).",
        )
        marker_hidden_max_s: float | None = Field(
            None,
            ge=0,
            description="Keep the marker pose fresh for at most this long after it was "
            "last seen while the arm or the held tool hides it from the camera, s; then "
            "it ages as if unseen (marker_max_age_s, marker_lost_s). None: as long as it "
            "stays hidden, since a tool servoed over the marker hides it for most of an "
            "episode.",
        )

    def make_job(self) -> Job:
        if self.rt.belief.held is None:
            raise JobFailed("servo needs a held tool (grasp it first)")
        p = self.params()
        if p.marker_max_age_s <= 1.0 / p.camera_hz:
            raise JobFailed(
                f"servo: marker_max_age_s ({p.marker_max_age_s:g} s) must be longer than a "
                f"look's period (1 / camera_hz = {1.0 / p.camera_hz:g} s), or it holds "
                "between looks"
            )
        if p.marker_lost_s < p.marker_max_age_s:
            raise JobFailed(
                f"servo: marker_lost_s ({p.marker_lost_s:g} s) must be at least "
                f"marker_max_age_s ({p.marker_max_age_s:g} s)"
            )
        return ServoJob(self, p)

    def on_success(self, result: Any) -> Status:
        self.rt.metrics.setdefault("servo", []).append({**result, "ok": True})
        return Status.SUCCESS

    def on_failure(self, message: str) -> Status:
        job = self.job
        if isinstance(job, ServoJob):
            self.rt.metrics.setdefault("servo", []).append(
                {**job.summary(False), "ok": False, "why": message}
            )
        return Status.FAILURE
