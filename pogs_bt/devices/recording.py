"""Recording what a run's cameras saw and where the arm was, to replay it later.

``world: {record: true}`` (any backend) writes ``recording/`` in the run directory:

* ``manifest.json``: the format version, the mission, the cameras (intrinsics,
  baseline) and the robot's model;
* ``cameras/<name>/index.jsonl``: one line per frame the run's consumers were handed
  (latest-only, so exactly the frames that were used): ``t`` (s, run clock), ``stem``,
  ``T_world_camera`` (4x4, the frame's camera), with ``<stem>_left.png``,
  ``<stem>_right.png`` (lossless RGB), ``<stem>_depth.npz`` (float32 m, 0 = none) and,
  where the camera knows the robot's own pixels, ``<stem>_self.png``;
* ``joints.jsonl``: ``t``, the arm's joints ``q`` (rad) and the gripper's ``width`` (m)
  every tick.

The run's domain events are in its ``events.jsonl`` beside. :mod:`pogs_bt.devices.replay`
plays a recording back through the same perception.
"""

from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pogs_bt.perception.cameras import Camera, StereoFrame

FORMAT_VERSION = 1
MANIFEST = "manifest.json"
JOINTS = "joints.jsonl"
INDEX = "index.jsonl"


def _intrinsics(camera: Any) -> dict[str, float]:
    K = camera.intrinsics
    return {"width": K.width, "height": K.height, "fx": K.fx, "fy": K.fy, "cx": K.cx, "cy": K.cy}


class RecordingCamera(Camera):
    """A camera that writes every frame it hands out (once per frame) to ``folder``; in
    all else the camera it wraps."""

    def __init__(self, camera: Camera, folder: Path) -> None:
        self.inner = camera
        self.name, self.intrinsics, self.baseline = camera.name, camera.intrinsics, camera.baseline
        self.fps, self.timeout_s = camera.fps, camera.timeout_s
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)
        self._index = (folder / INDEX).open("w", encoding="utf-8")
        self._written: float | None = None
        self._lock = threading.Lock()
        self.frames = 0

    def T_world_camera(self) -> np.ndarray:
        return self.inner.T_world_camera()

    def newest_t(self) -> float | None:
        return self.inner.newest_t()

    def read(self, timeout_s: float | None = None) -> StereoFrame:
        frame = self.inner.read(timeout_s)
        with self._lock:
            if self._index.closed:  # the run has ended: nothing more is recorded
                return frame
            if self._written is None or frame.t > self._written:
                self._write(frame)
                self._written = frame.t
        return frame

    def _write(self, frame: StereoFrame) -> None:
        stem = f"{self.frames:06d}"
        cv2.imwrite(
            str(self.folder / f"{stem}_left.png"), cv2.cvtColor(frame.left, cv2.COLOR_RGB2BGR)
        )
        cv2.imwrite(
            str(self.folder / f"{stem}_right.png"), cv2.cvtColor(frame.right, cv2.COLOR_RGB2BGR)
        )
        if frame.depth is not None:
            np.savez_compressed(
                self.folder / f"{stem}_depth.npz", depth=frame.depth.astype(np.float32)
            )
        self_mask = frame.extras.get("self_mask")
        if self_mask is not None:  # the robot's own pixels, where the camera knows them
            mask = np.asarray(self_mask, np.uint8) * 255
            cv2.imwrite(str(self.folder / f"{stem}_self.png"), mask)
        line = {
            "t": frame.t,
            "stem": stem,
            "T_world_camera": np.asarray(frame.T_world_camera, float).tolist(),
            "depth": frame.depth is not None,
            "self_mask": self_mask is not None,
        }
        self._index.write(json.dumps(line) + "\n")
        self._index.flush()
        self.frames += 1

    def finish(self) -> None:
        """Close the index: frames read after this are not recorded."""
        with self._lock:
            if not self._index.closed:
                self._index.close()


class Recorder:
    """Records a run's cameras and joints into ``folder`` (see the module docstring)."""

    def __init__(self, world: Any, runtime: Any, folder: Path) -> None:
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)
        cameras = getattr(world, "cameras", None) or {}
        self.cameras = {n: RecordingCamera(c, folder / "cameras" / n) for n, c in cameras.items()}
        if cameras:  # every behaviour reads through the recorder (the world keeps its own)
            runtime.services["cameras"] = dict(self.cameras)
        self.robot = getattr(world, "robot", None)
        self.gripper = getattr(world, "gripper", None)
        self._joints = (folder / JOINTS).open("w", encoding="utf-8")
        self._ticks = 0
        settings = getattr(world, "robot_settings", None)
        manifest = {
            "format_version": FORMAT_VERSION,
            "mission": getattr(runtime.mission, "name", ""),
            "robot_model": getattr(settings, "model", None),
            "cameras": {
                n: {"intrinsics": _intrinsics(c), "baseline": c.baseline, "fps": c.fps}
                for n, c in self.cameras.items()
            },
        }
        (folder / MANIFEST).write_text(json.dumps(manifest, indent=1), encoding="utf-8")
        runtime.tickers.append(self.tick)
        runtime.finalizers.append(self.close)

    def tick(self, now: float) -> None:
        """Note the joints and the gripper's opening at ``now`` (s, run clock); a device
        that cannot be read now is noted as such, never a reason to stop the run."""
        line: dict[str, Any] = {"t": now}
        try:
            if self.robot is not None:
                line["q"] = np.asarray(self.robot.state().q, float).tolist()
            if self.gripper is not None:
                line["width"] = float(self.gripper.width())
        except Exception as exc:  # a driver's read failing: the recording says so
            line["unread"] = f"{type(exc).__name__}: {exc}"
        self._joints.write(json.dumps(line) + "\n")
        self._ticks += 1
        if self._ticks % 20 == 0:  # a killed run keeps nearly all of it
            self._joints.flush()

    def close(self) -> None:
        if not self._joints.closed:
            self._joints.close()
        for camera in self.cameras.values():
            camera.finish()
