"""Training a splat on posed views: RGB L1 + D-SSIM, robust depth, feature distillation.

Densification and pruning are gsplat's ``DefaultStrategy``, acting on our explicit
``params``/``optimizers``/``info`` (the torch backend fills the same ``info`` keys),
so the same strategy runs on both backends.

A loop is a loop (as gsplat's simple_trainer): sample a view, render, loss,
backward, strategy, step. ``progress`` is called every ``report_every`` steps and
``should_stop`` lets a job cancel between steps.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from pogs_bt.perception.splat.dataset import Dataset
from pogs_bt.perception.splat.model import Camera, GaussianModel
from pogs_bt.perception.splat.ply import read_points
from pogs_bt.perception.splat.rasterize import choose_backend, resolve_device


@dataclass
class TrainConfig:
    """Every setting of a training run; presets fill it, missions override any field."""

    preset: str = "fast"
    steps: int = 1500
    resolution_scale: float = 1.0  # of the dataset's images
    sh_degree: int = 1
    sh_increase_every: int = 500
    ssim_lambda: float = 0.2
    depth_lambda: float = 0.05
    depth_outlier: float = 0.1  # relative depth error above which a pixel is an outlier
    feature_lambda: float = 1.0
    opacity_reg: float = 0.0
    scale_reg: float = 0.0
    lr_means: float = 1.6e-4  # times the scene extent
    lr_scales: float = 5e-3
    lr_quats: float = 1e-3
    lr_opacities: float = 5e-2
    lr_sh0: float = 2.5e-3
    lr_shN: float = 2.5e-3 / 20
    lr_features: float = 2.5e-3
    refine_start: int = 200
    refine_stop: int = 1200
    refine_every: int = 100
    reset_every: int = 100_000
    grow_grad2d: float = 0.0002
    prune_opacity: float = 0.005
    max_gaussians: int = 60_000
    initial_opacity: float = 0.5
    initial_scale: float = 0.5  # times the mean 3-NN distance: less overlap, faster on a CPU
    background: tuple[float, float, float] = (0.0, 0.0, 0.0)
    holdout_every: int = 8
    report_every: int = 25
    device: str = "auto"
    backend: str = "auto"
    seed: int = 0


PRESETS: dict[str, dict[str, Any]] = {
    # CPU-friendly: views at 0.4 scale (256 x 144 from 640 x 360), SH degree 1, 500 steps.
    "fast": {
        "steps": 500,
        "resolution_scale": 0.4,
        "sh_degree": 1,
        "sh_increase_every": 250,
        "refine_start": 100,
        "refine_stop": 380,
        "refine_every": 50,
        "max_gaussians": 45_000,
    },
    # A GPU schedule (splatfacto-like, shortened): full resolution, SH degree 3.
    "full": {
        "steps": 4000,
        "resolution_scale": 1.0,
        "sh_degree": 3,
        "sh_increase_every": 800,
        "refine_start": 300,
        "refine_stop": 3000,
        "refine_every": 100,
        "reset_every": 2000,
        "max_gaussians": 250_000,
    },
}


def make_config(preset: str = "fast", **overrides: Any) -> TrainConfig:
    if preset not in PRESETS:
        raise KeyError(f"unknown preset '{preset}'; presets: {sorted(PRESETS)}")
    unknown = set(overrides) - set(TrainConfig.__dataclass_fields__)
    if unknown:
        raise KeyError(f"unknown training settings {sorted(unknown)}")
    return replace(TrainConfig(preset=preset), **{**PRESETS[preset], **overrides})


# --- losses ---------------------------------------------------------------------------


def _gaussian_window(
    size: int = 11, sigma: float = 1.5, device: torch.device | None = None
) -> torch.Tensor:
    x = torch.arange(size, dtype=torch.float32, device=device) - size // 2
    g = torch.exp(-(x**2) / (2 * sigma**2))
    g = g / g.sum()
    return (g[:, None] * g[None, :])[None, None]


def ssim(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Mean SSIM of two images (H, W, C) in [0, 1] with an 11x11 Gaussian window."""
    x = a.permute(2, 0, 1)[:, None]
    y = b.permute(2, 0, 1)[:, None]
    w = _gaussian_window(device=a.device)
    pad = w.shape[-1] // 2
    mu_x, mu_y = F.conv2d(x, w, padding=pad), F.conv2d(y, w, padding=pad)
    sxx = F.conv2d(x * x, w, padding=pad) - mu_x**2
    syy = F.conv2d(y * y, w, padding=pad) - mu_y**2
    sxy = F.conv2d(x * y, w, padding=pad) - mu_x * mu_y
    c1, c2 = 0.01**2, 0.03**2
    s = ((2 * mu_x * mu_y + c1) * (2 * sxy + c2)) / ((mu_x**2 + mu_y**2 + c1) * (sxx + syy + c2))
    return s.mean()


