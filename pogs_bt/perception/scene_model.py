"""The POGS scene model: splat + teacher-feature basis + grouping field + objects.

:func:`build_scene_model` runs the whole method on a captured dataset, in stages that
report progress and can be cancelled between steps:

1. ``features``: encode every view with the visual encoder, fit the PCA basis, write the
   reduced maps into the dataset as the splat's teacher (``features/``);
2. ``splat``: train the Gaussians (RGB, depth, teacher features);
3. ``grouping``: fit the grouping field to the views' instance masks;
4. ``objects``: cluster the Gaussians' embeddings, clean up in 3D, choose frames, vote
   labels. The splat's ``group_ids`` become the object indices, which is all the
   tracker needs to move each object on its own.

A model directory holds the splat files (:mod:`pogs_bt.perception.splat.io`) plus
``pca.npz``, ``grouping.safetensors`` and the objects in ``meta.json``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pogs_bt.perception.encoders import Encoder, FeaturePCA, make_encoder
from pogs_bt.perception.grouping import GroupingConfig, GroupingField, mask_views, train_grouping
from pogs_bt.perception.objects import ClusterConfig, SceneObject, build_objects, cluster_gaussians
from pogs_bt.perception.splat.dataset import Dataset, load_dataset, update_frames, write_features
from pogs_bt.perception.splat.io import load_meta, load_model, save_model
from pogs_bt.perception.splat.model import Camera, GaussianModel
from pogs_bt.perception.splat.train import TrainConfig, config_dict, make_config, train

Progress = Callable[[str, float, str], None]  # stage, fraction of the whole build, message

STAGE_SHARE = {"features": 0.05, "splat": 0.70, "grouping": 0.20, "objects": 0.05}


@dataclass
class SceneModelConfig:
    encoder: str = "colour_texture"
    encoder_options: dict[str, Any] = field(default_factory=dict)
    feature_dim: int = 16
    splat: TrainConfig = field(default_factory=make_config)
    grouping: GroupingConfig = field(default_factory=GroupingConfig)
    cluster: ClusterConfig = field(default_factory=ClusterConfig)


@dataclass
class SceneModel:
    splat: GaussianModel
    objects: list[SceneObject]
    encoder_name: str
    encoder_options: dict[str, Any]
    pca: FeaturePCA | None
    table_z: float
    grouping: GroupingField | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def encoder(self) -> Encoder:
        """The visual encoder the splat was trained with (made once: learned ones are big)."""
        enc = self.__dict__.get("_encoder")
        if enc is None:
            enc = self.__dict__["_encoder"] = make_encoder(
                self.encoder_name, **self.encoder_options
            )
        return enc

    def object(self, name: str) -> SceneObject:
        for o in self.objects:
            if o.name == name:
                return o
        raise KeyError(f"no object '{name}'; objects: {[o.name for o in self.objects]}")

    def registry(self) -> dict[str, dict]:
        return {o.name: o.summary() for o in self.objects}

    def extent_xy(self, percent: float) -> tuple[np.ndarray, np.ndarray]:
        """The scanned workspace in xy: the ``percent``-th and ``100 - percent``-th
        percentiles of the opaque Gaussians' means (the table, the objects on it; a few
        floaters and the scan's fringe fall outside). Where a search looks for objects
        and a put-back may put one."""
        means = self.splat.params["means"].detach().cpu().numpy()
        opaque = self.splat.params["opacities"].detach().cpu().numpy().reshape(-1) > 0
        solid = means[opaque][:, :2]
        return np.percentile(solid, percent, axis=0), np.percentile(solid, 100 - percent, axis=0)

    def observe_features(self, rgb: np.ndarray) -> np.ndarray:
        """A live image's features, reduced with the basis the splat was trained on."""
        fmap = self.encoder().encode(rgb)
        return self.pca.transform(fmap) if self.pca is not None else fmap

    # --- files --------------------------------------------------------------------------
    def save(self, directory: str | Path, extra: dict[str, Any] | None = None) -> Path:
        from safetensors.torch import save_file

        directory = Path(directory)
        meta = {
            **self.meta,
            **(extra or {}),
            "scene_model": {
                "encoder": self.encoder_name,
                "encoder_options": self.encoder_options,
                "table_z": self.table_z,
                "objects": [{**o.summary(), "label_votes": o.label_votes} for o in self.objects],
                "grouping": None
                if self.grouping is None
                else {
                    "dim": self.grouping.dim,
                    "box_min": self.grouping.grid.box_min.tolist(),
                    "box_max": (self.grouping.grid.box_min + self.grouping.grid.box_size).tolist(),
                },
            },
        }
        save_model(self.splat, directory, meta)
        if self.pca is not None:
            self.pca.save(directory / "pca.npz")
        if self.grouping is not None:
            state = {
                k: v.detach().cpu().contiguous() for k, v in self.grouping.state_dict().items()
            }
            save_file(state, str(directory / "grouping.safetensors"))
        return directory

    @classmethod
    def load(cls, directory: str | Path, device: str | torch.device = "cpu") -> SceneModel:
        directory = Path(directory)
        meta = load_meta(directory)
        if "scene_model" not in meta:
            raise ValueError(
                f"{directory} holds a splat without objects (trained with train_splat?); "
                "train it with the 'train' behaviour or `pogs-bt model build`"
            )
        splat, _ = load_model(directory, device)
        sm = meta["scene_model"]
        objects = []
        gid = splat.group_ids.cpu().numpy()
        for o in sm["objects"]:
            objects.append(
                SceneObject(
                    o["id"],
                    o["name"],
                    o["label"],
                    np.flatnonzero(gid == o["id"]),
                    np.asarray(o["T_world_obj"], float),
                    np.asarray(o["size"], float),
                    o.get("label_votes", {}),
                )
            )
        pca = FeaturePCA.load(directory / "pca.npz") if (directory / "pca.npz").is_file() else None
        grouping = None
        g = sm.get("grouping")
        if g and (directory / "grouping.safetensors").is_file():
            from safetensors.torch import load_file

            grouping = GroupingField(np.asarray(g["box_min"]), np.asarray(g["box_max"]), g["dim"])
            grouping.load_state_dict(load_file(str(directory / "grouping.safetensors")))
            grouping = grouping.to(device)
        return cls(
            splat,
            objects,
            sm["encoder"],
            sm.get("encoder_options", {}),
            pca,
            sm["table_z"],
            grouping,
            meta,
        )


