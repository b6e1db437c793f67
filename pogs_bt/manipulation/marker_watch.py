"""Seeing the servo's target: an ArUco marker found in a camera frame, whether a miss is
explained by the arm or the held tool standing in the way, and whether the marker pose
the servo has is fresh enough to follow.

A marker pose older than ``max_age_s`` (the marker unseen, the camera stopped or
blind) makes the arm hold still; unseen for ``lost_s``, the servo gives up, naming the
marker and the camera; seen again before that, it carries on. A look that misses the
marker where the arm or the held tool stands between the camera and the marker's last
known corners (:func:`~pogs_bt.perception.occlusion.hidden_behind`) is explained, not
stale: servoing the tool over the marker hides it from a static camera for most of an
episode, and the pose it had is kept, for at most ``hidden_max_s`` after it was last
seen. Times are seconds on the run's clock; poses are 4x4 matrices, metres.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import cv2
import numpy as np

from pogs_bt.jobs import ThreadJob
from pogs_bt.perception.cameras import CameraFault
from pogs_bt.perception.frame_checks import check_image
from pogs_bt.perception.occlusion import hidden_behind


def _marker_corners(size: float) -> np.ndarray:
    """A square marker's corners ((4, 3), m) in its own frame, in ArUco's order."""
    h = size / 2
    return np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], np.float64)


def detect_marker(
    rgb: np.ndarray, K: np.ndarray, marker_id: int, size: float, dictionary: str = "DICT_4X4_50"
) -> np.ndarray | None:
    """``T_camera_marker`` of the marker with ``marker_id`` (side ``size``, m) in an RGB or
    grey image taken with intrinsics ``K``, or None when not seen."""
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
        ok, rvec, tvec = cv2.solvePnP(
            _marker_corners(size),
            c.reshape(4, 2).astype(np.float64),
            K,
            None,
            flags=cv2.SOLVEPNP_IPPE_SQUARE,
        )
        if not ok:
            return None
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rvec)[0]
        T[:3, 3] = tvec.ravel()
        return T
    return None


Look = tuple[float, np.ndarray | None, bool]
"""A look's news: (capture time s, ``T_world_marker`` or None when not seen, whether a
miss is explained by the arm or the held tool hiding the marker)."""


@dataclass
class MarkerCamera:
    """Looks for the marker in ``camera``'s newest frame. ``bodies`` gives the shapes
    that may stand between the camera and the marker now (world points, each with its
    shape as :func:`~pogs_bt.perception.occlusion.hidden_behind` takes it)."""

    camera: Any
    marker_id: int
    size: float  # the marker's side, m
    bodies: Callable[[], list[tuple[np.ndarray, Any]]]

    def look(self, T_world_marker: np.ndarray | None) -> Look | CameraFault:
        """The news of the newest frame (``T_world_marker``: the pose last seen, or
        None), or the camera fault that left nothing to look at."""
        try:
            f = check_image(self.camera.read())
        except CameraFault as exc:
            return exc
        T_cm = detect_marker(f.left, f.intrinsics.K, self.marker_id, self.size)
        if T_cm is not None:
            return f.t, f.T_world_camera @ T_cm, False
        return f.t, None, self.hidden(f, T_world_marker)

    def hidden(self, frame: Any, T_world_marker: np.ndarray | None) -> bool:
        """Whether the marker's last known corners lie behind one of the bodies in
        ``frame``'s view: such a miss is no sign the marker moved."""
        M = T_world_marker
        if M is None:
            return False
        corners = _marker_corners(self.size) @ M[:3, :3].T + M[:3, 3]
        return hidden_behind(corners, self.bodies(), frame.T_world_camera, frame.intrinsics)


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


class MarkerLooks:
    """The marker as the servo knows it: a look in a thread (``camera``) every
    ``period_s`` (s), each finished look's news taken in: the newest pose, the watch's
    sightings and explained misses, the camera's faults (each look's frame, or its
    fault, goes to ``on_camera``). ``jobs``: where the look jobs are registered.
    ``watch`` is made by the servo on its first step (its start time)."""

    def __init__(
        self,
        camera: MarkerCamera,
        period_s: float,
        jobs: Any,
        on_camera: Callable[[CameraFault | None], None],
    ) -> None:
        self.camera, self.period_s, self.jobs, self.on_camera = camera, period_s, jobs, on_camera
        self.T_world_marker: np.ndarray | None = None
        self.look: ThreadJob | None = None
        self.next_look = 0.0
        self.watch: MarkerWatch | None = None
        self.camera_fault = ""  # why the last look had no usable frame ('' when it had)
        self.camera_faults = 0  # looks without a usable frame
        self.occluded_looks = 0  # looks that missed the marker behind the arm or the tool

    def poll(self, now: float) -> None:
        """Take in a finished look's news; start the next look when it is due."""
        if self.look is not None and self.look.state.done:
            self.take(self.look)
            self.look = None
        if self.look is None and now >= self.next_look:
            self.next_look = now + self.period_s
            self.look = ThreadJob(
                "look for marker", lambda ctx: self.camera.look(self.T_world_marker)
            )
            self.jobs.add(self.look)
            self.look.start()

    def take(self, look: ThreadJob) -> None:
        """A finished look's news: the marker's pose and when it was seen, or a fault."""
        res = look.result
        if res is None:
            return
        if isinstance(res, CameraFault):
            self.camera_fault = str(res)
            self.camera_faults += 1
            self.on_camera(res)
            return
        self.camera_fault = ""
        self.on_camera(None)
        t, T_world_marker, hidden_by_us = res
        if self.watch is None:
            return
        if T_world_marker is not None:
            self.T_world_marker = T_world_marker
            self.watch.seen(t)
        elif hidden_by_us:  # explained: the pose it had is kept (marker_hidden_max_s)
            self.occluded_looks += 1
            self.watch.hidden(t)

    def summary(self) -> dict:
        """Metrics: holding still on a stale marker pose (total s, times), the longest
        stretch bridged by hidden looks (s), looks without a usable frame, explained
        misses."""
        watch = self.watch
        return {
            "marker_held_s": round(watch.held_s, 3) if watch else 0.0,
            "marker_holds": watch.holds if watch else 0,
            "marker_longest_hidden_s": round(watch.longest_hidden_s, 3) if watch else 0.0,
            "camera_faults": self.camera_faults,
            "marker_hidden_by_arm_or_tool_looks": self.occluded_looks,
        }
