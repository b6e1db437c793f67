"""What the robot believes about its objects between behaviours, typed.

One :class:`Belief` per run (``Runtime.belief``): the object in the gripper and how it
is held, where the robot put objects down, the last placement (for ``verify``), table
places a touch-down found taken, and warm starts for the tracker's next frame.
Behaviours read and write these fields; services (robot, cameras, tracking, the scene
model) stay in ``Runtime.services``. Poses are 4x4 matrices in the world frame unless
named otherwise (``T_tcp_obj``: the object in the TCP's frame).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np


@dataclass
class Held:
    """The object in the gripper: its name and its pose in the TCP's frame (the grip),
    corrected when tracking sees it turned in the fingers."""

    name: str
    T_tcp_obj: np.ndarray


@dataclass
class Placement:
    """The last place: which object went on what, the goal pose it was put at, and the
    target's pose as tracked when the place was planned (None on the table)."""

    object: str
    on: str
    T_goal: np.ndarray
    T_target: np.ndarray | None = None

    def record(self) -> dict:
        """As the blackboard and the records show it (plain lists)."""
        out: dict = {"object": self.object, "on": self.on, "T_goal": self.T_goal.tolist()}
        if self.T_target is not None:
            out["T_target"] = self.T_target.tolist()
        return out


@dataclass
class PutDown:
    """Where the robot put an object down (``T_goal``) and where tracking saw it when the
    placement was verified (``T_seen``, None before): until tracking sees it moved from
    there, the robot's own record is the better estimate."""

    T_goal: np.ndarray
    T_seen: np.ndarray | None = None


@dataclass
class Belief:
    """The run's beliefs about its objects (see the module docstring)."""

    held: Held | None = None
    last_placement: Placement | None = None
    put_down: dict[str, PutDown] = field(default_factory=dict)
    # (time s, footprint points (N, 3) in the world) of table places found taken by touch
    occupied_spots: list[tuple[float, np.ndarray]] = field(default_factory=list)
    # poses the tracker's next frame starts from (an object just put down), by name
    hints: dict[str, np.ndarray] = field(default_factory=dict)


BELIEF_FIELDS = tuple(f.name for f in fields(Belief))
# the node type that usually writes a field a behaviour needs: the loader's hint
WRITTEN_BY = {"held": "grasp", "last_placement": "place", "put_down": "place"}


@dataclass(frozen=True)
class BeliefUse:
    """Which fields of the run's :class:`Belief` a node type reads and writes (a node
    class declares it as ``belief``); ``needs``: fields it fails without, which the
    loader requires some node of the mission to write (``verify`` needs a placement)."""

    reads: tuple[str, ...] = ()
    writes: tuple[str, ...] = ()
    needs: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in (*self.reads, *self.writes, *self.needs):
            if name not in BELIEF_FIELDS:
                raise ValueError(f"'{name}' is not a belief field ({', '.join(BELIEF_FIELDS)})")
        if not set(self.needs) <= set(self.reads):
            raise ValueError("a needed belief field is read too: list it under reads")


__all__ = ["BELIEF_FIELDS", "Belief", "BeliefUse", "Held", "Placement", "PutDown"]
