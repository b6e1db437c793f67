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
        from pogs_bt.geometry import yaw_pose

        p = self.params()
        obj = self.rt.world.object(p.label)
        obj.T_world_obj = yaw_pose(p.xy[0], p.xy[1], obj.T_world_obj[2, 3], p.yaw)
        return Status.SUCCESS


register = "teleport_for_test" in REGISTRY.types or behavior(TeleportForTest)


class MisplaceEstimateForTest(PogsBehaviour):
    type_name = "misplace_estimate_for_test"
    summary = "Tests only: move the tracker's estimate of an object (not the object)."

    class Params(NodeParams):
        object: str = Field(description="Tracked object name.")
        dxy: list[float] = Field(description="Shift of the estimate, m.")
        dyaw: float = Field(0.0, description="Turn of the estimate about its centre, rad.")

    def update(self) -> Status:
        import numpy as np

        from pogs_bt.geometry import rot_z

        p = self.params()
        svc = self.rt.services["tracking"]
        if svc.job is not None and not svc.job.state.done:
            return Status.RUNNING  # a step in flight would write over the change
        with svc._lock:
            tr = svc.tracker.track(p.object)
            T = tr.T_world_obj.copy()
            T[:3, :3] = rot_z(p.dyaw) @ T[:3, :3]
            T[:2, 3] += np.asarray(p.dxy, float)
            tr.T_world_obj = tr.T_prev = T
            tr.state, tr.confidence = "uncertain", 0.3
        return Status.SUCCESS


register_misplace = "misplace_estimate_for_test" in REGISTRY.types or behavior(
    MisplaceEstimateForTest
)


class BiasHeldForTest(PogsBehaviour):
    type_name = "bias_held_for_test"
    summary = "Tests only: the robot believes the held object this much higher in its hand."

    class Params(NodeParams):
        dz: float = Field(description="Believed higher by this, m (world up).")

    def update(self) -> Status:
        import numpy as np

        held = self.rt.belief.held
        T_world_tcp = self.rt.service("robot").kin.fk(self.rt.service("robot").state().q)
        T_world_obj = T_world_tcp @ held.T_tcp_obj
        T_world_obj[2, 3] += self.params().dz
        held.T_tcp_obj = np.linalg.inv(T_world_tcp) @ T_world_obj
        from pogs_bt.behaviors.objects import hold_payload

        hold_payload(self.rt, held.name, held.T_tcp_obj)  # the safety check believes it too
        return Status.SUCCESS


register_bias = "bias_held_for_test" in REGISTRY.types or behavior(BiasHeldForTest)


class RememberPlacedForTest(PogsBehaviour):
    type_name = "remember_placed_for_test"
    summary = "Tests only: the robot remembers putting an object down where it truly is."

    class Params(NodeParams):
        object: str = Field(description="Object name (the model's).")

    def update(self) -> Status:
        from pogs_bt.sim.truth import sim_truth_fn

        svc = self.rt.services["tracking"]
        if svc.job is not None and not svc.job.state.done:
            return Status.RUNNING
        true = sim_truth_fn(self.rt.services["scene_model"], self.rt.world)()[self.params().object]
        from pogs_bt.belief import PutDown

        self.rt.belief.put_down[self.params().object] = PutDown(true)
        return Status.SUCCESS


register_placed = "remember_placed_for_test" in REGISTRY.types or behavior(RememberPlacedForTest)