# --- the build -----------------------------------------------------------------------


def table_height(dataset: Dataset) -> float:
    """Table z from the scan's fitted plane (at the cameras' mean xy), else the 2nd percentile."""
    plane = dataset.meta.get("table_plane")
    if plane is not None and abs(plane[2]) > 1e-6:
        xy = np.mean([f.T_world_camera[:2, 3] for f in dataset.frames], axis=0)
        return float(-(plane[0] * xy[0] + plane[1] * xy[1] + plane[3]) / plane[2])
    from pogs_bt.perception.splat.ply import read_points

    if dataset.ply_path is not None:
        return float(np.percentile(read_points(dataset.ply_path)[0][:, 2], 2))
    return 0.0


def write_teacher_features(
    dataset: Dataset, encoder: Encoder, dim: int, should_stop: Callable[[], bool] | None = None
) -> FeaturePCA:
    """Encode every view, fit the basis on all of them, write reduced maps into the dataset."""
    maps = []
    for f in dataset.frames:
        if should_stop is not None and should_stop():
            raise InterruptedError("cancelled")
        maps.append(encoder.encode(f.image()))
    pca = FeaturePCA.fit(maps, dim)
    entries = {}
    for i, (f, m) in enumerate(zip(dataset.frames, maps, strict=True)):
        entries[i] = write_features(dataset.root, i, pca.transform(m))
        f.feature_path = dataset.root / entries[i]["feature_file_path"]
    update_frames(dataset.root, entries, {"teacher": encoder.name, "teacher_dim": dim})
    pca.save(dataset.root / "pca.npz")
    return pca


def label_views(dataset: Dataset) -> list[tuple]:
    out = []
    for f in dataset.frames:
        masks, labels = f.masks()
        if masks:
            out.append((f.K, f.T_world_camera, f.depth(), masks, labels))
    return out


