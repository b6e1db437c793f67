"""Behaviours that exist only in the simulator: ``oracle_model`` (a scene model made from
the true meshes). A mission that uses one on a real cell is refused by validate (it
needs the simulator's truth). Registered through
the package's ``sim`` entry point, like any plugin, so the registry itself never imports
the simulator."""

from __future__ import annotations

from pathlib import Path

from py_trees.common import Status
from pydantic import Field

from pogs_bt.behaviors.base import NodeParams, OutputKey, PogsBehaviour
from pogs_bt.behaviors.scene import publish_scene_model
from pogs_bt.plugins import behavior


@behavior
class OracleModel(PogsBehaviour):
    type_name = "oracle_model"
    services = ("truth",)
    summary = (
        "Simulation only: a scene model made from the true meshes (no scan, no training), "
        "for testing what comes after perception. Labelled an oracle in the metrics."
    )

    class Params(NodeParams):
        model: OutputKey = Field("scene_model", description="Written: 'oracle'.")

    def update(self) -> Status:
        world = self.rt.world
        if not hasattr(world, "truth"):
            self.feedback_message = "oracle_model needs the simulator (world.backend: sim)"
            return Status.FAILURE
        from pogs_bt.sim.oracle_model import oracle_model

        model = oracle_model(world)
        self.rt.metrics["scene_model"] = {
            "oracle": True,
            "objects": [o.name for o in model.objects],
        }
        publish_scene_model(self, model, Path("oracle"), "model")
        return Status.SUCCESS