def psnr(a: torch.Tensor, b: torch.Tensor, valid: torch.Tensor | None = None) -> float:
    """PSNR in dB of images in [0, 1]; only over ``valid`` (H, W, 1) pixels when given."""
    err = (a.clamp(0, 1) - b) ** 2
    mse = (err[valid.expand_as(err)] if valid is not None else err).mean().item()
    return 10 * math.log10(1.0 / max(mse, 1e-12))


def depth_loss(rendered: torch.Tensor, observed: torch.Tensor, outlier: float) -> torch.Tensor:
    """L1 on relative depth error, ignoring holes (0) and outliers (stereo mismatches)."""
    valid = observed > 0
    rel = (rendered - observed).abs() / observed.clamp(min=1e-3)
    valid = valid & (rel < outlier)
    if not bool(valid.any()):
        return rendered.sum() * 0.0
    return rel[valid].mean()


# --- views -----------------------------------------------------------------------------


@dataclass
class View:
    camera: Camera
    rgb: torch.Tensor
    depth: torch.Tensor | None
    features: torch.Tensor | None
    valid: torch.Tensor | None = None  # (H, W, 1) bool; None: every pixel


def load_views(
    dataset: Dataset, indices: list[int], scale: float, device: torch.device
) -> list[View]:
    import cv2

    views = []
    for i in indices:
        f = dataset.frames[i]
        w, h = max(1, round(f.width * scale)), max(1, round(f.height * scale))
        rgb = f.image()
        if (w, h) != (rgb.shape[1], rgb.shape[0]):
            rgb = cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA)
        d = f.depth()
        if d is not None and (w, h) != (d.shape[1], d.shape[0]):
            d = cv2.resize(d, (w, h), interpolation=cv2.INTER_NEAREST_EXACT)
        feats = f.features()
        ignore = f.ignore()
        valid = None
        if ignore is not None:
            ignore = cv2.resize(
                ignore.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST_EXACT
            )
            valid = torch.tensor(ignore == 0, device=device)[..., None]
        cam = Camera.from_pose(f.T_world_camera, f.K, f.width, f.height, device).scaled(w / f.width)
        views.append(
            View(
                cam,
                torch.tensor(rgb, device=device),
                torch.tensor(d, device=device)[..., None] if d is not None else None,
                torch.tensor(feats, device=device) if feats is not None else None,
                valid,
            )
        )
    return views


