"""Tool servoing: keep a held tool's tip on a target seen as an ArUco marker.

Every camera period the static camera looks for the marker (OpenCV's ArUco detector
and ``solvePnP``), giving ``T_world_marker``; the goal is the tip at ``offset`` in the
marker's frame with the tool axis along ``direction`` (default: the marker's -z,
pointing at it), the rotation
about the tool axis left free (the nearest to now). The tool's pose in the hand comes
from tracking each frame (so a tool turned in the gripper is corrected for), the arm
follows the IK of the goal through online ruckig (``robot.servo``), always within
limits. Each time the tip leaves the tolerance (a perturbation), the time until it is
back is recorded.

Three rules keep the servo honest about what it does not see well:

* the tracked grip is adopted only while tracking is sure *for this tool*: its state is
  ``tracking`` and its confidence at least ``adopt_of_reference`` of the tool's reference
  confidence (:func:`adopts_tracked_grip`): how well a tool's render matches its view
  differs from tool to tool, so a fixed threshold adopts some never (bench/RESULTS.md,
  2026-12-18);
* the goal is raised while the held tool's lowest point, at its pose now, on the way
  (the joint-space line to the goal's joints, sampled) or at the goal, is closer than
  ``clearance`` to the table (:func:`clearance_lift`): a 30-degree turn in the fingers
  swings the drill's battery down by about as much as its 14 cm margin, and it was
  pushed up to 1.8 cm into the table before the correction brought it back;
* the marker pose is followed only while it is fresh (:class:`MarkerWatch`): older
  than ``marker_max_age_s`` (the marker unseen, the camera stopped or blind), the arm
  holds still; unseen for ``marker_lost_s``, the servo fails naming the marker and the
  camera; seen again before that, it carries on. A look that misses the marker where
  the arm or the held tool stands between the camera and its last known corners
  (:func:`~pogs_bt.perception.occlusion.hidden_behind`) is explained, not stale:
  servoing the tool over the marker hides it from the static camera for most of an
  episode, and the pose it had is kept (``marker_hidden_by_arm_or_tool_looks``), for at
  most ``marker_hidden_max_s`` after the marker was last seen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import cv2
import numpy as np
from py_trees.common import Status
from pydantic import Field

from pogs_bt.behaviors.base import JobBehaviour, NodeParams, PogsBehaviour
from pogs_bt.behaviors.cameras import report_camera
from pogs_bt.errors import PogsError
from pogs_bt.jobs import Job, JobFailed, SteppedJob, ThreadJob
from pogs_bt.motion.robot_shape import robot_parts
from pogs_bt.perception.cameras import CameraFault
from pogs_bt.perception.frame_checks import check_image
from pogs_bt.perception.occlusion import hidden_behind
from pogs_bt.plugins import behavior


def detect_marker(
    rgb: np.ndarray, K: np.ndarray, marker_id: int, size: float, dictionary: str = "DICT_4X4_50"
) -> np.ndarray | None:
    """``T_camera_marker`` of the marker with ``marker_id``, or None when not seen."""
    aruco = cv2.aruco
    d = aruco.getPredefinedDictionary(getattr(aruco, dictionary))
    det = aruco.ArucoDetector(d, aruco.DetectorParameters())
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY) if rgb.ndim == 3 else rgb
    corners, ids, _ = det.detectMarkers(grey)
    if ids is None:
        return None
    for c, i in zip(corners, ids.ravel(), strict=True):
        if int(i) != marker_id:
            continue
        h = size / 2
        obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], np.float64)
        ok, rvec, tvec = cv2.solvePnP(
            obj, c.reshape(4, 2).astype(np.float64), K, None, flags=cv2.SOLVEPNP_IPPE_SQUARE
        )
        if not ok:
            return None
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rvec)[0]
        T[:3, 3] = tvec.ravel()
        return T
    return None


def _align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector a onto unit vector b."""
    v = np.cross(a, b)
    c = float(a @ b)
    if c < -0.999999:
        axis = np.cross(a, [1.0, 0, 0]) if abs(a[0]) < 0.9 else np.cross(a, [0, 1.0, 0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


def adopts_tracked_grip(
    state: str, confidence: float, reference: float, arm_speed: float, of_reference: float
) -> bool:
    """Take the tracked tool pose as the new grip? Only when tracking is sure of the tool
    (``tracking``, at ``of_reference`` of its reference confidence or more) and the arm is
    still (joint speeds under 0.05 rad/s): a lagging estimate while moving would feed
    back into the goal."""
    return state == "tracking" and confidence >= of_reference * reference and arm_speed < 0.05


def clearance_lift(
    points_obj: np.ndarray,
    T_world_obj: list[np.ndarray],
    table_z: float,
    clearance: float,
    most: float = 0.2,
) -> float:
    """How far (m, at most ``most``) to raise the goal so that the held tool's lowest
    point (``points_obj``: (N, 3) in its frame) keeps ``clearance`` above the table at
    every pose of ``T_world_obj``: now (a turn just swung it down), along the way and at
    the goal."""
    low = min(float((points_obj @ T[:3, :3].T + T[:3, 3])[:, 2].min()) for T in T_world_obj)
    return float(np.clip(table_z + clearance - low, 0.0, most))


MarkerDecision = Literal["wait", "follow", "hold", "lost"]


@dataclass
class MarkerWatch:
    """Whether the servo may follow the marker pose it has, by that pose's age (s on the
    run's clock: now minus the capture time of the frame it was seen in).

    Never seen: ``wait`` (the first look is on its way) until ``lost_s`` after the
    start. Seen at most ``max_age_s`` ago: ``follow``. Older: ``hold`` (still), until it
    is ``lost_s`` old: ``lost``. A look that misses the marker because the arm or the
    held tool hides it (:meth:`hidden`) keeps the pose as fresh as that look, for at
    most ``hidden_max_s`` after the marker was last seen; later the pose ages as if
    unseen. ``held_s`` adds up the time spent holding, ``holds`` counts the times a
    hold began, ``longest_hidden_s`` is the longest stretch between two sightings
    bridged by hidden looks.
    """

    max_age_s: float
    lost_s: float
    started_t: float
    hidden_max_s: float = math.inf
    seen_t: float | None = None  # capture time of the newest frame that showed it
    kept_t: float | None = None  # capture time of the newest hidden look that counts
    held_s: float = 0.0
    holds: int = 0
    longest_hidden_s: float = 0.0
    # the last update's time and answer
    _last: tuple[float, MarkerDecision] | None = field(default=None, init=False, repr=False)

    def seen(self, t: float) -> None:
        """The marker was seen in a frame captured at ``t`` (s)."""
        if self.seen_t is not None and self.kept_t is not None:
            self.longest_hidden_s = max(self.longest_hidden_s, t - self.seen_t)
        self.seen_t = t if self.seen_t is None else max(self.seen_t, t)
        self.kept_t = None

    def hidden(self, t: float) -> None:
        """A frame captured at ``t`` (s) missed the marker behind the arm or the held
        tool: no sign it moved, so its pose stays fresh (within ``hidden_max_s``)."""
        if self.seen_t is None:
            return
        t = min(t, self.seen_t + self.hidden_max_s)
        self.kept_t = t if self.kept_t is None else max(self.kept_t, t)

    def unseen_for(self, now: float) -> float:
        """How long (s) the marker has not been seen: since the start when never."""
        return now - (self.started_t if self.seen_t is None else self.seen_t)

    def age(self, now: float) -> float:
        """The age (s) of the pose followed: since the marker was last seen or last
        hidden within ``hidden_max_s``; since the start when never seen."""
        if self.seen_t is None:
            return now - self.started_t
        return now - max(self.seen_t, self.kept_t if self.kept_t is not None else -math.inf)

    def update(self, now: float) -> MarkerDecision:
        """What to do at ``now``; call once per servo step."""
        age = self.age(now)
        if age > self.lost_s:
            decision: MarkerDecision = "lost"
        elif self.seen_t is None:
            decision = "wait"
        else:
            decision = "follow" if age <= self.max_age_s else "hold"
        if self._last is not None and self._last[1] == "hold":
            self.held_s += now - self._last[0]
        if decision == "hold" and (self._last is None or self._last[1] != "hold"):
            self.holds += 1
        self._last = (now, decision)
        return decision


def lost_message(watch: MarkerWatch, p: Any, now: float, camera_fault: str = "") -> str:
    """Why the servo gave the marker up at ``now``: which marker, which camera, how long
    unseen and what bounds it ran into (``p``: the servo's parameters)."""
    where = f"marker {p.marker_id} not seen by the {p.camera} camera"
    if watch.seen_t is not None:
        bounds = [f"marker_lost_s {p.marker_lost_s:g}"]
        if watch.kept_t is not None and p.marker_hidden_max_s is not None:
            bounds.append(
                f"hidden by the arm or the tool: marker_hidden_max_s {p.marker_hidden_max_s:g}"
            )
        where += f" for {watch.unseen_for(now):.1f} s ({'; '.join(bounds)})"
    return where + (f"; {camera_fault}" if camera_fault else "")


class ServoJob(SteppedJob):
    def __init__(self, b: Servo, p: Any) -> None:
        super().__init__("servo")
        self.b, self.p = b, p
        rt = b.rt
        self.robot = rt.service("robot")
        self.camera = rt.service("cameras")[p.camera]
        self.held = rt.belief.held
        self.tool = p.tool
        self.tip = np.asarray(p.tip, float)
        self.axis = np.asarray(p.axis, float) / np.linalg.norm(p.axis)
        self.T_world_marker: np.ndarray | None = None
        self.look: ThreadJob | None = None
        self.next_look = 0.0
        self.t0: float | None = None
        self.inside_since: float | None = None
        self.left_at: float | None = None
        self.recoveries: list[float] = []
        self.errors: list[tuple[float, float, float]] = []
        # simulation only: the same errors with the tool's true pose, for the metrics
        self.true_errors: list[tuple[float, float, float]] = []
        self.unrecovered = 0
        self.lifted_ticks = 0  # ticks with the goal raised for clearance
        self.adopted_ticks = 0  # ticks that took the tracked grip
        self.confidences: list[float] = []  # the tool's, each tick (for the summary)
        self.reference: float | None = None
        self.lifts: list[dict] = []  # episodes of raised goals: when, until, most (m)
        self._geometry: tuple[np.ndarray, float] | None = None  # the tool's points, table z
        self.watch: MarkerWatch | None = None  # made on the first step (its start time)
        self.holding = False  # the arm was stopped on a stale marker pose
        self.camera_fault = ""  # why the last look had no usable frame ('' when it had)
        self.camera_faults = 0  # looks without a usable frame
        self.occluded_looks = 0  # looks that missed the marker behind the arm or the tool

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

    def _look(self) -> tuple[float, np.ndarray | None, bool] | CameraFault:
        """(capture time, ``T_world_marker`` or None when not seen, whether a miss is
        explained by the arm or the held tool standing between the camera and where the
        marker was) of the camera's newest frame, or the camera fault that left nothing
        to look at."""
        try:
            f = check_image(self.camera.read())
        except CameraFault as exc:
            return exc
        T_cm = detect_marker(f.left, f.intrinsics.K, self.p.marker_id, self.p.marker_size)
        if T_cm is not None:
            return f.t, f.T_world_camera @ T_cm, False
        return f.t, None, self._marker_hidden_by_us(f)

    def _marker_hidden_by_us(self, frame: Any) -> bool:
        """Whether the marker's last known corners lie behind the arm or the held tool
        in ``frame``'s view: servoing the tool over a marker often hides it from a
        static camera, and that miss is no sign the marker moved."""
        M = self.T_world_marker
        if M is None:
            return False
        h = self.p.marker_size / 2
        corners = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]]) @ M[:3, :3].T
        corners = corners + M[:3, 3]
        q = self.robot.state().q
        width = self.b.rt.service("gripper").width()
        parts: list[tuple[np.ndarray, Any]] = list(robot_parts(self.robot.kin, q, width))
        geometry = self._tool_geometry()
        if geometry is not None and self.held is not None:
            T_tool = self.robot.kin.fk(q) @ self.held.T_tcp_obj
            parts.append((geometry[0] @ T_tool[:3, :3].T + T_tool[:3, 3], None))
        return hidden_behind(corners, parts, frame.T_world_camera, frame.intrinsics)

    def _take_look(self, look: ThreadJob) -> None:
        """A finished look's news: the marker's pose and when it was seen, or a fault."""
        res = look.result
        if res is None:
            return
        if isinstance(res, CameraFault):
            self.camera_fault = str(res)
            self.camera_faults += 1
            report_camera(self.b, self.p.camera, res)
            return
        self.camera_fault = ""
        report_camera(self.b, self.p.camera, None)
        t, T_world_marker, hidden_by_us = res
        if self.watch is None:
            return
        if T_world_marker is not None:
            self.T_world_marker = T_world_marker
            self.watch.seen(t)
        elif hidden_by_us:  # explained: the pose it had is kept (marker_hidden_max_s)
            self.occluded_looks += 1
            self.watch.hidden(t)

    def _lost_message(self, now: float) -> str:
        assert self.watch is not None
        return lost_message(self.watch, self.p, now, self.camera_fault)

    def _tool_pose(self) -> np.ndarray:
        """The tool in the world: tracked when tracking is sure, else from the grasp."""
        svc = self.b.rt.services.get("tracking")
        T_tcp = self.robot.kin.fk(self.robot.state().q)
        if svc is not None and svc.started:
            try:
                tr = svc.tracker.track(self.tool)
                speed = float(np.abs(self.robot.state().qd).max())
                self.confidences.append(tr.confidence)
                self.reference = tr.reference
                if adopts_tracked_grip(
                    tr.state, tr.confidence, tr.reference, speed, self.p.adopt_of_reference
                ):
                    self.held.T_tcp_obj = np.linalg.inv(T_tcp) @ tr.T_world_obj
                    self.adopted_ticks += 1
            except KeyError:
                pass
        return T_tcp @ self.held.T_tcp_obj

    def step(self, now: float) -> bool:
        p = self.p
        if self.t0 is None or self.watch is None:
            self.t0 = now
            hidden_max = math.inf if p.marker_hidden_max_s is None else p.marker_hidden_max_s
            self.watch = MarkerWatch(p.marker_max_age_s, p.marker_lost_s, now, hidden_max)
        if self.look is not None and self.look.state.done:
            self._take_look(self.look)
            self.look = None
        if self.look is None and now >= self.next_look:
            self.next_look = now + 1.0 / p.camera_hz
            self.look = ThreadJob("look for marker", lambda ctx: self._look())
            self.b.rt.jobs.add(self.look)
            self.look.start()
        decision = self.watch.update(now)
        if decision == "lost":
            self.robot.end_servo()
            raise JobFailed(self._lost_message(now))
        if decision == "wait":
            self.message = "looking for the marker"
            return False
        if decision == "hold":
            if not self.holding:  # no new targets: the arm comes to rest within its limits
                self.robot.end_servo()
                self.holding = True
            self.message = (
                f"holding still: marker {p.marker_id} last seen {self.watch.unseen_for(now):.2f} s "
                f"ago by the {p.camera} camera"
                + (f" ({self.camera_fault})" if self.camera_fault else "")
            )
            return self._end_if_due(now, inside=False)
        self.holding = False
        assert self.T_world_marker is not None
        M = self.T_world_marker
        goal_tip = M[:3, :3] @ np.asarray(p.offset) + M[:3, 3]
        goal_axis = M[:3, :3] @ (np.asarray(p.direction) / np.linalg.norm(p.direction))
        T_tool = self._tool_pose()
        axis_now = T_tool[:3, :3] @ self.axis
        tip_now = T_tool[:3, :3] @ self.tip + T_tool[:3, 3]
        err = float(np.linalg.norm(tip_now - goal_tip))
        ang = math.degrees(math.acos(np.clip(axis_now @ goal_axis, -1, 1)))
        self.errors.append((now, err, ang))
        T_true = self._true_tool_pose()
        if T_true is not None:
            tip_t = T_true[:3, :3] @ self.tip + T_true[:3, 3]
            ax_t = T_true[:3, :3] @ self.axis
            self.true_errors.append(
                (
                    now,
                    float(np.linalg.norm(tip_t - goal_tip)),
                    math.degrees(math.acos(np.clip(ax_t @ goal_axis, -1, 1))),
                )
            )
        R_goal = _align(axis_now, goal_axis) @ T_tool[:3, :3]
        T_goal = np.eye(4)
        T_goal[:3, :3] = R_goal
        T_goal[:3, 3] = goal_tip - R_goal @ self.tip
        q = self._goal_joints(T_goal, now)
        if q is not None:
            try:
                self.robot.servo(q)
            except PogsError as exc:  # the gate refused a sample or the arm faulted: stopped
                raise JobFailed(f"servo stopped: {exc}") from None
        inside = err < p.tolerance and ang < p.tolerance_deg
        if inside:
            if self.left_at is not None:
                self.recoveries.append(now - self.left_at)
                self.left_at = None
            self.inside_since = self.inside_since if self.inside_since is not None else now
        else:
            if self.inside_since is not None and self.left_at is None:
                self.left_at = now
            self.inside_since = None
        self.message = f"tip {err * 100:.1f} cm, axis {ang:.1f} deg from the goal"
        return self._end_if_due(now, inside)

    def _end_if_due(self, now: float, inside: bool) -> bool:
        """After ``duration_s``: stop, and succeed when the tip ended inside the tolerance."""
        assert self.t0 is not None
        self.progress = min(1.0, (now - self.t0) / self.p.duration_s)
        if now - self.t0 < self.p.duration_s:
            return False
        self.robot.end_servo()
        if self.left_at is not None:
            self.unrecovered += 1
        self.result = self.summary(inside)
        refused, self.robot.servo_error = self.robot.servo_error, None
        if refused is not None:  # stopped on its own since the last target: not a success
            raise JobFailed(f"servo stopped: {refused}")
        if not inside:
            raise JobFailed(f"servo ended off target: {self.message}")
        return True

    def _goal_joints(self, T_goal: np.ndarray, now: float) -> np.ndarray | None:
        """The joints that put the tool at ``T_goal``, raised where the held tool would
        come within ``clearance`` of the table now, on the way or there (the servo moves
        in joint space: the way is sampled on the line from here to the goal's joints);
        None (hold) when unreachable."""
        kin, T_tcp_obj = self.robot.kin, self.held.T_tcp_obj
        q_now = self.robot.state().q
        try:
            q = kin.ik_nearest(T_goal @ np.linalg.inv(T_tcp_obj), q_now)
        except Exception as exc:  # unreachable goal: hold, keep trying
            self.message = f"goal unreachable: {exc}"
            return None
        geometry = self._tool_geometry()
        if geometry is None or self.p.clearance <= 0:
            return q
        way = [kin.fk(q_now + s * (q - q_now)) @ T_tcp_obj for s in (0.0, 0.25, 0.5, 0.75)]
        lift = clearance_lift(geometry[0], [*way, T_goal], geometry[1], self.p.clearance)
        if lift <= 0:
            return q
        self.lifted_ticks += 1  # the error stays measured against the goal as asked
        last = self.lifts[-1] if self.lifts else None
        if last is not None and now - last["until"] < 0.2:
            last["until"], last["most"] = now, max(last["most"], lift)
        else:
            self.lifts.append({"t": now, "until": now, "most": lift})
        raised = T_goal.copy()
        raised[2, 3] += lift
        try:
            return kin.ik_nearest(raised @ np.linalg.inv(T_tcp_obj), q_now)
        except Exception as exc:
            self.message = f"raised goal unreachable: {exc}"
            return None

    def _true_tool_pose(self) -> np.ndarray | None:
        svc = self.b.rt.services.get("tracking")
        if svc is None or svc.truth is None:
            return None
        return svc.truth().get(self.tool)

    def summary(self, inside: bool) -> dict:
        """Metrics: the tracked series' recoveries; per perturbation (from the human
        behaviours' records) judged on the true errors in simulation, else the tracked."""
        from pogs_bt.viz.servo_recovery import recoveries

        series = self.true_errors or self.errors
        t_end = series[-1][0] if series else 0.0
        per = recoveries(
            series,
            self.b.rt.metrics.get("perturbations", []),
            t_end,
            self.p.tolerance,
            self.p.tolerance_deg,
        )
        out = {
            "recoveries_s": [round(r, 3) for r in self.recoveries],
            "unrecovered": self.unrecovered,
            "final_inside": inside,
            "mean_error_cm": (
                round(100 * float(np.mean([e[1] for e in self.errors])), 2) if self.errors else None
            ),
            "judged_on": "true" if self.true_errors else "tracked",
            "clearance_lifted_ticks": self.lifted_ticks,
            "tracked_grip_adopted_ticks": self.adopted_ticks,
            "ticks": len(self.errors),
            "tool_confidence_median": (
                round(float(np.median(self.confidences)), 3) if self.confidences else None
            ),
            "tool_reference_confidence": (
                None if self.reference is None else round(float(self.reference), 3)
            ),
            "max_clearance_lift_cm": round(
                100 * max((e["most"] for e in self.lifts), default=0.0), 2
            ),
            "clearance_lifts": [  # when, to line up with the run's events
                {
                    "t": round(e["t"], 2),
                    "until": round(e["until"], 2),
                    "cm": round(100 * e["most"], 1),
                }
                for e in self.lifts[:40]
            ],
            "perturbations": per,
            # holding still on a marker pose older than marker_max_age_s
            "marker_held_s": round(self.watch.held_s, 3) if self.watch else 0.0,
            "marker_holds": self.watch.holds if self.watch else 0,
            "marker_longest_hidden_s": round(self.watch.longest_hidden_s, 3) if self.watch else 0.0,
            "camera_faults": self.camera_faults,  # looks without a usable frame
            "marker_hidden_by_arm_or_tool_looks": self.occluded_looks,
        }
        if self.true_errors:
            out["mean_true_error_cm"] = round(
                100 * float(np.mean([e[1] for e in self.true_errors])), 2
            )
        return out

    def cancel(self) -> None:
        self.robot.end_servo()
        super().cancel()


