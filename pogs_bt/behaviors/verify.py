"""``verify``: the tracked result of the last placement against its intent (in
simulation the run's observer adds the true errors to its record)."""

from __future__ import annotations

from typing import Any

import numpy as np
from py_trees.common import Status
from pydantic import Field

from pogs_bt.behaviors.base import NodeParams, PogsBehaviour
from pogs_bt.belief import BeliefUse
from pogs_bt.plugins import behavior


@behavior
class Verify(PogsBehaviour):
    type_name = "verify"
    summary = "Check the last placement: tracked position vs intended, within a tolerance."

    belief = BeliefUse(
        reads=("last_placement", "put_down"), writes=("put_down",), needs=("last_placement",)
    )

    class Params(NodeParams):
        tolerance: float = Field(0.04, gt=0, le=0.5, description="Position tolerance (xy), m.")
        settle_s: float = Field(1.0, ge=0, description="Let tracking settle first, s.")

    def initialise(self) -> None:
        self._t0 = self.rt.clock.now()

    def update(self) -> Status:
        p = self.params()
        placed = self.rt.belief.last_placement
        if placed is None:
            self.feedback_message = "nothing was placed"
            return Status.FAILURE
        if self.rt.clock.now() - self._t0 < p.settle_s:
            return Status.RUNNING
        name = placed.object
        goal = placed.T_goal
        svc = self.rt.services.get("tracking")
        if svc is None or not svc.started:
            self.feedback_message = "verify needs tracking (start it with 'track')"
            return Status.FAILURE
        T = svc.tracker.track(name).T_world_obj.copy()  # what the camera says, not memory
        put_down = self.rt.belief.put_down.get(name)
        if put_down is not None:
            put_down.T_seen = T.copy()
        err = float(np.linalg.norm(T[:2, 3] - goal[:2, 3]))
        rec: dict[str, Any] = {
            "object": name,
            "on": placed.on,
            "tracked_error_m": round(err, 4),
            "ok": err <= p.tolerance,
            "tolerance_m": p.tolerance,
        }
        # in simulation the observer adds the true errors (true_error_m, on the target)
        seen_by = {"T_goal": goal, "T_target": placed.T_target, "model": svc.tracker.model}
        rec = self.emit("verified", attach=seen_by, **rec)
        self.rt.metrics.setdefault("placements", []).append(rec)
        self.feedback_message = f"{name} {err * 100:.1f} cm from the goal"
        return Status.SUCCESS if rec["ok"] else Status.FAILURE