@torch.no_grad()
def seed_features(model: GaussianModel, views: list[View], depth_tolerance: float = 0.03) -> int:
    """Start each Gaussian's feature at the mean teacher feature of the pixels it lands on
    in the views that see it (depth-tested), the way colours start from the seed cloud.

    From zero, Adam moves a feature by about its learning rate per step, so a short
    schedule (a few hundred steps) leaves rendered features at a fraction of the
    teacher's scale; the tracker then compares live features against shrunken ones and
    the feature term stops telling objects apart. Returns how many Gaussians were seen.
    """
    if "features" not in model.params:
        return 0
    means = model.params["means"]
    dim = model.params["features"].shape[1]
    total = torch.zeros(len(means), dim, device=means.device)
    count = torch.zeros(len(means), device=means.device)
    for v in views:
        if v.features is None:
            continue
        cam = v.camera
        pc = means @ cam.viewmat[:3, :3].T + cam.viewmat[:3, 3]
        z = pc[:, 2]
        ok = z > 0.05
        zs = torch.where(ok, z, torch.ones_like(z))
        u = cam.K[0, 0] * pc[:, 0] / zs + cam.K[0, 2]  # rasteriser convention: centres at +0.5
        w = cam.K[1, 1] * pc[:, 1] / zs + cam.K[1, 2]
        ok &= (u >= 0) & (u < cam.width) & (w >= 0) & (w < cam.height)
        if v.depth is not None:
            dh, dw = v.depth.shape[:2]
            du = (u * dw / cam.width).long().clamp(0, dw - 1)
            dv = (w * dh / cam.height).long().clamp(0, dh - 1)
            d = v.depth[dv, du, 0]
            ok &= (d > 0) & ((d - z).abs() < depth_tolerance)
        fh, fw = v.features.shape[:2]
        fu = (u * fw / cam.width).long().clamp(0, fw - 1)
        fv = (w * fh / cam.height).long().clamp(0, fh - 1)
        total[ok] += v.features[fv[ok], fu[ok]]
        count[ok] += 1
    seen = count > 0
    model.params["features"][seen] = total[seen] / count[seen, None]
    return int(seen.sum())


# --- the trainer -----------------------------------------------------------------------


@dataclass
class TrainResult:
    model: GaussianModel
    config: TrainConfig
    steps: int
    seconds: float
    train_psnr: float
    heldout_psnr: float | None
    history: list[dict[str, float]]
    backend: str


Progress = Callable[[dict[str, float]], None]


def scene_extent(dataset: Dataset) -> float:
    centres = np.array([f.T_world_camera[:3, 3] for f in dataset.frames])
    return float(np.linalg.norm(centres - centres.mean(0), axis=1).max() * 1.1)


