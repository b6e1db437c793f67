"""Ground truth as an observer of the run: the simulator's answer to what the robot did.

Behaviours record what the robot believed (the pose a wrist look saw, the grasp it
thinks it holds, the placement the camera tracked) as domain events, with the poses
behind them attached; :class:`TruthObserver`, installed by the simulated world on the
run's event log, adds the true errors to those events and so to the metrics. Nothing
the robot decides on passes through here: on a real cell there is no observer and the
same events carry the belief alone.

Events observed (the fields added):

* ``scene_model_trained`` (``evaluate``; attached ``model``): ``truth``, the scores of
  objects and grouping (:func:`~pogs_bt.sim.evaluate.evaluate_scene_model`); the model
  gets its truth offsets (:func:`~pogs_bt.sim.truth.sim_truth_offsets`) before it is saved.
* ``tracking_step`` (attached ``records`` and the tracker's ``model``, not recorded):
  each record's ``T_true``.
* ``tracking_ended`` (attached ``history``, not recorded): ``truth``, the tracking errors
  per object and overall (:func:`~pogs_bt.viz.tracking_plot.tracking_errors`).
* ``grasp_look`` (attached ``T_world_obj``, the pose seen): ``true_error_cm``,
  ``true_error_deg``.
* ``grasped`` (``object``; attached ``T_world_obj``, the held object's pose as believed):
  ``true_object_held``, ``true_object_right``, ``true_hold_error_cm``,
  ``true_hold_high_cm`` (how much higher it is believed than it is: a place lowers the
  object by what it believes).
* ``verified`` (``object``, ``on``; attached ``T_goal``, ``T_target``, the tracker's
  ``model``): ``true_error_m``
  (xy, the object to the goal) and ``true_error_on_target_m`` (to the goal moved with
  the target's tracking error: what a tape measure would say).
* ``servo_started``, ``servo_sample`` (attached ``t``, ``tool``, ``tip`` and ``axis`` in
  the tool's frame, ``goal_tip`` and ``goal_axis`` in the world; not recorded) and
  ``servo_done`` (``tolerance_m``, ``tolerance_deg``): the episode judged on the tool's
  true pose: ``judged_on: true``, ``mean_true_error_cm``, and ``perturbations`` (the
  human behaviours' perturbations in the run's metrics) recomputed on the true errors.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from pogs_bt.geometry import pose_error
from pogs_bt.sim.truth import sim_truth_fn, sim_truth_offsets


class TruthObserver:
    """Adds the simulator's true errors to the domain events of one run (see the module
    docstring for the events and fields)."""

    def __init__(self, world: Any, runtime: Any) -> None:
        self.world = world
        self.runtime = runtime
        # the current servo episode's (t, tip error m, axis error deg) on the true pose
        self._servo: list[tuple[float, float, float]] = []
        # the truth function of the last model asked about, and what it was made from
        self._truth: tuple[Any, Any, Any] | None = None  # (model, its offsets, function)

    def __call__(self, event: dict[str, Any], attach: Mapping[str, Any]) -> dict[str, Any] | None:
        handler = getattr(self, f"_on_{event['event']}", None)
        return handler(event, attach) if handler is not None else None

    # --- helpers -------------------------------------------------------------------------
    def _model(self) -> Any:
        return self.runtime.services.get("scene_model")

    def _true_poses(self, model: Any = None) -> dict[str, np.ndarray] | None:
        """Each named object's true pose in our frame now, or None without truth offsets;
        ``model``: the scene model the belief came from (default: the run's)."""
        model = model if model is not None else self._model()
        if model is None:
            return None
        offsets = getattr(model, "meta", {}).get("sim_truth")
        cached = self._truth
        if cached is None or cached[0] is not model or cached[1] is not offsets:
            # made once per model (its offsets parsed once), not at every servo tick
            cached = self._truth = (model, offsets, sim_truth_fn(model, self.world))
        truth = cached[2]
        return truth() if truth is not None else None

    # --- events --------------------------------------------------------------------------
    def _on_scene_model_trained(
        self, event: dict[str, Any], attach: Mapping[str, Any]
    ) -> dict[str, Any] | None:
        model = attach.get("model")
        if model is None or not event.get("evaluate", False) or not hasattr(self.world, "objects"):
            return None
        from pogs_bt.sim.evaluate import evaluate_scene_model

        scores = evaluate_scene_model(model, self.world)
        model.meta["sim_truth"] = sim_truth_offsets(model, self.world, scores)
        return {"truth": scores}

    def _on_tracking_step(self, event: dict[str, Any], attach: Mapping[str, Any]) -> None:
        records = attach.get("records") or []
        true = self._true_poses(attach.get("model")) or {}
        for record in records:
            T_true = true.get(record.name)
            record.T_true = None if T_true is None else T_true.tolist()

    def _on_tracking_ended(
        self, event: dict[str, Any], attach: Mapping[str, Any]
    ) -> dict[str, Any] | None:
        history = attach.get("history") or []
        if not any(h.T_true is not None for h in history):
            return None
        from pogs_bt.viz.tracking_plot import tracking_errors

        return {"truth": tracking_errors(history)}

    def _on_grasp_look(
        self, event: dict[str, Any], attach: Mapping[str, Any]
    ) -> dict[str, Any] | None:
        seen = attach.get("T_world_obj")
        true = (self._true_poses() or {}).get(event.get("object", ""))
        if seen is None or true is None:
            return None
        moved, turn = pose_error(np.asarray(seen), true)
        return {
            "true_error_cm": round(100 * float(moved), 2),
            "true_error_deg": round(float(np.degrees(turn)), 1),
        }

    def _on_grasped(
        self, event: dict[str, Any], attach: Mapping[str, Any]
    ) -> dict[str, Any] | None:
        model = self._model()
        offsets = getattr(model, "meta", {}).get("sim_truth") if model is not None else None
        if not offsets or not hasattr(self.world, "held"):
            return None
        name = event.get("object", "")
        wanted = offsets.get(name, {}).get("label")
        held = getattr(self.world.held, "label", None)
        out: dict[str, Any] = {"true_object_held": held, "true_object_right": held == wanted}
        believed = attach.get("T_world_obj")
        true = (self._true_poses() or {}).get(name)
        if believed is not None and true is not None:
            believed = np.asarray(believed)
            out["true_hold_error_cm"] = round(
                100 * float(np.linalg.norm(believed[:3, 3] - true[:3, 3])), 2
            )
            out["true_hold_high_cm"] = round(100 * float(believed[2, 3] - true[2, 3]), 2)
        return out

    def _on_verified(
        self, event: dict[str, Any], attach: Mapping[str, Any]
    ) -> dict[str, Any] | None:
        goal = attach.get("T_goal")
        truth = self._true_poses(attach.get("model"))
        if goal is None or truth is None:
            return None
        true = truth.get(event.get("object", ""))
        if true is None:
            return None
        out = {"true_error_m": round(float(np.linalg.norm(true[:2, 3] - goal[:2, 3])), 4)}
        T_target, true_target = attach.get("T_target"), truth.get(event.get("on", ""))
        if T_target is not None and true_target is not None:
            T_goal_true = true_target @ np.linalg.inv(T_target) @ goal
            out["true_error_on_target_m"] = round(
                float(np.linalg.norm(true[:2, 3] - T_goal_true[:2, 3])), 4
            )
        return out

    def _on_servo_started(self, event: dict[str, Any], attach: Mapping[str, Any]) -> None:
        self._servo = []

    def _on_servo_sample(self, event: dict[str, Any], attach: Mapping[str, Any]) -> None:
        T_true = (self._true_poses() or {}).get(attach["tool"])
        if T_true is None:
            return
        tip, axis = np.asarray(attach["tip"]), np.asarray(attach["axis"])
        tip_t = T_true[:3, :3] @ tip + T_true[:3, 3]
        ax_t = T_true[:3, :3] @ axis
        self._servo.append(
            (
                float(attach.get("t", event["t"])),
                float(np.linalg.norm(tip_t - attach["goal_tip"])),
                math.degrees(math.acos(np.clip(ax_t @ attach["goal_axis"], -1, 1))),
            )
        )

    def _on_servo_done(
        self, event: dict[str, Any], attach: Mapping[str, Any]
    ) -> dict[str, Any] | None:
        series = self._servo  # kept until the next episode: a summary may be asked twice
        if not series:
            return None
        from pogs_bt.viz.servo_recovery import recoveries

        return {
            "judged_on": "true",
            "perturbations": recoveries(
                series,
                self.runtime.metrics.get("perturbations", []),
                series[-1][0],
                float(event["tolerance_m"]),
                float(event["tolerance_deg"]),
            ),
            "mean_true_error_cm": round(100 * float(np.mean([e[1] for e in series])), 2),
        }


def attach_truth(world: Any, runtime: Any) -> TruthObserver:
    """Install the truth observer of ``world`` on ``runtime``'s event log."""
    observer = TruthObserver(world, runtime)
    runtime.events.observers.append(observer)
    return observer
