"""A test-only behaviour: move a simulated object instantly (a tracking loss on demand)."""

from __future__ import annotations

from py_trees.common import Status
from pydantic import Field

from pogs_bt.behaviors.base import NodeParams, PogsBehaviour
from pogs_bt.plugins import REGISTRY, behavior


class TeleportForTest(PogsBehaviour):
    type_name = "teleport_for_test"
    summary = "Tests only: put a simulated object somewhere else at once."

    class Params(NodeParams):
        label: str = Field(description="True label.")
        xy: list[float] = Field(description="New position, m.")
        yaw: float = Field(0.0, description="New yaw, rad.")

    def update(self) -> Status:
        from pogs_bt.sim.scene import yaw_pose

        p = self.params()
        obj = self.rt.world.object(p.label)
        obj.T_world_obj = yaw_pose(p.xy[0], p.xy[1], obj.T_world_obj[2, 3], p.yaw)
        return Status.SUCCESS


register = "teleport_for_test" in REGISTRY.types or behavior(TeleportForTest)
