"""Perception behaviours: ``scan`` (capture a dataset with the wrist camera)."""

from __future__ import annotations

from typing import Any, Literal

from py_trees.common import Status
from pydantic import Field

from pogs_bt.behaviors.base import InputPath, JobBehaviour, NodeParams, OutputDir, OutputKey
from pogs_bt.jobs import Job, JobFailed
from pogs_bt.perception.capture import ScanJob, ScanSettings
from pogs_bt.perception.fusion import FusionSettings
from pogs_bt.plugins import behavior


def workspace_centre(world: Any) -> tuple[float, float, float]:
    """Where views look by default: the table's centre 5 cm up (a fixed point where the
    world has no table)."""
    bounds = getattr(world, "table_bounds", None)
    if bounds is None:
        return (-0.55, 0.0, 0.05)
    z = getattr(world, "table_z", 0.0)
    return ((bounds[0] + bounds[2]) / 2, (bounds[1] + bounds[3]) / 2, z + 0.05)


@behavior
class Scan(JobBehaviour):
    type_name = "scan"
    services = ("robot", "cameras")
    summary = (
        "Move the wrist camera over a hemisphere of views, capture stereo, fuse, save a dataset."
    )

    class Params(NodeParams):
        n_views: int = Field(35, ge=3, le=200, description="Views planned on the hemisphere.")
        radius: float = Field(
            0.45, gt=0.1, le=1.0, description="Camera distance from the centre, m."
        )
        elevation_deg: tuple[float, float] = Field((35.0, 75.0), description="Elevation band, deg.")
        centre: tuple[float, float, float] | None = Field(
            None, description="Workspace centre, m (default: the table's centre, 5 cm up)."
        )
        settle_s: float = Field(0.2, ge=0, description="Wait at each view before capturing, s.")
        speed_scale: float | None = Field(
            None, gt=0, le=1, description="Arm speed during the scan."
        )
        static_camera: bool = Field(True, description="Also capture the static camera.")
        masks: Literal["auto", "sim_detector", "tabletop", "none"] = Field(
            "auto",
            description="Instance masks per view: sim_detector (simulator only), tabletop "
            "(label-free, from depth above the table) or none; auto: the simulator's "
            "detector where there is one, else tabletop.",
        )
        mask_miss_rate: float = Field(0.0, ge=0, le=1, description="sim_detector: masks missed.")
        mask_edge_px: int = Field(0, ge=-10, le=10, description="sim_detector: erode(-)/dilate(+).")
        mask_merge_rate: float = Field(
            0.0, ge=0, le=1, description="sim_detector: touching masks merged."
        )
        directory: OutputDir = Field(
            "",
            description="Where to write the dataset: a folder in the run directory (default scan).",
        )
        dataset: OutputKey = Field("scan_dataset", description="Written: the dataset folder.")

    def make_job(self) -> Job:
        p = self.params()
        world = self.rt.world
        centre = p.centre if p.centre is not None else workspace_centre(world)
        bounds = getattr(world, "table_bounds", None)
        fusion = FusionSettings()
        if bounds is not None:
            z = getattr(world, "table_z", 0.0)
            fusion.workspace_min = (bounds[0], bounds[1], z - 0.03)
            fusion.workspace_max = (bounds[2], bounds[3], z + 0.45)
        out = self.rt.paths.output(p.directory, "scan")
        settings = ScanSettings(
            p.n_views,
            p.radius,
            tuple(p.elevation_deg),
            tuple(centre),
            p.settle_s,
            p.speed_scale,
            p.static_camera,
            fusion,
            self._mask_source(p),
        )
        return ScanJob(
            self.rt.service("robot"), self.rt.service("cameras"), out, settings, track=self.rt.jobs
        )

    def _mask_source(self, p: Any) -> Any:
        detector = getattr(self.rt.world, "sim_detector", None)
        masks = (
            ("sim_detector" if detector is not None else "tabletop")
            if p.masks == "auto"
            else p.masks
        )
        if masks == "none":
            return None
        if masks == "tabletop":
            return "tabletop"
        if masks == "sim_detector":
            if detector is None:
                raise JobFailed(
                    "masks: sim_detector needs the simulator; use tabletop on real hardware"
                )
            return detector(p.mask_miss_rate, p.mask_edge_px, p.mask_merge_rate)
        raise JobFailed(f"unknown masks '{p.masks}'; use sim_detector, tabletop or none")

    def on_success(self, result: Any) -> Status:
        self.write("dataset", str(result.dataset))
        self.rt.metrics["scan"] = {
            "views": result.views,
            "dropped_views": result.dropped,
            "points": result.points,
            **result.stats,
        }
        self.emit(
            "scan_done", dataset=str(result.dataset), views=result.views, points=result.points
        )
        return Status.SUCCESS


@behavior
class TrainSplat(JobBehaviour):
    type_name = "train_splat"
    summary = "Train a Gaussian splat on a captured dataset (a compute job); save the model."

    class Params(NodeParams):
        dataset: InputPath = Field(description="Dataset folder, e.g. '{scan_dataset}'.")
        preset: str = Field("fast", description="Training preset: fast (CPU) or full (GPU).")
        steps: int | None = Field(None, ge=1, description="Override the preset's steps.")
        device: str = Field("auto", description="auto, cpu or cuda.")
        directory: OutputDir = Field(
            "", description="Where to save the model: a folder in the run directory (splat)."
        )
        model: OutputKey = Field("splat_model", description="Written: the model folder.")

    def make_job(self) -> Job:
        from pogs_bt.perception.splat.dataset import load_dataset
        from pogs_bt.perception.splat.train import make_config, train_job

        p = self.params()
        overrides: dict[str, Any] = {"device": p.device}
        if p.steps:
            overrides["steps"] = p.steps
        self._config = make_config(p.preset, **overrides)
        self._dataset = load_dataset(self.rt.paths.readable(p.dataset, "train_splat dataset"))
        self._out = self.rt.paths.output(p.directory, "splat")
        return train_job(self._dataset, self._config)

    def on_success(self, result: Any) -> Status:
        from pogs_bt.perception.splat.io import export_ply, save_model
        from pogs_bt.perception.splat.train import config_dict

        save_model(
            result.model,
            self._out,
            {
                "preset": self._config.preset,
                "backend": result.backend,
                "config": config_dict(self._config),
                "heldout_psnr": result.heldout_psnr,
            },
        )
        export_ply(result.model, self._out / "splat.ply")
        self.write("model", str(self._out))
        self.rt.metrics["splat"] = {
            "steps": result.steps,
            "train_seconds": round(result.seconds, 1),
            "gaussians": result.model.num_gaussians,
            "heldout_psnr": result.heldout_psnr,
            "backend": result.backend,
        }
        self.feedback_message = (
            f"held-out PSNR {result.heldout_psnr:.1f} dB" if result.heldout_psnr else "trained"
        )
        return Status.SUCCESS
