"""The ``replay`` world: a recording (:mod:`pogs_bt.devices.recording`) played back
through the same perception, on the simulated clock.

``world: {backend: replay, recording: runs/<run>/recording}``. Its cameras hand out the
recorded frames: at time ``t`` the newest frame recorded at or before ``t``, so a
mission that asks at the times the recorded run asked gets the frames it got. The arm
and the gripper report the recorded joints and opening (the tracker's self-filter and
warm starts read them) and refuse to move: a replay watches, it does not act. This is
how a session on the real cell is looked at again at a desk, and how the real paths
are tested in the simulator (record, replay, compare).
"""

from __future__ import annotations

import bisect
import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pogs_bt.clock import Clock
from pogs_bt.devices.recording import FORMAT_VERSION, INDEX, JOINTS, MANIFEST
from pogs_bt.errors import PogsError
from pogs_bt.motion.config import RobotSettings
from pogs_bt.paths import PathPolicy
from pogs_bt.perception.cameras import Camera, CameraFault, Intrinsics, StereoFrame
from pogs_bt.world import WorldBackend, register_backend

REFUSED = "a replay does not move the arm or the gripper (it plays a recording back)"


class ReplayError(PogsError):
    """A recording that cannot be played back."""


class ReplaySettings(BaseModel):
    """A recording to play back."""

    model_config = ConfigDict(extra="forbid")

    recording: str = Field(
        description="A recording folder (a run's recording/), relative to the mission."
    )


class ReplayCamera(Camera):
    """One recorded camera: at time ``t`` the newest frame recorded at or before it."""

    def __init__(self, name: str, folder: Path, info: dict[str, Any], clock: Clock) -> None:
        self.name, self.folder, self.clock = name, folder, clock
        K = info["intrinsics"]
        self.intrinsics = Intrinsics(
            int(K["width"]), int(K["height"]), K["fx"], K["fy"], K["cx"], K["cy"]
        )
        self.baseline, self.fps = float(info["baseline"]), float(info.get("fps", 30.0))
        index = folder / INDEX
        if not index.is_file():
            raise ReplayError(f"{folder}: no {INDEX} (not a recorded camera)")
        self.lines = [json.loads(x) for x in index.read_text(encoding="utf-8").splitlines() if x]
        self.times = [float(x["t"]) for x in self.lines]
        self._cache: tuple[int, StereoFrame] | None = None

    def _newest(self) -> int:
        return bisect.bisect_right(self.times, self.clock.now() + 1e-9) - 1

    def T_world_camera(self) -> np.ndarray:
        k = max(self._newest(), 0)
        if not self.lines:
            raise CameraFault(self.name, "the recording has no frames")
        return np.asarray(self.lines[k]["T_world_camera"], float)

    def newest_t(self) -> float | None:
        k = self._newest()
        return None if k < 0 else self.times[k]

    def read(self, timeout_s: float | None = None) -> StereoFrame:
        timeout = self.timeout_s if timeout_s is None else float(timeout_s)
        k = self._newest()
        if k < 0:
            raise CameraFault(self.name, "no frame recorded yet at this time")
        age = self.clock.now() - self.times[k]
        if age > timeout:
            raise CameraFault(self.name, f"the newest recorded frame is {age:.2f} s old")
        if self._cache is not None and self._cache[0] == k:
            return self._cache[1]
        frame = self._load(k)
        self._cache = (k, frame)
        return frame

    def _load(self, k: int) -> StereoFrame:
        line = self.lines[k]
        stem = self.folder / line["stem"]
        images = []
        for side in ("left", "right"):
            img = cv2.imread(f"{stem}_{side}.png", cv2.IMREAD_COLOR)
            if img is None:
                raise ReplayError(f"{stem}_{side}.png is missing or unreadable")
            images.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
        depth = None
        if line.get("depth"):
            with np.load(f"{stem}_depth.npz") as data:
                depth = data["depth"].astype(np.float32)
        extras = {}
        if line.get("self_mask"):
            mask = cv2.imread(f"{stem}_self.png", cv2.IMREAD_GRAYSCALE)
            if mask is not None:
                extras["self_mask"] = mask > 127
        return StereoFrame(
            t=self.times[k],
            left=images[0],
            right=images[1],
            intrinsics=self.intrinsics,
            baseline=self.baseline,
            T_world_camera=np.asarray(line["T_world_camera"], float),
            depth=depth,
            camera=self.name,
            extras=extras,
        )


