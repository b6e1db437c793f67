"""What the tracker keeps and publishes per object (:class:`ObjectTrack`, its states), and
the hint a caller gives it for an object it moves (:class:`Hint`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pogs_bt.geometry import yaw_of

TRACKING, UNCERTAIN, LOST = "tracking", "uncertain", "lost"


@dataclass(frozen=True)
class Hint:
    """A predicted pose that beats constant velocity, with the axis the object may turn
    about: a tool held between two fingers slips by turning about the line through the
    finger pads (a person twisting it, a collision), and nowhere else."""

    T_world_obj: np.ndarray
    pivot: np.ndarray | None = None  # a point on the turn axis, world frame (m)
    axis: np.ndarray | None = None  # the turn axis' direction, world frame


@dataclass
class ObjectTrack:
    name: str
    index: int  # object id in the model
    T_world_obj: np.ndarray
    T_prev: np.ndarray
    confidence: float = 0.0
    state: str = UNCERTAIN
    t: float = 0.0
    low_frames: int = 0
    evidence: dict[str, float] = field(default_factory=dict)
    losses: int = 0
    recoveries: int = 0
    # the confidence the object reached at the start on its scan pose: how well this model
    # can explain this object at all (thin rack legs give poorer stereo than a box)
    reference: float = 1.0
    steady: int = 0  # frames followed since the track was last (re)found
    # confidence over the last frames (moving average): a sudden drop below it is what
    # starts a turn search; a level the object always fits at does not
    recent: float = 0.0
    searched_at: int = -100  # the tracker's frame count at the last turn search
    # the feature gain at the start (see reference): how well this model's appearance
    # explains the object where it is
    reference_features: float = 0.0

    def summary(self) -> dict[str, Any]:
        return {
            "pose": np.round(self.T_world_obj, 6).tolist(),
            "xyz": np.round(self.T_world_obj[:3, 3], 4).tolist(),
            "yaw": round(yaw_of(self.T_world_obj), 4),
            "t": round(self.t, 4),
            "confidence": round(self.confidence, 3),
            "state": self.state,
        }