@dataclass
class BuildReport:
    seconds: dict[str, float]
    heldout_psnr: float | None
    train_psnr: float
    gaussians: int
    objects: list[str]
    backend: str
    history: dict[str, list]


def build_scene_model(
    dataset: Dataset | str | Path,
    config: SceneModelConfig | None = None,
    progress: Progress | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> tuple[SceneModel, BuildReport]:
    cfg = config or SceneModelConfig()
    ds = dataset if isinstance(dataset, Dataset) else load_dataset(dataset)
    say = progress or (lambda stage, frac, msg: None)
    stop = should_stop or (lambda: False)
    seconds: dict[str, float] = {}
    done = 0.0

    t = time.monotonic()
    say("features", 0.0, f"encoding {len(ds.frames)} views ({cfg.encoder})")
    encoder = make_encoder(cfg.encoder, **cfg.encoder_options)
    pca = write_teacher_features(ds, encoder, cfg.feature_dim, stop)
    seconds["features"] = time.monotonic() - t
    done += STAGE_SHARE["features"]

    t = time.monotonic()

    def splat_progress(rec: dict[str, float]) -> None:
        frac = rec["step"] / max(rec["total"], 1)
        say(
            "splat",
            done + STAGE_SHARE["splat"] * frac,
            f"step {rec['step']}/{rec['total']} PSNR {rec['psnr']:.1f} dB "
            f"{rec['gaussians']} Gaussians",
        )

    result = train(ds, cfg.splat, progress=splat_progress, should_stop=stop)
    if stop():
        raise InterruptedError("cancelled")
    splat = result.model
    seconds["splat"] = time.monotonic() - t
    done += STAGE_SHARE["splat"]

    t = time.monotonic()
    views = [(i, f) for i, f in enumerate(ds.frames) if f.mask_path is not None]
    if not views:
        raise ValueError(
            f"{ds.root}: no view has instance masks; scan with masks: sim_detector or tabletop"
        )
    cams = [
        Camera.from_pose(f.T_world_camera, f.K, f.width, f.height, splat.device) for _, f in views
    ]
    mviews = mask_views(
        splat, cams, [f.masks()[0] for _, f in views], cfg.grouping.render_width, cfg.grouping.top_k
    )

    def group_progress(rec: dict[str, float]) -> None:
        frac = rec["step"] / max(rec["total"], 1)
        say(
            "grouping",
            done + STAGE_SHARE["grouping"] * frac,
            f"step {rec['step']}/{rec['total']} loss {rec['loss']:.3f}",
        )

    grouping = train_grouping(splat, mviews, cfg.grouping, group_progress, stop)
    if stop():
        raise InterruptedError("cancelled")
    seconds["grouping"] = time.monotonic() - t
    done += STAGE_SHARE["grouping"]

    t = time.monotonic()
    say("objects", done, "clustering")
    table_z = table_height(ds)
    means = splat.params["means"].detach().cpu().numpy()
    opac = torch.sigmoid(splat.params["opacities"]).detach().cpu().numpy()
    emb = grouping.embeddings.cpu().numpy()
    bg = grouping.field.background().cpu().numpy()
    ids = cluster_gaussians(means, emb, opac, bg, table_z, cfg.cluster)
    objects = build_objects(means, opac, ids, label_views(ds))
    splat.group_ids = torch.as_tensor(ids, dtype=torch.long, device=splat.device)
    seconds["objects"] = time.monotonic() - t
    say("objects", 1.0, f"{len(objects)} objects: {', '.join(o.name for o in objects)}")

    model = SceneModel(
        splat,
        objects,
        cfg.encoder,
        cfg.encoder_options,
        pca,
        table_z,
        grouping.field,
        {
            "preset": cfg.splat.preset,
            "backend": result.backend,
            "config": config_dict(cfg.splat),
            "grouping_config": asdict(cfg.grouping),
            "cluster_config": asdict(cfg.cluster),
            "heldout_psnr": result.heldout_psnr,
            "dataset": str(ds.root),
        },
    )
    report = BuildReport(
        seconds,
        result.heldout_psnr,
        result.train_psnr,
        splat.num_gaussians,
        [o.name for o in objects],
        result.backend,
        {"splat": result.history, "grouping": grouping.history},
    )
    return model, report