def train(
    dataset: Dataset,
    config: TrainConfig,
    model: GaussianModel | None = None,
    progress: Progress | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> TrainResult:
    from gsplat.strategy import DefaultStrategy

    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    device = resolve_device(config.device)
    backend = choose_backend(device) if config.backend == "auto" else config.backend
    train_ids, test_ids = dataset.split(config.holdout_every)
    views = load_views(dataset, train_ids, config.resolution_scale, device)
    test_views = load_views(dataset, test_ids, config.resolution_scale, device)
    feature_dim = views[0].features.shape[-1] if views[0].features is not None else 0
    if model is None:
        if dataset.ply_path is None:
            raise ValueError("the dataset names no seed point cloud (ply_file_path)")
        xyz, rgb = read_points(dataset.ply_path)
        model = GaussianModel.from_points(
            xyz,
            rgb,
            feature_dim,
            config.sh_degree,
            config.initial_opacity,
            device,
            config.initial_scale,
        )
        if feature_dim:
            seed_features(model, views)
    model.active_sh_degree = 0
    extent = scene_extent(dataset)
    lrs = {
        "means": config.lr_means * extent,
        "scales": config.lr_scales,
        "quats": config.lr_quats,
        "opacities": config.lr_opacities,
        "sh0": config.lr_sh0,
        "shN": config.lr_shN,
        "features": config.lr_features,
    }
    optimizers = {k: torch.optim.Adam([p], lr=lrs[k], eps=1e-15) for k, p in model.params.items()}
    strategy = DefaultStrategy(
        prune_opa=config.prune_opacity,
        grow_grad2d=config.grow_grad2d,
        refine_start_iter=config.refine_start,
        refine_stop_iter=config.refine_stop,
        refine_every=config.refine_every,
        reset_every=config.reset_every,
        verbose=False,
    )
    strategy.check_sanity(model.params, optimizers)
    state = strategy.initialize_state(scene_scale=extent)
    background = torch.tensor(config.background, device=device, dtype=torch.float32)
    means_scheduler = torch.optim.lr_scheduler.ExponentialLR(
        optimizers["means"], gamma=0.01 ** (1.0 / max(config.steps, 1))
    )
    history: list[dict[str, float]] = []
    t0 = time.monotonic()
    step = 0
    last_psnr = 0.0
    for step in range(config.steps):
        if should_stop is not None and should_stop():
            break
        if step > 0 and step % config.sh_increase_every == 0:
            model.active_sh_degree = min(model.active_sh_degree + 1, model.max_sh_degree)
        view = views[int(rng.integers(len(views)))]
        out = model.render(
            [view.camera], backend=backend, with_features=feature_dim > 0, background=background
        )
        rgb = out.rgb[0]
        if view.valid is not None:  # ignored pixels match their target: no loss, no gradient
            rgb = torch.where(view.valid, rgb, view.rgb)
        l1 = (rgb - view.rgb).abs().mean()
        loss = (1 - config.ssim_lambda) * l1 + config.ssim_lambda * (1 - ssim(rgb, view.rgb))
        if view.depth is not None and config.depth_lambda > 0:
            loss = loss + config.depth_lambda * depth_loss(
                out.depth[0], view.depth, config.depth_outlier
            )
        if feature_dim and view.features is not None and config.feature_lambda > 0:
            rendered = out.features[0].permute(2, 0, 1)[None]
            target = view.features.permute(2, 0, 1)[None]
            rendered = F.interpolate(
                rendered, size=target.shape[-2:], mode="bilinear", align_corners=False
            )
            loss = loss + config.feature_lambda * F.mse_loss(rendered, target)
        if config.opacity_reg > 0:
            loss = loss + config.opacity_reg * torch.sigmoid(model.params["opacities"]).mean()
        if config.scale_reg > 0:
            loss = loss + config.scale_reg * torch.exp(model.params["scales"]).mean()
        strategy.step_pre_backward(model.params, optimizers, state, step, out.info)
        loss.backward()
        for opt in optimizers.values():
            opt.step()
            opt.zero_grad(set_to_none=True)
        means_scheduler.step()
        if model.num_gaussians < config.max_gaussians:  # at the budget, densification pauses
            strategy.step_post_backward(
                model.params, optimizers, state, step, out.info, packed=False
            )
        if len(model.group_ids) != model.num_gaussians:
            model.group_ids = torch.full(
                (model.num_gaussians,), -1, dtype=torch.long, device=device
            )
        if step % config.report_every == 0 or step == config.steps - 1:
            last_psnr = psnr(rgb.detach(), view.rgb)
            record = {
                "step": step,
                "loss": float(loss.item()),
                "psnr": last_psnr,
                "gaussians": model.num_gaussians,
                "seconds": time.monotonic() - t0,
            }
            history.append(record)
            if progress is not None:
                progress({**record, "total": config.steps})
    heldout = evaluate(model, test_views, backend, background) if test_views else None
    return TrainResult(
        model, config, step + 1, time.monotonic() - t0, last_psnr, heldout, history, backend
    )


@torch.no_grad()
def evaluate(
    model: GaussianModel, views: list[View], backend: str, background: torch.Tensor
) -> float:
    """Mean PSNR over held-out views (pixels of the scene: the robot's own are left out)."""
    scores = []
    for v in views:
        out = model.render([v.camera], backend=backend, background=background)
        scores.append(psnr(out.rgb[0], v.rgb, v.valid))
    return float(np.mean(scores))


def train_job(dataset: Dataset, config: TrainConfig, model: GaussianModel | None = None):
    """Training as a cancellable compute job (see pogs_bt.jobs): progress and a sentence
    for the behaviour's feedback; cancelling stops between steps."""
    from pogs_bt.jobs import JobContext, ThreadJob

    def run(ctx: JobContext) -> TrainResult:
        def report(rec: dict[str, float]) -> None:
            ctx.report(
                rec["step"] / max(rec["total"], 1),
                f"step {rec['step']}/{rec['total']} loss {rec['loss']:.3f} "
                f"PSNR {rec['psnr']:.1f} dB {rec['gaussians']} Gaussians",
            )

        return train(dataset, config, model, progress=report, should_stop=lambda: ctx.cancelled)

    return ThreadJob("train splat", run)


def config_dict(config: TrainConfig) -> dict[str, Any]:
    return asdict(config)
