"""The grouping field: position -> unit embedding, trained contrastively on 2D instance masks.

As in POGS (and GARField before it), a multi-resolution hash grid plus a small MLP maps a
3D point to an embedding. Each Gaussian takes the embedding at its mean; those are
rendered per pixel through the splat like colour (geometry detached, so grouping never
moves the splat) and compared with the view's masks:

* pull: every pixel of a mask towards that mask's mean embedding;
* push: the means of different masks apart, with a hinge at ``margin``;
* background: pixels in no mask (the table, the floor) towards one fixed unit vector.

Objects are then clusters of Gaussian embeddings (:mod:`pogs_bt.perception.objects`).
Pure torch, so it runs where the splat runs (CPU or CUDA).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from pogs_bt.perception.splat.model import Camera, GaussianModel

_PRIMES = (1, 2654435761, 805459861)


class HashGrid(torch.nn.Module):
    """Multi-resolution hash encoding (Instant-NGP) over an axis-aligned box, in torch.

    ``levels`` grids from ``base_resolution`` to ``max_resolution`` cells along the box's
    longest side, ``features`` learnable values per corner, ``2**log2_table`` entries per
    level (levels coarse enough to fit are stored densely, without collisions).
    """

    def __init__(
        self,
        box_min: np.ndarray,
        box_max: np.ndarray,
        levels: int = 6,
        features: int = 2,
        log2_table: int = 15,
        base_resolution: int = 8,
        max_resolution: int = 128,
    ) -> None:
        super().__init__()
        self.register_buffer("box_min", torch.as_tensor(np.asarray(box_min), dtype=torch.float32))
        size = torch.as_tensor(np.asarray(box_max) - np.asarray(box_min), dtype=torch.float32)
        self.register_buffer("box_size", size.clamp(min=1e-3).max().expand(3).clone())
        growth = math.exp(math.log(max_resolution / base_resolution) / max(levels - 1, 1))
        self.resolutions = [int(base_resolution * growth**i) for i in range(levels)]
        self.table_size = 2**log2_table
        self.features = features
        sizes = [min(self.table_size, (r + 1) ** 3) for r in self.resolutions]
        # one table for all levels (one gather per call); levels coarse enough to fit are
        # indexed densely, the rest hashed
        self.table = torch.nn.Parameter(torch.empty(sum(sizes), features).uniform_(-1e-4, 1e-4))
        self.register_buffer(
            "res", torch.tensor(self.resolutions, dtype=torch.int64), persistent=False
        )
        self.register_buffer("sizes", torch.tensor(sizes, dtype=torch.int64), persistent=False)
        self.register_buffer("offsets", torch.cumsum(self.sizes, 0) - self.sizes, persistent=False)
        self.register_buffer("dense", self.sizes == (self.res + 1) ** 3, persistent=False)
        self.register_buffer(
            "corners",
            torch.tensor([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)]),
            persistent=False,
        )

    @property
    def out_dim(self) -> int:
        return len(self.resolutions) * self.features

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        u = ((x - self.box_min) / self.box_size).clamp(0.0, 1.0)
        res = self.res[None, :, None]  # (1, L, 1)
        p = u[:, None, :] * res  # (N, L, 3)
        base = torch.minimum(p.floor().long(), res - 1)
        frac = p - base
        idx = base[:, :, None, :] + self.corners[None, None]  # (N, L, 8, 3)
        r1 = (res + 1)[..., None]  # (1, L, 1, 1)
        dense = (idx[..., 0] * r1[..., 0] + idx[..., 1]) * r1[..., 0] + idx[..., 2]
        hashed = (
            (idx[..., 0] * _PRIMES[0]) ^ (idx[..., 1] * _PRIMES[1]) ^ (idx[..., 2] * _PRIMES[2])
        )
        h = torch.where(self.dense[None, :, None], dense, hashed) % self.sizes[None, :, None]
        h = h + self.offsets[None, :, None]
        c = self.corners.bool()[None, None]  # (1, 1, 8, 3)
        w = torch.where(c, frac[:, :, None, :], 1 - frac[:, :, None, :]).prod(-1)  # (N, L, 8)
        vals = self.table[h] * w[..., None]  # (N, L, 8, F)
        return vals.sum(2).reshape(len(x), -1)


class GroupingField(torch.nn.Module):
    """Hash grid + MLP -> unit embedding of ``dim`` channels."""

    def __init__(self, box_min: np.ndarray, box_max: np.ndarray, dim: int = 16, hidden: int = 64):
        super().__init__()
        self.dim = dim
        self.grid = HashGrid(box_min, box_max)
        self.mlp = torch.nn.Sequential(
            torch.nn.Linear(self.grid.out_dim, hidden),
            torch.nn.ReLU(),
            torch.nn.Linear(hidden, hidden),
            torch.nn.ReLU(),
            torch.nn.Linear(hidden, dim),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.normalize(self.mlp(self.grid(x)), dim=-1)

    def background(self, device: torch.device | str = "cpu") -> torch.Tensor:
        return torch.full((self.dim,), 1.0 / math.sqrt(self.dim), device=device)


@dataclass
class MaskView:
    """One training view for grouping: its masks and, per pixel, the Gaussians it shows."""

    masks: torch.Tensor  # (M, H, W) bool
    ids: torch.Tensor  # (H, W, k) Gaussian ids, -1 none
    weights: torch.Tensor  # (H, W, k) blending weights

    def render(self, values: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-pixel blend of per-Gaussian ``values`` (N, D): (H, W, D) and alpha (H, W)."""
        w = self.weights
        v = values[self.ids.clamp(min=0)] * (self.ids >= 0)[..., None]
        return (w[..., None] * v).sum(-2), w.sum(-1)


