"""Camera faults injected into the simulator: dropped frames, a frozen camera, black or
saturated images, an ArUco marker hidden from a camera.

They are listed in the mission's ``world:`` section (``faults:`` of
:class:`~pogs_bt.sim.world.SimSettings`), not in the scene file: a scene is the
physical tabletop that many missions share, a fault is part of one experiment, and
``--set 'world.faults=[{kind: freeze, camera: static, at_s: 2}]'`` reaches it from the
command line. Each fault names its camera and a window on the run's clock (``at_s``
for ``for_s`` seconds, or to the end of the run). Simulation only: nothing outside
``sim/`` knows about them; consumers see only what a real camera would give.
"""

from __future__ import annotations

import math
import zlib
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pogs_bt.errors import PogsError


class _Fault(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    camera: str = Field(description="The camera it happens to, e.g. 'static' or 'wrist'.")
    at_s: float = Field(0.0, ge=0, description="When it starts, s on the run's clock.")
    for_s: float | None = Field(
        None, gt=0, description="How long it lasts, s; omitted: to the end of the run."
    )

    def active(self, t: float) -> bool:
        """Whether the fault holds at ``t`` (s)."""
        end = math.inf if self.for_s is None else self.at_s + self.for_s
        return self.at_s <= t + 1e-9 < end


class DropFrames(_Fault):
    """Frames that never arrive: each frame period in the window has no frame with
    probability ``fraction`` (drawn per frame from the run's seed, so runs repeat)."""

    kind: Literal["drop"]
    fraction: float = Field(gt=0, le=1, description="Share of the frames that are lost.")


class Freeze(_Fault):
    """The camera stops delivering: ``read()`` keeps giving the last frame from before
    ``at_s`` until it is older than the read's timeout, then raises a camera fault."""

    kind: Literal["freeze"]


class BadExposure(_Fault):
    """Every frame in the window is black (lens covered) or saturated (blinded)."""

    kind: Literal["black", "saturated"]


class HideMarker(_Fault):
    """ArUco markers are not visible to the camera (covered): the platform shows no
    marker in its frames."""

    kind: Literal["hide_marker"]


Fault = Annotated[DropFrames | Freeze | BadExposure | HideMarker, Field(discriminator="kind")]


class CameraFaults:
    """The faults of one run, asked per camera and frame (frame ``i`` of a camera at
    ``fps`` is captured at ``i / fps`` s)."""

    def __init__(self, faults: list[Fault], seed: int = 0) -> None:
        self.faults = list(faults)
        self.seed = seed

    def check_cameras(self, cameras: list[str], scene: str) -> None:
        """A clear error for a fault naming a camera the scene does not have."""
        for i, f in enumerate(self.faults):
            if f.camera not in cameras:
                raise PogsError(
                    f"world.faults[{i}] ({f.kind}): scene {scene} has no camera "
                    f"'{f.camera}'; cameras: {', '.join(sorted(cameras))}"
                )

    def _of(self, camera: str, kinds: tuple[str, ...]) -> list[tuple[int, Fault]]:
        return [(i, f) for i, f in enumerate(self.faults) if f.camera == camera and f.kind in kinds]

    def _dropped(self, n: int, f: DropFrames, camera: str, index: int) -> bool:
        if f.fraction >= 1:
            return True
        key = (self.seed, zlib.crc32(camera.encode()), n, index)
        return bool(np.random.default_rng(key).random() < f.fraction)

    def delivered(self, camera: str, index: int, fps: float) -> bool:
        """Whether frame ``index`` of ``camera`` arrives."""
        t = index / fps
        for n, f in self._of(camera, ("freeze", "drop")):
            if not f.active(t):
                continue
            if isinstance(f, Freeze) or self._dropped(n, f, camera, index):
                return False
        return True

    def newest_delivered(self, camera: str, index: int, fps: float) -> int | None:
        """The newest frame at or before ``index`` that arrived, None if none has."""
        stoppers = [
            f
            for _, f in self._of(camera, ("freeze", "drop"))
            if isinstance(f, Freeze) or f.fraction >= 1
        ]
        while index >= 0:
            t = index / fps
            stopped = [f for f in stoppers if f.active(t)]
            if stopped:  # no frame since the earliest start: jump before it
                index = math.ceil(min(f.at_s for f in stopped) * fps - 1e-9) - 1
                continue
            if self.delivered(camera, index, fps):
                return index
            index -= 1
        return None

    def exposure(self, camera: str, t: float) -> str | None:
        """``"black"`` or ``"saturated"`` when the frame captured at ``t`` is, else None."""
        for _, f in self._of(camera, ("black", "saturated")):
            if f.active(t):
                return f.kind
        return None

    def hides_marker(self, camera: str, t: float) -> bool:
        """Whether markers are hidden from ``camera`` in the frame captured at ``t``."""
        return any(f.active(t) for _, f in self._of(camera, ("hide_marker",)))
