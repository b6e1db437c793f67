"""The ``colour_texture`` encoder in torch, for a frame pipeline that stays on the GPU.

The same features as :class:`~pogs_bt.perception.encoders.ColourTextureEncoder` (which
runs in numpy and OpenCV on the CPU) from the same operations: OpenCV's Gaussian kernels
(``cv2.getGaussianKernel``), 3 x 3 Sobel and Laplacian kernels, borders reflected as
OpenCV's default (``BORDER_REFLECT_101``, torch's ``reflect``), and area resizing as
block means. Images whose size divides by the encoder's stride (and by each pyramid
factor) match the numpy encoder to float32 rounding; other sizes use torch's adaptive
area resize, which differs from OpenCV's at the borders of the blocks. Imports torch,
numpy and OpenCV only.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from pogs_bt.perception.encoders import ColourTextureEncoder

_SOBEL_X = torch.tensor([[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]])
_LAPLACIAN = torch.tensor([[2.0, 0.0, 2.0], [0.0, -8.0, 0.0], [2.0, 0.0, 2.0]])


def _gaussian(x: torch.Tensor, k: int, sigma: float) -> torch.Tensor:
    """Separable Gaussian blur of (1, C, H, W) with OpenCV's kernel and border."""
    g = torch.from_numpy(cv2.getGaussianKernel(k, sigma).astype(np.float32).ravel()).to(x)
    c, r = x.shape[1], k // 2
    x = F.conv2d(
        F.pad(x, (r, r, 0, 0), mode="reflect"), g.view(1, 1, 1, k).repeat(c, 1, 1, 1), groups=c
    )
    return F.conv2d(
        F.pad(x, (0, 0, r, r), mode="reflect"), g.view(1, 1, k, 1).repeat(c, 1, 1, 1), groups=c
    )


def _filter3(x: torch.Tensor, kernel: torch.Tensor) -> torch.Tensor:
    """A 3 x 3 correlation of (1, 1, H, W) with OpenCV's default border."""
    return F.conv2d(F.pad(x, (1, 1, 1, 1), mode="reflect"), kernel.to(x).view(1, 1, 3, 3))


def _area(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """(1, C, H, W) resized to ``size`` (h, w) by block means (OpenCV's INTER_AREA where
    the factor is whole)."""
    h, w = x.shape[-2:]
    if (h, w) == size:
        return x
    if h % size[0] == 0 and w % size[1] == 0 and h // size[0] == w // size[1]:
        f = h // size[0]
        return F.avg_pool2d(x, f)
    return F.interpolate(x, size=size, mode="area")


class ColourTextureTorch:
    """:class:`~pogs_bt.perception.encoders.ColourTextureEncoder`'s features on a torch
    device; ``encode`` takes an RGB image (H, W, 3) in [0, 1] as a tensor (or array) and
    returns (H // stride, W // stride, C) float32 on the same device."""

    def __init__(self, settings: ColourTextureEncoder | None = None) -> None:
        self.settings = settings or ColourTextureEncoder()
        self.name = self.settings.name
        self.stride = self.settings.stride

    @torch.no_grad()
    def encode(self, rgb: torch.Tensor | np.ndarray) -> torch.Tensor:
        s = self.settings
        x = torch.as_tensor(rgb, dtype=torch.float32).clamp(0, 1)
        H, W = x.shape[0] // s.stride, x.shape[1] // s.stride
        total = x.sum(-1, keepdim=True)
        chroma = x / (total + 0.03)
        log_i = torch.log(total / 3.0 + 0.02)
        base = torch.cat([chroma, 0.25 * log_i + 1.0, log_i], -1).permute(2, 0, 1)[None]
        weights = torch.tensor([s.chroma_weight] * 3 + [s.lightness_weight]).to(x).view(1, 4, 1, 1)
        channels = []
        for sigma_px in s.sigmas:
            f = max(1, round(sigma_px))
            h0, w0 = base.shape[-2:]
            level = base if f == 1 else _area(base, (h0 // f, w0 // f))
            sigma = sigma_px / f
            k = int(2 * round(3 * sigma) + 1)
            blurred = _gaussian(level, k, sigma)
            g = blurred[:, 4:5]
            gx = _filter3(g, _SOBEL_X) * sigma
            gy = _filter3(g, _SOBEL_X.T) * sigma
            lap = _filter3(g, _LAPLACIAN) * sigma * sigma
            mag = torch.sqrt(gx * gx + gy * gy)
            tensor = torch.cat([mag, gx * gx - gy * gy, 2 * gx * gy, mag * mag, lap.abs()], 1)
            pooled = _gaussian(tensor, k, sigma)
            coherence = torch.hypot(pooled[:, 1], pooled[:, 2]) / (pooled[:, 3] + 1e-6)
            energy = torch.stack([pooled[:, 0], coherence * pooled[:, 0], pooled[:, 4]], 1)
            both = torch.cat([blurred[:, :4] * weights, 0.5 * energy], 1)
            channels.append(_area(both, (H, W)))
        return torch.cat(channels, 1)[0].permute(1, 2, 0).contiguous()