@dataclass
class GroupingConfig:
    steps: int = 300
    dim: int = 16
    lr: float = 1e-2
    margin: float = 1.0
    background_weight: float = 0.1
    min_mask_fraction: float = 0.002  # masks smaller than this part of the view are skipped
    render_width: int = 160  # views are rasterised at this width (grouping is coarse)
    top_k: int = 8  # Gaussians kept per pixel for the fixed-geometry blend
    pixels_per_step: int = 2048  # random pixels of one view per step (POGS samples too)
    alpha_min: float = 0.5  # pixels the splat barely covers carry no grouping signal
    seed: int = 0
    report_every: int = 25


def contrastive_loss(
    emb: torch.Tensor,
    valid: torch.Tensor,
    masks: torch.Tensor,
    background: torch.Tensor,
    margin: float,
    background_weight: float,
    min_pixels: int,
) -> torch.Tensor:
    """Pull within masks, push mask means apart (and off ``background``), pull unmasked
    pixels to ``background``.

    ``emb`` (P, D) rendered embeddings of P pixels, ``valid`` (P,) pixels the splat
    covers, ``masks`` (M, P) bool.
    """
    terms: list[torch.Tensor] = []
    means = []
    for m in masks:
        sel = m & valid
        if int(sel.sum()) < min_pixels:
            continue
        f = emb[sel]
        mu = f.mean(0)
        terms.append((f - mu).norm(dim=-1).mean())
        means.append(mu)
    if means:
        # the background is one more group: every mask is pushed off it too, else a mask
        # can settle on the background vector without touching any other mask's mean
        mu = torch.stack([*means, background])
        d = torch.cdist(mu, mu)
        iu = torch.triu_indices(len(mu), len(mu), 1)
        terms.append(F.relu(margin - d[iu[0], iu[1]]).mean())
    unmasked = valid & ~masks.any(0) if len(masks) else valid
    if bool(unmasked.any()):
        terms.append(background_weight * (emb[unmasked] - background).norm(dim=-1).mean())
    if not terms:
        return emb.sum() * 0.0
    return torch.stack(terms).sum() / len(terms)


