"""The scan: move the wrist camera through planned views, capture, fuse, save a dataset.

One :class:`ScanJob` (a stepped job, so the arm moves on the run's clock) runs the
stages: plan the views (on a worker thread), then for each view move there, let the
arm settle, capture a stereo frame (rendering/stereo matching on a worker thread, so
in simulation the clock holds still meanwhile); then the static camera; then fuse the
depth into ``points.ply`` and write ``transforms.json``. Camera poses come from
forward kinematics and the hand-eye transform, never from the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pogs_bt.jobs import Job, JobFailed, JobState, SteppedJob, ThreadJob
from pogs_bt.motion.safety import SafetyViolation
from pogs_bt.motion.trajectory import PlanningError
from pogs_bt.perception.cameras import CameraFault, StereoFrame
from pogs_bt.perception.frame_checks import check_image
from pogs_bt.perception.fusion import FusionSettings, fuse
from pogs_bt.perception.masks import MaskSource, TabletopMasks
from pogs_bt.perception.scan_plan import ScanPlan, plan_scan
from pogs_bt.perception.splat.dataset import (
    write_frame_files,
    write_ignore,
    write_masks,
    write_transforms,
)
from pogs_bt.perception.splat.ply import write_points


@dataclass
class ScanSettings:
    n_views: int = 35
    radius: float = 0.45
    elevation_deg: tuple[float, float] = (35.0, 75.0)
    centre: tuple[float, float, float] = (-0.55, 0.0, 0.05)
    settle_s: float = 0.2
    speed_scale: float | None = None
    include_static: bool = True
    fusion: FusionSettings = field(default_factory=FusionSettings)
    # instance masks per view for the grouping field: a detector run on every capture,
    # "tabletop" (label-free, from depth above the fused table plane), or None
    masks: MaskSource | str | None = None


@dataclass
class ScanResult:
    dataset: Path
    views: int
    dropped: int
    points: int
    stats: dict[str, Any]


def self_pixels(frame: StereoFrame) -> np.ndarray | None:
    """Pixels showing the robot itself (the wrist camera sees the fingers), or None.

    A camera that knows them gives a mask image through ``frame.extras['self_mask']``:
    a real wrist camera a fixed one (the fingers sit still in its view), the simulator
    the robot's pixels of each frame.
    """
    if "self_mask" in frame.extras:
        return np.asarray(frame.extras["self_mask"], bool)
    return None


def capture(camera: Any, max_age_s: float | None = None) -> StereoFrame:
    """The camera's newest frame for the dataset: at most ``max_age_s`` old (s; default
    the camera's timeout) and neither black nor saturated, else a JobFailed naming the
    camera (a stale or blind view would poison the scene model)."""
    try:
        return check_image(camera.read(max_age_s))
    except CameraFault as exc:
        raise JobFailed(str(exc)) from None


class ScanJob(SteppedJob):
    def __init__(
        self,
        robot: Any,
        cameras: dict[str, Any],
        out: Path,
        settings: ScanSettings,
        track: Any = None,
    ) -> None:
        super().__init__("scan")
        self.robot, self.cameras, self.out, self.s = robot, cameras, Path(out), settings
        self.track = track  # JobTracker, so sub-jobs hold simulated time while they compute
        self.stage = "plan"
        self.sub: Job | None = None
        self.plan: ScanPlan | None = None
        self.index = 0
        self.settle_until = 0.0
        self.frames: list[dict] = []
        self.poses: list[np.ndarray] = []
        self.views: list[tuple] = []

    def _start(self, job: Job) -> None:
        self.sub = job
        if self.track is not None:
            self.track.add(job)
        job.start()

    def _sub_state(self, now: float) -> JobState:
        assert self.sub is not None
        state = self.sub.poll_at(now) if isinstance(self.sub, SteppedJob) else self.sub.poll()
        if state is JobState.FAILED:
            raise JobFailed(f"scan {self.stage}: {self.sub.message}")
        return state

    def cancel(self) -> None:
        if self.sub is not None and not self.sub.state.done:
            self.sub.cancel()
        super().cancel()

    def step(self, now: float) -> bool:
        if self.stage == "plan":
            if self.sub is None:
                q0 = self.robot.state().q
                kin, limits = self.robot.kin, self.robot.planner.limits
                self._start(
                    ThreadJob(
                        "plan views",
                        lambda ctx: plan_scan(
                            kin,
                            limits,
                            np.asarray(self.s.centre),
                            q0,
                            self.s.n_views,
                            self.s.radius,
                            self.s.elevation_deg,
                            self.robot.planner.finger_half_width,
                        ),
                    )
                )
                self.message = "planning views"
                return False
            if self._sub_state(now) is not JobState.SUCCEEDED:
                return False
            self.plan = self.sub.result
            if not self.plan.views:
                raise JobFailed("scan: no planned view is reachable; move the centre or the radius")
            self.stage, self.sub = "move", None
        if self.stage == "move":
            view = self.plan.views[self.index]
            if self.sub is None:
                planner = self.robot.planner
                if self.s.speed_scale:
                    planner = planner.scaled(self.s.speed_scale)
                try:
                    traj = planner.joint_move(self.robot.state().q, view.q)
                except (PlanningError, SafetyViolation) as exc:
                    raise JobFailed(f"scan view {self.index + 1}: {exc}") from None
                self._start(self.robot.execute(traj, name=f"scan view {self.index + 1}"))
            if self._sub_state(now) is not JobState.SUCCEEDED:
                self.message = f"moving to view {self.index + 1}/{len(self.plan.views)}"
                self.progress = self.index / (len(self.plan.views) + 2)
                return False
            self.stage, self.sub, self.settle_until = "capture", None, now + self.s.settle_s
        if self.stage == "capture":
            if now < self.settle_until:
                return False
            if self.sub is None:
                cam = self.cameras["wrist"]
                q = self.robot.state().q
                # the pose from kinematics (not the sim's), with the driver's rectification
                T = self.robot.kin.fk_camera(q) @ getattr(cam, "T_physical_frame", np.eye(4))
                # a frame from before the arm came to rest would get this view's pose
                age = self.s.settle_s + 1.0 / cam.fps
                self._start(ThreadJob("capture", lambda ctx: (capture(cam, age), T)))
            if self._sub_state(now) is not JobState.SUCCEEDED:
                return False
            frame, T = self.sub.result
            self._record(frame, T)
            self.index += 1
            self.sub = None
            if self.index < len(self.plan.views):
                self.stage = "move"
                return False
            self.stage = "static" if self.s.include_static and "static" in self.cameras else "fuse"
        if self.stage == "static":
            if self.sub is None:
                cam = self.cameras["static"]
                self._start(
                    ThreadJob("capture static", lambda ctx: (capture(cam), cam.T_world_camera()))
                )
            if self._sub_state(now) is not JobState.SUCCEEDED:
                return False
            self._record(*self.sub.result)
            self.stage, self.sub = "fuse", None
        if self.stage == "fuse":
            if self.sub is None:
                self.message = "fusing depth"
                self._start(ThreadJob("fuse", lambda ctx: self._fuse()))
            if self._sub_state(now) is not JobState.SUCCEEDED:
                return False
            fused = self.sub.result
            write_points(self.out / "points.ply", fused.points, fused.colours)
            first = self.frames[0]
            K = np.array(
                [[first["fl_x"], 0, first["cx"]], [0, first["fl_y"], first["cy"]], [0, 0, 1]]
            )
            path = write_transforms(
                self.out,
                self.frames,
                K,
                first["w"],
                first["h"],
                self.poses,
                "points.ply",
                extra={
                    "source": "pogs-bt scan",
                    "table_plane": [float(x) for x in fused.plane],
                    "masks": self._mask_kind(),
                },
            )
            self.result = ScanResult(
                path.parent,
                len(self.plan.views),
                len(self.plan.dropped),
                len(fused.points),
                fused.stats,
            )
            self.message = f"{len(self.frames)} frames, {len(fused.points)} points"
            self.progress = 1.0
            return True
        return False

    def _record(self, frame: Any, T: np.ndarray) -> None:
        depth = frame.depth
        if depth is None:
            raise JobFailed(
                f"camera {frame.camera} gives no depth; set world.depth: stereo or sensor"
            )
        i = len(self.frames)
        ignore = self_pixels(frame)
        if ignore is not None:
            depth = np.where(ignore, 0.0, depth).astype(np.float32)
        entry = write_frame_files(self.out, i, frame.left, depth)
        if ignore is not None:
            entry.update(write_ignore(self.out, i, ignore))
        K = frame.intrinsics
        entry.update(
            {
                "fl_x": K.fx,
                "fl_y": K.fy,
                "cx": K.cx,
                "cy": K.cy,
                "w": K.width,
                "h": K.height,
                "camera": frame.camera,
                "t": frame.t,
            }
        )
        if isinstance(self.s.masks, MaskSource):
            dets = self.s.masks.detect(frame)
            entry.update(write_masks(self.out, i, [d.mask for d in dets], [d.label for d in dets]))
        self.frames.append(entry)
        self.poses.append(T)
        self.views.append((depth, frame.left, K.K, T))

    def _fuse(self) -> Any:
        fused = fuse(self.views, self.s.fusion)
        if self.s.masks == "tabletop":
            self._tabletop_masks(fused.plane)
        return fused

    def _mask_kind(self) -> str:
        m = self.s.masks
        return "none" if m is None else m if isinstance(m, str) else type(m).__name__

    def _tabletop_masks(self, plane: np.ndarray) -> None:
        """Label-free masks once the table plane is known (runs on the fuse worker's result)."""
        source = TabletopMasks(plane)
        from pogs_bt.perception.cameras import Intrinsics

        for i, (depth, rgb, K, T) in enumerate(self.views):
            intr = Intrinsics(depth.shape[1], depth.shape[0], K[0, 0], K[1, 1], K[0, 2], K[1, 2])
            frame = StereoFrame(0.0, rgb, rgb, intr, 0.0, T, depth)
            dets = source.detect(frame)
            self.frames[i].update(
                write_masks(self.out, i, [d.mask for d in dets], [""] * len(dets))
            )
