"""Behaviours around people moving things: ``human_perturb``, ``human_turn_tool`` and
``human_move_target`` (simulation) and ``wait_until_still`` (any world: waits on the
tracker)."""

from __future__ import annotations

import math

import numpy as np
from py_trees.common import Status
from pydantic import Field

from pogs_bt.behaviors.base import NodeParams, PogsBehaviour
from pogs_bt.plugins import behavior


@behavior
class HumanPerturb(PogsBehaviour):
    type_name = "human_perturb"
    services = ("human",)
    summary = (
        "Simulation: the scripted human moves objects (tier 1: yaw up to 90 deg; tier 2: "
        "any yaw); succeeds when the hand is done."
    )

    class Params(NodeParams):
        tier: int = Field(1, ge=1, le=2, description="1 or 2 (the paper's perturbation tiers).")
        objects: list[str] | None = Field(
            None, description="True labels to move (default: every movable object)."
        )

    def initialise(self) -> None:
        p = self.params()
        world = self.rt.world
        if not hasattr(world, "perturb"):
            self._end, self._error = 0.0, "human_perturb needs the simulator (world.backend: sim)"
            return
        self._error = ""
        self._end = world.perturb(p.tier, p.objects)
        from pogs_bt.behaviors.objects import forget_placements

        forget_placements(self.rt)  # people moved things: believe the camera again
        self.emit("human_perturb", tier=p.tier, until=round(self._end, 3))

    def update(self) -> Status:
        if self._error:
            self.feedback_message = self._error
            return Status.FAILURE
        left = self._end - self.rt.clock.now()
        if left > 0:
            self.feedback_message = f"human moving objects, {left:.1f} s left"
            return Status.RUNNING
        return Status.SUCCESS


@behavior
class WaitUntilStill(PogsBehaviour):
    type_name = "wait_until_still"
    summary = "Wait until every tracked object has stayed still (per the tracker) for a while."

    class Params(NodeParams):
        still_s: float = Field(1.0, gt=0, description="How long nothing may move, s.")
        translation: float = Field(
            0.03, gt=0, description="Movement that counts, m (above tracking jitter)."
        )
        rotation_deg: float = Field(20.0, gt=0, description="Turn that counts, deg.")
        timeout_s: float = Field(60.0, gt=0, description="Give up after, s.")

    def initialise(self) -> None:
        self._t0 = self.rt.clock.now()
        self._since = self._t0
        self._ref: dict[str, np.ndarray] = {}

    def update(self) -> Status:
        p = self.params()
        svc = self.rt.services.get("tracking")
        now = self.rt.clock.now()
        if svc is None or not svc.started:
            self.feedback_message = "tracking is not running"
            return Status.FAILURE
        from pogs_bt.geometry import pose_error

        moved = False
        for tr in svc.tracker.tracks:
            if tr.state == "lost":  # recovery is the tree's business, not a reason to wait
                continue
            ref = self._ref.get(tr.name)
            if ref is None:
                self._ref[tr.name] = tr.T_world_obj.copy()
                continue
            dt, dr = pose_error(tr.T_world_obj, ref)
            if dt > p.translation or np.degrees(dr) > p.rotation_deg:
                moved = True
                self._ref[tr.name] = tr.T_world_obj.copy()
        if moved:
            self._since = now
        if now - self._since >= p.still_s:
            self.feedback_message = f"still for {p.still_s:g} s"
            return Status.SUCCESS
        if now - self._t0 > p.timeout_s:
            self.feedback_message = f"objects kept moving for {p.timeout_s:g} s"
            return Status.FAILURE
        self.feedback_message = f"waiting, still for {now - self._since:.1f} s"
        return Status.RUNNING


@behavior
class HumanTurnTool(PogsBehaviour):
    type_name = "human_turn_tool"
    services = ("human",)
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
    services = ("human",)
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