@dataclass
class GroupingResult:
    field: GroupingField
    embeddings: torch.Tensor  # (N, D) per Gaussian, unit length
    seconds: float
    history: list[dict[str, float]] = field(default_factory=list)


def mask_views(
    model: GaussianModel,
    cameras: list[Camera],
    masks: list[list[np.ndarray]],
    width: int,
    k: int = 12,
) -> list[MaskView]:
    """Rasterise each view once at ``width`` (which Gaussians every pixel shows, and how
    much); masks are resized (nearest) to match."""
    from pogs_bt.perception.splat.rasterize import pixel_weights

    p = {n: t.detach() for n, t in model.params.items()}
    scales, opac = torch.exp(p["scales"]), torch.sigmoid(p["opacities"])
    out = []
    for cam, ms in zip(cameras, masks, strict=True):
        c = cam.scaled(width / cam.width)
        ids, weights = pixel_weights(
            p["means"], p["quats"], scales, opac, c.viewmat, c.K, c.width, c.height, k
        )
        stack = [
            cv2.resize(
                m.astype(np.uint8), (c.width, c.height), interpolation=cv2.INTER_NEAREST_EXACT
            )
            for m in ms
        ]
        t = (
            torch.tensor(np.stack(stack), dtype=torch.bool, device=cam.K.device)
            if stack
            else torch.zeros(0, c.height, c.width, dtype=torch.bool, device=cam.K.device)
        )
        out.append(MaskView(t, ids, weights))
    return out


def train_grouping(
    model: GaussianModel,
    views: list[MaskView],
    config: GroupingConfig,
    progress: Callable[[dict[str, float]], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> GroupingResult:
    """Fit the grouping field to the masks; returns it and every Gaussian's embedding.

    ``views`` come from :func:`mask_views` on the same (trained, now fixed) model.
    """
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    device = model.device
    means = model.params["means"].detach()
    lo = means.quantile(0.01, dim=0).cpu().numpy() - 0.05
    hi = means.quantile(0.99, dim=0).cpu().numpy() + 0.05
    fld = GroupingField(lo, hi, config.dim).to(device)
    opt = torch.optim.Adam(fld.parameters(), lr=config.lr)
    sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma=0.1 ** (1 / max(config.steps, 1)))
    bg = fld.background(device)
    history: list[dict[str, float]] = []
    t0 = time.monotonic()
    for step in range(config.steps):
        if should_stop is not None and should_stop():
            break
        v = views[int(rng.integers(len(views)))]
        h, wd = v.ids.shape[:2]
        pix = torch.as_tensor(
            rng.choice(h * wd, min(config.pixels_per_step, h * wd), replace=False),
            device=device,
        )
        ids = v.ids.reshape(h * wd, -1)[pix]
        w = v.weights.reshape(h * wd, -1)[pix] * (ids >= 0)
        used, local = torch.unique(ids.clamp(min=0), return_inverse=True)
        emb_g = fld(means[used])
        rendered = (w[..., None] * emb_g[local]).sum(-2)
        alpha = w.sum(-1)
        emb = F.normalize(rendered / alpha[..., None].clamp(min=1e-4), dim=-1)
        valid = alpha > config.alpha_min
        masks = v.masks.reshape(len(v.masks), -1)[:, pix]
        min_px = max(4, int(config.min_mask_fraction * len(pix)))
        loss = contrastive_loss(
            emb, valid, masks, bg, config.margin, config.background_weight, min_px
        )
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        if step % config.report_every == 0 or step == config.steps - 1:
            rec = {"step": step, "loss": float(loss.item()), "seconds": time.monotonic() - t0}
            history.append(rec)
            if progress is not None:
                progress({**rec, "total": config.steps})
    with torch.no_grad():
        emb_all = torch.cat([fld(c) for c in means.split(65536)])
    return GroupingResult(fld, emb_all, time.monotonic() - t0, history)
