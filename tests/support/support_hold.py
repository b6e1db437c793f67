"""A test-only behaviour: the robot holds a tool as far as the tree knows (no grasp)."""

from __future__ import annotations

from py_trees.common import Status
from pydantic import Field

from pogs_bt.behaviors.base import NodeParams, PogsBehaviour
from pogs_bt.belief import BeliefUse, Held
from pogs_bt.plugins import REGISTRY, behavior


class HoldForTest(PogsBehaviour):
    type_name = "hold_for_test"
    summary = "Tests only: record a tool as held at the TCP (T_tcp_obj = identity)."

    belief = BeliefUse(writes=("held",))

    class Params(NodeParams):
        object: str = Field(description="The tool's object name.")

    def update(self) -> Status:
        import numpy as np

        self.rt.belief.held = Held(self.params().object, np.eye(4))
        return Status.SUCCESS


register = "hold_for_test" in REGISTRY.types or behavior(HoldForTest)
