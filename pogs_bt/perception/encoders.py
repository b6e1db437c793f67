"""Visual feature encoders for tracking, and the PCA that reduces them to the stored size.

Every encoder maps an RGB image (H, W, 3, float in [0, 1]) to a feature map at its own
stride, (H / stride, W / stride, C). The splat distils these maps; live frames are
encoded the same way and projected with the same saved PCA basis.

* ``rgb``: colour only (CIE Lab), the paper's "No DINO" ablation.
* ``colour_gradient``: the offline default: colour and oriented gradient energy at three
  scales (Gaussian derivative filters, orientation as doubled-angle cos/sin weighted by
  magnitude), so two surfaces of the same colour but different texture differ, which
  colour alone cannot tell apart. Needs no weights.

DINOv2 (which needs downloaded weights) is a later addition behind the same interface.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np


class Encoder(ABC):
    name: str
    stride: int

    @abstractmethod
    def encode(self, rgb: np.ndarray) -> np.ndarray:
        """(H, W, 3) float [0, 1] -> (H // stride, W // stride, C) float32."""


def _lab(rgb: np.ndarray) -> np.ndarray:
    lab = cv2.cvtColor(np.clip(rgb, 0, 1).astype(np.float32), cv2.COLOR_RGB2Lab)
    return lab / np.array([100.0, 128.0, 128.0], np.float32)


def _pool(img: np.ndarray, stride: int) -> np.ndarray:
    h, w = img.shape[0] // stride, img.shape[1] // stride
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA).reshape(h, w, -1)


@dataclass
class RGBEncoder(Encoder):
    stride: int = 4
    name: str = "rgb"

    def encode(self, rgb: np.ndarray) -> np.ndarray:
        return _pool(_lab(rgb), self.stride).astype(np.float32)


@dataclass
class ColourGradientEncoder(Encoder):
    stride: int = 4
    sigmas: tuple[float, ...] = (1.0, 2.0, 4.0)
    name: str = "colour_gradient"

    def encode(self, rgb: np.ndarray) -> np.ndarray:
        lab = _lab(rgb)
        grey = lab[..., 0]
        channels = []
        for s in self.sigmas:
            k = int(2 * round(3 * s) + 1)
            blurred = cv2.GaussianBlur(lab, (k, k), s)
            g = cv2.GaussianBlur(grey, (k, k), s)
            gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3) * s
            gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3) * s
            mag = np.sqrt(gx * gx + gy * gy) + 1e-6
            # doubled angle: a stripe and its reverse give the same orientation
            cos2 = (gx * gx - gy * gy) / mag
            sin2 = 2 * gx * gy / mag
            energy = cv2.GaussianBlur(np.stack([mag, cos2, sin2], -1), (k, k), s)
            channels += [blurred, 4.0 * energy]
        return _pool(np.concatenate(channels, axis=-1), self.stride).astype(np.float32)


def make_encoder(name: str, **kwargs: object) -> Encoder:
    encoders = {"rgb": RGBEncoder, "colour_gradient": ColourGradientEncoder}
    if name not in encoders:
        raise KeyError(
            f"unknown encoder '{name}'; available: {sorted(encoders)} "
            "(dinov2 needs local weights and is not built in yet)"
        )
    return encoders[name](**kwargs)  # type: ignore[arg-type]


@dataclass
class FeaturePCA:
    """A PCA basis fitted on the scan's features, saved with the model."""

    mean: np.ndarray  # (C_in,)
    components: np.ndarray  # (C_out, C_in)
    explained: np.ndarray  # (C_out,) fraction of variance per component

    @classmethod
    def fit(
        cls, maps: list[np.ndarray], dim: int, max_samples: int = 200_000, seed: int = 0
    ) -> FeaturePCA:
        x = np.concatenate([m.reshape(-1, m.shape[-1]) for m in maps]).astype(np.float64)
        if len(x) > max_samples:
            x = x[np.random.default_rng(seed).choice(len(x), max_samples, replace=False)]
        mean = x.mean(axis=0)
        _, s, vt = np.linalg.svd(x - mean, full_matrices=False)
        var = s**2
        dim = min(dim, vt.shape[0])
        return cls(
            mean.astype(np.float32),
            vt[:dim].astype(np.float32),
            (var[:dim] / var.sum()).astype(np.float32),
        )

    def transform(self, fmap: np.ndarray) -> np.ndarray:
        flat = fmap.reshape(-1, fmap.shape[-1]) - self.mean
        return (flat @ self.components.T).reshape(*fmap.shape[:-1], -1).astype(np.float32)

    def save(self, path: str | Path) -> None:
        np.savez(path, mean=self.mean, components=self.components, explained=self.explained)

    @classmethod
    def load(cls, path: str | Path) -> FeaturePCA:
        d = np.load(path)
        return cls(d["mean"], d["components"], d["explained"])
