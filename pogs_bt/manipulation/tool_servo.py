"""Tool servoing: keep a held tool's tip on a target given as a marker pose.

Each step the goal is the tip at ``offset`` in the marker's frame with the tool axis
along ``direction`` (in the marker's frame), the rotation about the tool axis left free
(the nearest to now). The tool's pose in the hand comes from tracking where tracking is
sure of it (so a tool turned in the gripper is corrected for), and the arm follows the
IK of the goal through online ruckig (``robot.servo``), always within limits. Each time
the tip leaves the tolerance (a perturbation), the time until it is back is recorded.

Two rules keep the servo honest about what it does not see well (the marker's
freshness is the third, :mod:`pogs_bt.manipulation.marker_watch`):

* the tracked grip is adopted only while tracking is sure *for this tool*
  (:func:`adopts_tracked_grip`): how well a tool's render matches its view differs
  from tool to tool, so the bar is a fraction of the tool's own reference confidence;
* the goal is raised while the held tool's lowest point, at its pose now, on the way
  or at the goal, is closer than ``clearance`` to the table (:func:`clearance_lift`):
  a turn of the tool in the fingers can swing part of it down by as much as its margin
  above the table.

Poses are 4x4 matrices in the world frame unless named otherwise (``T_tcp_obj``: the
tool in the TCP's frame); metres, degrees for the axis error, seconds.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from pogs_bt.errors import PogsError
from pogs_bt.jobs import JobFailed
from pogs_bt.motion.robot_shape import robot_parts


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


ErrorSeries = list[tuple[float, float, float]]
"""Errors over time: (time s, tip to goal m, tool axis to goal axis deg)."""


@dataclass
class ServoAim:
    """One step's goal for the tip and the tool axis, and where the tool is believed
    (world; ``err`` m, ``ang`` deg from the goal)."""

    goal_tip: np.ndarray
    goal_axis: np.ndarray
    T_world_tool: np.ndarray
    axis_now: np.ndarray
    err: float
    ang: float


class ToolServo:
    """The servo's control, one step at a time: :meth:`measure` the goal from the marker
    pose and the error, then :meth:`command` the arm and keep the inside / recovery
    bookkeeping; :meth:`summary` at the end.

    ``p``: the ``servo`` behaviour's parameters; ``robot``: the arm; ``held``: the grip
    (its ``T_tcp_obj`` is replaced when the tracked grip is adopted); ``tracked_tool``:
    the tool's track now (``state``, ``confidence``, ``reference``, ``T_world_obj``) or
    None without tracking; ``tool_geometry``: the tool's points in its own frame and the
    table's height, or None (no clearance rule then).
    """

    def __init__(
        self,
        p: Any,
        robot: Any,
        held: Any,
        tracked_tool: Callable[[], Any | None],
        tool_geometry: Callable[[], tuple[np.ndarray, float] | None],
    ) -> None:
        self.p, self.robot, self.held = p, robot, held
        self.tracked_tool, self.tool_geometry = tracked_tool, tool_geometry
        self.tip = np.asarray(p.tip, float)  # in the tool's frame, m
        self.axis = np.asarray(p.axis, float) / np.linalg.norm(p.axis)  # in its frame
        self.message = ""
        self.inside_since: float | None = None
        self.left_at: float | None = None  # when the tip last left the tolerance
        self.recoveries: list[float] = []  # s from leaving the tolerance to back inside
        self.errors: ErrorSeries = []  # against the tool pose the servo believes
        self.unrecovered = 0
        self.lifted_ticks = 0  # ticks with the goal raised for clearance
        self.adopted_ticks = 0  # ticks that took the tracked grip
        self.confidences: list[float] = []  # the tool's, each tick (for the summary)
        self.reference: float | None = None
        self.lifts: list[dict] = []  # episodes of raised goals: when, until, most (m)

    def tool_pose(self) -> np.ndarray:
        """``T_world_tool``: tracked when tracking is sure, else from the grasp."""
        T_tcp = self.robot.kin.fk(self.robot.state().q)
        tr = self.tracked_tool()
        if tr is not None:
            speed = float(np.abs(self.robot.state().qd).max())
            self.confidences.append(tr.confidence)
            self.reference = tr.reference
            if adopts_tracked_grip(
                tr.state, tr.confidence, tr.reference, speed, self.p.adopt_of_reference
            ):
                self.held.T_tcp_obj = np.linalg.inv(T_tcp) @ tr.T_world_obj
                self.adopted_ticks += 1
        return T_tcp @ self.held.T_tcp_obj

    def measure(self, now: float, T_world_marker: np.ndarray) -> ServoAim:
        """The goal at ``now`` from the marker pose, and the tool's error from it (kept
        in :attr:`errors`)."""
        p, M = self.p, T_world_marker
        goal_tip = M[:3, :3] @ np.asarray(p.offset) + M[:3, 3]
        goal_axis = M[:3, :3] @ (np.asarray(p.direction) / np.linalg.norm(p.direction))
        T_tool = self.tool_pose()
        axis_now = T_tool[:3, :3] @ self.axis
        tip_now = T_tool[:3, :3] @ self.tip + T_tool[:3, 3]
        err = float(np.linalg.norm(tip_now - goal_tip))
        ang = math.degrees(math.acos(np.clip(axis_now @ goal_axis, -1, 1)))
        self.errors.append((now, err, ang))
        return ServoAim(goal_tip, goal_axis, T_tool, axis_now, err, ang)

    def command(self, now: float, aim: ServoAim) -> bool:
        """Send the arm towards ``aim``'s goal (raised for clearance where needed; held
        where unreachable) and note whether the tip is inside the tolerance (returned)."""
        p = self.p
        R_goal = _align(aim.axis_now, aim.goal_axis) @ aim.T_world_tool[:3, :3]
        T_goal = np.eye(4)
        T_goal[:3, :3] = R_goal
        T_goal[:3, 3] = aim.goal_tip - R_goal @ self.tip
        q = self.goal_joints(T_goal, now)
        if q is not None:
            try:
                self.robot.servo(q)
            except PogsError as exc:  # the gate refused a sample or the arm faulted: stopped
                raise JobFailed(f"servo stopped: {exc}") from None
        inside = aim.err < p.tolerance and aim.ang < p.tolerance_deg
        if inside:
            if self.left_at is not None:
                self.recoveries.append(now - self.left_at)
                self.left_at = None
            self.inside_since = self.inside_since if self.inside_since is not None else now
        else:
            if self.inside_since is not None and self.left_at is None:
                self.left_at = now
            self.inside_since = None
        self.message = f"tip {aim.err * 100:.1f} cm, axis {aim.ang:.1f} deg from the goal"
        return inside

    def goal_joints(self, T_goal: np.ndarray, now: float) -> np.ndarray | None:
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
        geometry = self.tool_geometry()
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

    def bodies(self, gripper: Any) -> list[tuple[np.ndarray, Any]]:
        """The arm (with ``gripper``'s fingers as open as they are) and the held tool,
        where they are now: what may hide the marker from a camera."""
        q = self.robot.state().q
        width = gripper.width()
        parts: list[tuple[np.ndarray, Any]] = list(robot_parts(self.robot.kin, q, width))
        geometry = self.tool_geometry()
        if geometry is not None and self.held is not None:
            T_tool = self.robot.kin.fk(q) @ self.held.T_tcp_obj
            parts.append((geometry[0] @ T_tool[:3, :3].T + T_tool[:3, 3], None))
        return parts

    def finish(self) -> None:
        """At the end: a tip still outside the tolerance counts as unrecovered."""
        if self.left_at is not None:
            self.unrecovered += 1

    def summary(self, inside: bool, perturbations: list[dict]) -> dict:
        """Metrics: the recoveries, the errors, the two rules' counts, and per
        perturbation (``perturbations``: the records of who moved what, when) the
        recovery judged on the errors against the believed tool pose (``tracked``)."""
        from pogs_bt.viz.servo_recovery import recoveries

        judged_on, series = "tracked", self.errors
        t_end = series[-1][0] if series else 0.0
        per = recoveries(series, perturbations, t_end, self.p.tolerance, self.p.tolerance_deg)
        return {
            "recoveries_s": [round(r, 3) for r in self.recoveries],
            "unrecovered": self.unrecovered,
            "final_inside": inside,
            "mean_error_cm": (
                round(100 * float(np.mean([e[1] for e in self.errors])), 2) if self.errors else None
            ),
            "judged_on": judged_on,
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
        }
