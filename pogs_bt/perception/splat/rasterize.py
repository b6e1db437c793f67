"""One rasteriser interface, two backends: ``torch`` (any device) and ``gsplat`` (CUDA).

Both return the same :class:`Render`: RGB, any number of feature channels, expected
depth and alpha for a batch of cameras, plus the ``info`` dict gsplat's
densification strategies read (``means2d`` with its gradient, ``radii``, ``width``,
``height``, ``n_cameras``, ``gaussian_ids``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import torch

from pogs_bt.perception.splat import raster_torch
from pogs_bt.perception.splat.sh import eval_sh

Backend = Literal["torch", "gsplat"]


@dataclass
class Render:
    rgb: torch.Tensor | None  # (C, H, W, 3)
    features: torch.Tensor | None  # (C, H, W, F)
    depth: torch.Tensor | None  # (C, H, W, 1): expected depth, 0 where alpha is 0
    alpha: torch.Tensor  # (C, H, W, 1)
    info: dict[str, Any]
    # (C, H, W, 1): sum of blend weight x depth, what compositing over a background needs
    # (the tracker); ``depth`` is this over alpha
    depth_acc: torch.Tensor | None = None


def gsplat_available() -> bool:
    if not torch.cuda.is_available():
        return False
    try:
        import gsplat  # noqa: F401
    except ImportError:
        return False
    return True


def choose_backend(device: str | torch.device) -> Backend:
    """``auto``/cuda devices use gsplat when it imports; everything else the torch backend."""
    dev = torch.device(device) if not isinstance(device, torch.device) else device
    return "gsplat" if dev.type == "cuda" and gsplat_available() else "torch"


def resolve_device(device: str) -> torch.device:
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device == "cuda" and not torch.cuda.is_available():
        raise RuntimeError(
            "device: cuda was asked for, but torch sees no CUDA GPU (use auto or cpu)"
        )
    return torch.device(device)


def _colours(
    means: torch.Tensor,
    sh: torch.Tensor | None,
    sh_degree: int,
    viewmats: torch.Tensor,
    features: torch.Tensor | None,
) -> torch.Tensor | None:
    """Per-camera values to blend: (C, N, 3 + F) with view-dependent RGB from SH."""
    C = viewmats.shape[0]
    parts = []
    if sh is not None:
        R, t = viewmats[:, :3, :3], viewmats[:, :3, 3]
        cam_pos = -torch.einsum("cji,cj->ci", R, t)  # camera centres in world
        dirs = means[None] - cam_pos[:, None, :]
        dirs = dirs / dirs.norm(dim=-1, keepdim=True).clamp(min=1e-9)
        k = (sh_degree + 1) ** 2
        rgb = eval_sh(sh_degree, sh[None, :, :k, :].expand(C, -1, -1, -1), dirs).clamp(min=0.0)
        parts.append(rgb)
    if features is not None:
        parts.append(features[None].expand(C, -1, -1))
    return torch.cat(parts, dim=-1) if parts else None


def rasterize(
    means: torch.Tensor,
    quats: torch.Tensor,
    scales: torch.Tensor,
    opacities: torch.Tensor,
    viewmats: torch.Tensor,
    Ks: torch.Tensor,
    width: int,
    height: int,
    sh: torch.Tensor | None = None,
    sh_degree: int = 0,
    features: torch.Tensor | None = None,
    backend: Backend = "torch",
    background: torch.Tensor | None = None,
    near: float = 0.01,
    far: float = 1e10,
    layer: int = 32,
    expected_depth: bool = True,
) -> Render:
    """Render N Gaussians into C cameras.

    ``means`` (N, 3) world, ``quats`` (N, 4) wxyz (any norm), ``scales`` (N, 3) metres
    (not log), ``opacities`` (N,) in [0, 1], ``viewmats`` (C, 4, 4) world-to-camera
    (OpenCV), ``Ks`` (C, 3, 3); ``sh`` (N, K, 3) SH coefficients; ``features`` (N, F).
    ``layer``: torch backend, Gaussians blended per pass of a tile; larger suits few
    Gaussians piled deep in few tiles (the tracker's objects), smaller a whole scene.
    ``expected_depth=False``: only ``depth_acc`` (no division by alpha): a tracker step
    renders ten times, and on a GPU each elementwise op is a kernel launch both ways.
    """
    values = _colours(means, sh, sh_degree, viewmats, features)
    n_rgb = 3 if sh is not None else 0
    if backend == "gsplat":
        return _rasterize_gsplat(
            means,
            quats,
            scales,
            opacities,
            viewmats,
            Ks,
            width,
            height,
            values,
            n_rgb,
            background,
            near,
            far,
            expected_depth,
        )
    means2d, conics, depths, radii, visible = raster_torch.project(
        means, quats, scales, viewmats, Ks, width, height, near, far
    )
    C = viewmats.shape[0]
    images, alphas = [], []
    for c in range(C):
        vals = (
            depths[c][:, None] if values is None else torch.cat([values[c], depths[c][:, None]], -1)
        )
        img, alpha = raster_torch.rasterize_camera(
            means2d[c],
            conics[c],
            opacities,
            vals,
            radii[c],
            depths[c],
            visible[c],
            width,
            height,
            layer,
        )
        images.append(img)
        alphas.append(alpha)
    image = torch.stack(images)
    alpha = torch.stack(alphas)
    info = {
        "means2d": means2d,
        "radii": radii,
        "width": width,
        "height": height,
        "n_cameras": C,
        "gaussian_ids": None,
        "depths": depths,
        "visible": visible,
    }
    return _split(image, alpha, n_rgb, background, info, expected_depth)


def _split(
    image: torch.Tensor,
    alpha: torch.Tensor,
    n_rgb: int,
    background: torch.Tensor | None,
    info: dict[str, Any],
    expected_depth: bool = True,
) -> Render:
    acc_depth = image[..., -1:]
    depth = (
        torch.where(alpha > 1e-6, acc_depth / alpha.clamp(min=1e-6), torch.zeros_like(acc_depth))
        if expected_depth
        else None
    )
    rgb = image[..., :n_rgb] if n_rgb else None
    if rgb is not None and background is not None:
        rgb = rgb + (1.0 - alpha) * background
    feats = image[..., n_rgb:-1] if image.shape[-1] - 1 > n_rgb else None
    return Render(rgb, feats, depth, alpha, info, acc_depth)


def _rasterize_gsplat(
    means,
    quats,
    scales,
    opacities,
    viewmats,
    Ks,
    width,
    height,
    values,
    n_rgb,
    background,
    near,
    far,
    expected_depth=True,
) -> Render:
    from gsplat import rasterization

    C = viewmats.shape[0]
    if values is None:
        values = torch.zeros(C, means.shape[0], 1, device=means.device)
    image, alpha, info = rasterization(
        means,
        quats,
        scales,
        opacities,
        values,
        viewmats,
        Ks,
        width,
        height,
        near_plane=near,
        far_plane=far,
        sh_degree=None,
        packed=False,
        render_mode="RGB+D",  # accumulated depth, as the torch backend's last channel
    )
    if values.shape[-1] == 1 and n_rgb == 0:
        image = image[..., -1:]
    info = {**info, "n_cameras": C, "width": width, "height": height}
    info.setdefault("gaussian_ids", None)
    return _split(image, alpha, n_rgb, background, info, expected_depth)


@torch.no_grad()
def pixel_weights(
    means: torch.Tensor,
    quats: torch.Tensor,
    scales: torch.Tensor,
    opacities: torch.Tensor,
    viewmat: torch.Tensor,
    K: torch.Tensor,
    width: int,
    height: int,
    k: int = 16,
    near: float = 0.01,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Each pixel's ``k`` strongest Gaussians (ids (H, W, k), -1 none) and blending weights.

    With geometry held fixed, any per-Gaussian value then renders as a weighted gather,
    which is exact up to the dropped weak contributions (``1 - weights.sum(-1)`` minus the
    transmittance left, per pixel).
    """
    means2d, conics, depths, radii, visible = raster_torch.project(
        means, quats, scales, viewmat[None], K[None], width, height, near, 1e10
    )
    return raster_torch.top_weights(
        means2d[0], conics[0], opacities, radii[0], depths[0], visible[0], width, height, k
    )


def rasterize_placements(
    means: torch.Tensor,
    quats: torch.Tensor,
    scales: torch.Tensor,
    opacities: torch.Tensor,
    viewmat: torch.Tensor,
    K: torch.Tensor,
    width: int,
    height: int,
    features: torch.Tensor | None,
    backend: Backend = "torch",
    layer: int = 32,
) -> tuple[torch.Tensor | None, torch.Tensor, torch.Tensor]:
    """The same Gaussians at B placements (``means`` (B, N, 3), ``quats`` (B, N, 4);
    ``scales`` (N, 3), ``opacities`` (N,), ``features`` (N, F) shared) into one camera:
    blended features (B, H, W, F) or None, alpha (B, H, W) and the blend-weighted depth
    sum (B, H, W).

    Why: the tracker judges several pose sets of one frame (its fit and the last poses,
    hypotheses); gsplat renders them as one batch, one call's kernels instead of B. The
    torch backend renders them in turn (the same images)."""
    B = means.shape[0]
    if backend == "gsplat":
        from gsplat import rasterization

        N = means.shape[1]
        values = (
            features[None].expand(B, N, features.shape[-1])
            if features is not None
            else torch.zeros(B, N, 1, device=means.device, dtype=means.dtype)
        )
        image, alpha, _ = rasterization(
            means,
            quats,
            scales[None].expand(B, N, 3),
            opacities[None].expand(B, N),
            values,
            viewmat[None, None].expand(B, 1, 4, 4),
            K[None, None].expand(B, 1, 3, 3),
            width,
            height,
            near_plane=0.01,
            far_plane=1e10,
            sh_degree=None,
            packed=False,
            render_mode="RGB+D",
        )
        image, alpha = image[:, 0], alpha[:, 0, ..., 0]
        acc = image[..., :-1] if features is not None else None
        return acc, alpha, image[..., -1]
    outs = [
        rasterize(
            means[b],
            quats[b],
            scales,
            opacities,
            viewmat[None],
            K[None],
            width,
            height,
            features=features,
            backend=backend,
            layer=layer,
            expected_depth=False,
        )
        for b in range(B)
    ]
    acc = torch.cat([o.features for o in outs]) if features is not None else None
    return (
        acc,
        torch.cat([o.alpha[..., 0] for o in outs]),
        torch.cat([o.depth_acc[..., 0] for o in outs]),
    )