class _Recorded:
    """The joints log: the newest line at or before the clock's time."""

    def __init__(self, folder: Path, clock: Clock) -> None:
        path = folder / JOINTS
        lines = [json.loads(x) for x in path.read_text(encoding="utf-8").splitlines() if x]
        self.lines, self.times, self.clock = lines, [float(x["t"]) for x in lines], clock

    def now(self) -> dict[str, Any]:
        """The newest line at or before now (the first before it; {} with none)."""
        k = max(bisect.bisect_right(self.times, self.clock.now() + 1e-9) - 1, 0)
        return self.lines[k] if self.lines else {}


class _State:
    """The recorded joints at one moment: at rest as far as a replay is concerned."""

    def __init__(self, q: np.ndarray, t: float) -> None:
        self.q, self.t = q, t
        self.qd = np.zeros_like(q)
        self.moving = False


class ReplayRobot:
    """The recorded arm: its joints at the clock's time, its kinematics; never moves."""

    def __init__(self, kin: Any, planner: Any, recorded: _Recorded) -> None:
        self.kin, self.planner, self._recorded = kin, planner, recorded

    def state(self) -> _State:
        line = self._recorded.now()
        if "q" not in line:
            raise ReplayError("the recording has no joints at this time")
        return _State(np.asarray(line["q"], float), float(line["t"]))

    def faults(self) -> list[str]:
        """A motion node asks first: the one answer a replay has."""
        return [REFUSED]

    def stop(self) -> None:
        """Nothing moves: already at rest."""

    def execute(self, *args: Any, **kwargs: Any) -> Any:
        raise PogsError(REFUSED)

    def servo(self, *args: Any, **kwargs: Any) -> None:
        raise PogsError(REFUSED)


class ReplayGripper:
    """The recorded gripper's opening; never moves."""

    def __init__(self, recorded: _Recorded) -> None:
        self._recorded = recorded

    def width(self) -> float:
        return float(self._recorded.now().get("width", 0.0))

    def object_detected(self) -> bool:
        return False

    def open(self) -> Any:
        raise PogsError(REFUSED)

    def close(self) -> Any:
        raise PogsError(REFUSED)


class ReplayWorld:
    """Services: ``cameras`` and, where the recording has joints, ``robot``,
    ``gripper`` and ``robot_settings``."""

    def __init__(self, folder: Path, clock: Clock, robot_settings: RobotSettings) -> None:
        manifest_path = folder / MANIFEST
        if not manifest_path.is_file():
            raise ReplayError(f"{folder}: no {MANIFEST} (not a pogs-bt recording)")
        manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
        if int(manifest.get("format_version", 0)) > FORMAT_VERSION:
            raise ReplayError(f"{folder}: a newer recording format than this pogs-bt reads")
        self.clock, self.manifest = clock, manifest
        self.cameras = {
            name: ReplayCamera(name, folder / "cameras" / name, info, clock)
            for name, info in manifest["cameras"].items()
        }
        if (folder / JOINTS).is_file():
            recorded = _Recorded(folder, clock)
            kin = robot_settings.kinematics()
            self.robot = ReplayRobot(kin, robot_settings.planner(kin), recorded)
            self.gripper = ReplayGripper(recorded)
            self.robot_settings = robot_settings

    def close(self) -> None:
        """Nothing to release."""


def _make(settings: ReplaySettings, mission: Any, clock: Clock) -> ReplayWorld:
    paths = PathPolicy(mission.file, trusted=getattr(mission, "trust_paths", False))
    folder = Path(settings.recording)
    if not folder.is_absolute() and mission.file is not None:
        folder = Path(mission.file).resolve().parent / folder
    folder = paths.readable(folder, "world.recording")
    robot = mission.section("robot") or RobotSettings()
    return ReplayWorld(folder, clock, robot)


register_backend(
    WorldBackend(
        "replay",
        ReplaySettings,
        _make,
        "A recording played back (cameras, joints); never moves.",
        clocks=("auto", "sim"),
        provides=lambda settings: frozenset({"cameras", "robot", "gripper", "robot_settings"}),
    )
)
