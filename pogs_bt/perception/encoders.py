"""Visual feature encoders for tracking, and the PCA that reduces them to the stored size.

Every encoder maps an RGB image (H, W, 3, float in [0, 1]) to a feature map at its own
stride, (H / stride, W / stride, C). The splat distils these maps; live frames are
encoded the same way and projected with the same saved PCA basis.

* ``rgb``: colour only (CIE Lab), the paper's "No DINO" ablation.
* ``colour_texture``: the offline default: chromaticity, damped lightness and texture
  energy of log intensity at three scales, none of which changes when the surface
  turns in the image or a side turns into the light (see the class), so two surfaces
  of the same colour but different texture differ, which colour alone cannot tell
  apart. Needs no weights.
* ``colour_gradient``: the earlier default, kept for models trained with it: the same
  but with the dominant orientation itself (doubled-angle cos/sin). Measured against
  tracking (2026-12-18): a feature fixed in image orientation no longer matches a
  Gaussian's stored one once the object turns on the table (the jigsaw turned 60-100
  degrees: feature gain 0.00-0.02 at its true pose), and the doubled angle is exactly
  the same for a half turn, so the object turned half round fitted as well or better
  (0.19-0.21). Both objects of iron_shelf were tracked half turned for minutes.

* ``dinov2``: DINOv2 patch features from local weights (:class:`DinoV2Encoder`).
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


@dataclass
class ColourTextureEncoder(Encoder):
    """Colour and texture of the surface itself, at ``sigmas`` (px).

    A Gaussian keeps the feature it was trained with wherever its object goes, so the
    feature must not change when the object turns on the table: neither with the way
    its image is turned nor with the light on it (a side turned towards the light is
    brighter; Lambertian shading multiplies the albedo). Per scale:

    * chromaticity (rgb / (r + g + b)): unchanged by a multiplicative shade;
    * lightness (log intensity, scaled to about [0, 1]), damped by
      ``lightness_weight``: it tells a white object from a grey one, but a side's shade
      changes the intensity by up to 2.5x;
    * texture of log intensity (a shade is an offset there): gradient energy (mean
      magnitude), how much of it has one orientation (the structure tensor's coherence:
      1 for stripes whichever way they run, 0 for isotropic noise) times that energy,
      and blob energy (mean magnitude of the scale-normalised Laplacian).

    Each is unchanged by a turn of the image; a half turn is then told by *where* the
    colour and texture lie, not by their direction or brightness."""

    stride: int = 4
    sigmas: tuple[float, ...] = (1.0, 2.0, 4.0)
    lightness_weight: float = 0.3
    chroma_weight: float = 3.0
    name: str = "colour_texture"

    def encode(self, rgb: np.ndarray) -> np.ndarray:
        rgb = np.clip(rgb, 0, 1).astype(np.float32)
        H, W = rgb.shape[0] // self.stride, rgb.shape[1] // self.stride
        total = rgb.sum(-1, keepdims=True)
        chroma = rgb / (total + 0.03)  # the floor: black is noise, not a colour
        log_i = np.log(total / 3.0 + 0.02)  # -3.9 (black) to 0 (white)
        base = np.concatenate([chroma, 0.25 * log_i + 1.0, log_i], -1)
        weights = np.array([self.chroma_weight] * 3 + [self.lightness_weight], np.float32)
        channels = []
        for s in self.sigmas:
            # scale s on a pyramid level s times smaller at sigma 1 (scale-normalised
            # derivatives are the level's own): a third of the full-size filtering cost
            f = max(1, round(s))
            level = base if f == 1 else _pool(base, f)
            sigma = s / f
            k = int(2 * round(3 * sigma) + 1)
            blurred = cv2.GaussianBlur(level, (k, k), sigma)
            g = blurred[..., 4]
            gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3) * sigma
            gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3) * sigma
            lap = cv2.Laplacian(g, cv2.CV_32F, ksize=3) * sigma * sigma
            mag = np.sqrt(gx * gx + gy * gy)
            tensor = np.stack([mag, gx * gx - gy * gy, 2 * gx * gy, mag * mag, np.abs(lap)], -1)
            pooled = cv2.GaussianBlur(tensor, (k, k), sigma)
            coherence = np.hypot(pooled[..., 1], pooled[..., 2]) / (pooled[..., 3] + 1e-6)
            energy = np.stack([pooled[..., 0], coherence * pooled[..., 0], pooled[..., 4]], -1)
            both = np.concatenate([blurred[..., :4] * weights, 0.5 * energy], -1)
            channels.append(cv2.resize(both, (W, H), interpolation=cv2.INTER_AREA))
        return np.concatenate(channels, axis=-1).astype(np.float32)


def make_encoder(name: str, **kwargs: object) -> Encoder:
    if name == "dinov2":
        return DinoV2Encoder(**kwargs)  # type: ignore[arg-type]
    encoders = {
        "rgb": RGBEncoder,
        "colour_texture": ColourTextureEncoder,
        "colour_gradient": ColourGradientEncoder,
    }
    if name not in encoders:
        raise KeyError(
            f"unknown encoder '{name}'; available: {sorted([*encoders, 'dinov2'])} "
            "(dinov2 needs local weights)"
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


class DinoV2Encoder(Encoder):
    """DINOv2 patch features (ViT-S/14 by default), from local weights only.

    ``weights``: a folder in Hugging Face format (``config.json`` +
    ``model.safetensors``, e.g. ``facebook/dinov2-small`` saved with
    ``save_pretrained``), or a model id already in the local Hugging Face cache. Nothing
    is downloaded. Images are resized so the long side is ``max_size`` (a multiple of the
    14 px patch), normalised as in ImageNet; the output is the last layer's patch
    tokens, divided by 10 as in POGS/DiG (the PCA then reduces them).
    """

    name = "dinov2"
    stride = 14

    def __init__(
        self, weights: str = "facebook/dinov2-small", max_size: int = 448, device: str = "cpu"
    ) -> None:
        try:
            import torch
            from transformers import Dinov2Model
        except ImportError as exc:
            raise ImportError(
                "the dinov2 encoder needs transformers: pip install -e '.[models]'"
            ) from exc
        try:
            self.model = Dinov2Model.from_pretrained(weights, local_files_only=True)
        except OSError as exc:
            raise FileNotFoundError(
                f"DINOv2 weights not found at '{weights}' (nothing is downloaded): save them "
                "once with Dinov2Model.from_pretrained('facebook/dinov2-small')"
                ".save_pretrained(DIR) on a machine with internet, then set "
                "encoder_options: {weights: DIR}"
            ) from exc
        self.model.eval().to(device)
        self.torch, self.device, self.max_size = torch, device, max_size

    def encode(self, rgb: np.ndarray) -> np.ndarray:
        torch = self.torch
        h, w = rgb.shape[:2]
        s = self.max_size / max(h, w)
        hh = max(self.stride, round(h * s / self.stride) * self.stride)
        ww = max(self.stride, round(w * s / self.stride) * self.stride)
        img = cv2.resize(
            np.clip(rgb, 0, 1).astype(np.float32), (ww, hh), interpolation=cv2.INTER_AREA
        )
        mean = np.array([0.485, 0.456, 0.406], np.float32)
        std = np.array([0.229, 0.224, 0.225], np.float32)
        x = torch.tensor(((img - mean) / std).transpose(2, 0, 1)[None], device=self.device)
        with torch.no_grad():
            tokens = self.model(pixel_values=x).last_hidden_state[0]
        n_patches = (hh // self.stride) * (ww // self.stride)
        patches = tokens[-n_patches:]  # after the CLS (and any register) tokens
        return (patches.reshape(hh // self.stride, ww // self.stride, -1) / 10.0).cpu().numpy()