@behavior
class Servo(JobBehaviour):
    type_name = "servo"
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


@behavior
class HumanTurnTool(PogsBehaviour):
    type_name = "human_turn_tool"
    summary = "Simulation: the human turns the held tool in the gripper by an angle (deg)."

    class Params(NodeParams):
        angle_deg: float = Field(description="Turn about the grasp axis, deg (sign: direction).")

    def initialise(self) -> None:
        w = self.rt.world
        self._end = 0.0
        if getattr(w, "held", None) is None:
            self._error = "nothing is held in the simulator"
            return
        self._error = ""
        self._end = w.human.turn_in_gripper(
            w.held,
            w.T_tcp_held,
            math.radians(self.params().angle_deg),
            self.rt.clock.now(),
            w.set_held_offset,
        )
        self.emit("human_turn_tool", angle_deg=self.params().angle_deg)
        self.rt.metrics.setdefault("perturbations", []).append(
            {"t": self.rt.clock.now(), "kind": "turn_tool", "angle_deg": self.params().angle_deg}
        )

    def update(self) -> Status:
        if self._error:
            self.feedback_message = self._error
            return Status.FAILURE
        return Status.RUNNING if self.rt.clock.now() < self._end else Status.SUCCESS


@behavior
class HumanMoveTarget(PogsBehaviour):
    type_name = "human_move_target"
    summary = "Simulation: the human moves the servo target (tier 1 in the plane, 2 in 3D)."

    class Params(NodeParams):
        label: str = Field("platform", description="True label of the target object.")
        tier: int = Field(1, ge=1, le=2, description="1: slide and turn; 2: also lift and tilt.")

    def initialise(self) -> None:
        self._end = self.rt.world.perturb_target(self.params().label, self.params().tier)
        self.emit("human_move_target", tier=self.params().tier)
        self.rt.metrics.setdefault("perturbations", []).append(
            {"t": self.rt.clock.now(), "kind": "move_target", "tier": self.params().tier}
        )

    def update(self) -> Status:
        return Status.RUNNING if self.rt.clock.now() < self._end else Status.SUCCESS
