"""Scene-model behaviours: ``train`` (the whole POGS model), ``load_model``, ``query``.

The scene model lives in the run's services as ``scene_model`` (the tracker and grasp
planner read it there); the blackboard gets what the tree reasons about: the model
folder, the object registry (``/objects``: name -> id, label, frame, size) and query
results.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from py_trees.common import Status
from pydantic import Field

from pogs_bt import blackboard
from pogs_bt.behaviors.base import (
    InputPath,
    JobBehaviour,
    NodeParams,
    OutputDir,
    OutputKey,
    PogsBehaviour,
)
from pogs_bt.blackboard import declare_key
from pogs_bt.jobs import Job, JobContext, JobFailed, ThreadJob
from pogs_bt.paths import PathRefused
from pogs_bt.plugins import behavior

declare_key("/objects", dict, "Object registry of the scene model: name -> id, label, frame, size.")


def publish_scene_model(behaviour: PogsBehaviour, model: Any, directory: Path, key: str) -> None:
    """Make ``model`` the run's scene model: the ``scene_model`` service, the object
    registry on the blackboard, the model folder under ``key``, a ``scene_model`` event."""
    behaviour.rt.services["scene_model"] = model
    blackboard.write("/objects", model.registry())
    behaviour.write(key, str(directory))
    behaviour.emit("scene_model", directory=str(directory), objects=list(model.registry()))


@behavior
class Train(JobBehaviour):
    type_name = "train"
    summary = (
        "Train the POGS scene model on a scan: teacher features, splat, grouping field, "
        "objects (clusters, frames, labels); one cancellable job; saves model and picture."
    )

    class Params(NodeParams):
        dataset: InputPath = Field(description="Dataset folder, e.g. '{scan_dataset}'.")
        preset: str = Field("fast", description="Splat preset: fast (CPU) or full (GPU).")
        steps: int | None = Field(None, ge=1, description="Override the preset's splat steps.")
        resolution_scale: float | None = Field(
            None, gt=0, le=1, description="Override the preset's image scale."
        )
        encoder: str = Field(
            "colour_texture",
            description="Visual features: colour_texture, rgb, dinov2 (or colour_gradient).",
        )
        feature_dim: int = Field(16, ge=1, le=128, description="Stored feature channels (PCA).")
        grouping_steps: int = Field(300, ge=1, description="Grouping-field training steps.")
        device: str = Field("auto", description="auto, cpu or cuda.")
        directory: OutputDir = Field(
            "", description="Where to save: a folder in the run directory (default model)."
        )
        evaluate: bool = Field(
            True, description="In simulation: score objects and queries against the truth."
        )
        model: OutputKey = Field("scene_model", description="Written: the model folder.")

    def make_job(self) -> Job:
        from pogs_bt.perception.grouping import GroupingConfig
        from pogs_bt.perception.scene_model import SceneModelConfig, build_scene_model
        from pogs_bt.perception.splat.dataset import load_dataset
        from pogs_bt.perception.splat.train import make_config

        p = self.params()
        overrides: dict[str, Any] = {"device": p.device}
        if p.steps:
            overrides["steps"] = p.steps
        if p.resolution_scale:
            overrides["resolution_scale"] = p.resolution_scale
        try:
            splat_cfg = make_config(p.preset, **overrides)
            dataset = load_dataset(self.rt.paths.readable(p.dataset, "train dataset"))
        except (KeyError, FileNotFoundError, ValueError, PathRefused) as exc:
            raise JobFailed(str(exc)) from None
        cfg = SceneModelConfig(
            encoder=p.encoder,
            feature_dim=p.feature_dim,
            splat=splat_cfg,
            grouping=GroupingConfig(steps=p.grouping_steps),
        )
        self._dataset = dataset
        self._out = self.rt.paths.output(p.directory, "model")
        self._evaluate = p.evaluate

        def run(ctx: JobContext) -> Any:
            def say(stage: str, frac: float, msg: str) -> None:
                ctx.report(frac, f"{stage}: {msg}")

            try:
                return build_scene_model(dataset, cfg, say, lambda: ctx.cancelled)
            except InterruptedError:
                return None
            except (KeyError, ValueError) as exc:
                raise JobFailed(str(exc)) from None

        return ThreadJob("train scene model", run)

    def on_success(self, result: Any) -> Status:
        if result is None:
            return Status.FAILURE
        model, report = result
        metrics: dict[str, Any] = {
            "heldout_psnr": report.heldout_psnr,
            "train_psnr": report.train_psnr,
            "gaussians": report.gaussians,
            "objects": report.objects,
            "seconds": {k: round(v, 1) for k, v in report.seconds.items()},
            "backend": report.backend,
        }
        # in simulation the observer scores the model against the truth ("truth") and
        # keeps its truth offsets in the model, so the event comes before the save
        observed = self.emit(
            "scene_model_trained",
            attach={"model": model},
            evaluate=self._evaluate,
            objects=[o.name for o in model.objects],
        )
        if "truth" in observed:
            metrics["truth"] = observed["truth"]
        model.save(self._out)
        try:
            from pogs_bt.viz.scene_picture import scene_picture

            metrics["picture"] = str(scene_picture(model, self._dataset, self._out / "scene.png"))
        except Exception as exc:  # a picture never fails a trained model
            metrics["picture_error"] = repr(exc)
        self.rt.metrics["scene_model"] = metrics
        publish_scene_model(self, model, self._out, "model")
        psnr = f"{report.heldout_psnr:.1f} dB" if report.heldout_psnr else "no held-out view"
        self.feedback_message = f"{len(model.objects)} objects, held-out PSNR {psnr}"
        return Status.SUCCESS


@behavior
class LoadModel(JobBehaviour):
    type_name = "load_model"
    summary = "Load a saved scene model (skip scan and training on repeated runs)."

    class Params(NodeParams):
        directory: InputPath = Field(description="A model folder written by 'train'.")
        device: str = Field("auto", description="auto, cpu or cuda.")
        labels: dict[int | str, str] = Field(
            default_factory=dict,
            description="Labels for objects found without one, by id or name "
            "({1: clothes iron}): what language queries match, for this run.",
        )
        model: OutputKey = Field("scene_model", description="Written: the model folder.")

    def make_job(self) -> Job:
        from pogs_bt.perception.scene_model import SceneModel
        from pogs_bt.perception.splat.rasterize import resolve_device

        p = self.params()
        try:
            self._dir = self.rt.paths.readable(p.directory, "load_model directory")
        except PathRefused as exc:
            raise JobFailed(str(exc)) from None

        def run(ctx: JobContext) -> Any:
            try:
                return SceneModel.load(self._dir, resolve_device(p.device))
            except (FileNotFoundError, ValueError, RuntimeError) as exc:
                raise JobFailed(f"load_model {self._dir}: {exc}") from None

        return ThreadJob("load scene model", run)

    def on_success(self, result: Any) -> Status:
        from pogs_bt.perception.labelling import LabelError, apply_labels

        labels = self.params().labels
        if labels:
            try:
                named = apply_labels(result.objects, labels)
            except LabelError as exc:
                self.feedback_message = str(exc)
                return Status.FAILURE
            self.emit("objects_labelled", labels=dict(named))
        publish_scene_model(self, result, self._dir, "model")
        self.feedback_message = f"{len(result.objects)} objects"
        return Status.SUCCESS


@behavior
class Query(PogsBehaviour):
    type_name = "query"
    summary = "Resolve a phrase ('the clothes iron') to an object of the scene model."

    class Params(NodeParams):
        text: str = Field(description="What to look for, in plain words.")
        threshold: float = Field(0.3, ge=0, le=1, description="Lowest score that matches.")
        mode: str = Field("labels", description="labels (offline) or clip (local CLIP weights).")
        weights: str = Field(
            "openai/clip-vit-base-patch16",
            description="clip mode: a local CLIP folder (or a model id in the local cache).",
        )
        result: OutputKey = Field(
            "target", description="Written: {name, id, label, score} of the object."
        )

    def update(self) -> Status:
        from pogs_bt.perception.labelling import unlabelled_hint
        from pogs_bt.perception.language import NoMatch, resolve

        p = self.params()
        model = self.rt.services.get("scene_model")
        if model is None:
            self.feedback_message = "no scene model yet: run 'train' or 'load_model' first"
            return Status.FAILURE
        if p.mode != "labels":
            from pogs_bt.perception.clip_query import query_objects

            try:
                # relevancy 0.5 is chance against the canonical negatives
                name, score = query_objects(model, p.text, max(p.threshold, 0.5), p.weights)
            except (NoMatch, FileNotFoundError, ImportError) as exc:
                self.feedback_message = str(exc)
                self.emit("query_failed", text=p.text, reason=str(exc))
                return Status.FAILURE
            obj = model.object(name)
        else:
            labelled = [o for o in model.objects if o.label]
            try:
                if not labelled:
                    raise NoMatch(f"no object can match '{p.text}'")
                m = resolve(p.text, [o.label for o in labelled], p.threshold)
            except NoMatch as exc:
                why = str(exc)
                if len(labelled) < len(model.objects):  # say how to name the others
                    why += "; " + unlabelled_hint(model.objects)
                self.feedback_message = why
                self.emit("query_failed", text=p.text, reason=why)
                return Status.FAILURE
            # two objects with one label: the larger (more Gaussians) wins, deterministically
            obj = max((o for o in labelled if o.label == m.label), key=lambda o: len(o.indices))
            score = m.score
        value = {"name": obj.name, "id": obj.id, "label": obj.label, "score": round(score, 3)}
        self.write("result", value)
        self.emit("query", text=p.text, **value)
        self.feedback_message = f"'{p.text}' -> {obj.name} ({score:.2f})"
        return Status.SUCCESS
