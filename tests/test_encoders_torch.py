"""The torch colour_texture encoder (for a GPU frame pipeline) gives the numpy encoder's
features to float32 rounding, on frames of the sizes cameras give."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from pogs_bt.perception.encoders import ColourTextureEncoder
from pogs_bt.perception.encoders_torch import ColourTextureTorch


def _scene_like(h: int, w: int, seed: int = 0) -> np.ndarray:
    """Shaded patches, stripes and speckle: colour, lightness and every texture term."""
    rng = np.random.default_rng(seed)
    img = np.zeros((h, w, 3), np.float32)
    for _ in range(12):
        y, x = rng.integers(0, h - 20), rng.integers(0, w - 20)
        img[y : y + rng.integers(10, h // 2), x : x + rng.integers(10, w // 2)] = rng.random(3)
    yy, xx = np.mgrid[0:h, 0:w]
    img *= (0.5 + 0.5 * np.sin(xx / 7.0 + yy / 11.0))[..., None]  # stripes, shading
    img += cv2.GaussianBlur(rng.random((h, w, 3)).astype(np.float32), (5, 5), 1.0) * 0.2
    return np.clip(img, 0, 1)


@pytest.mark.parametrize("size", [(360, 640), (480, 640), (376, 672)])
def test_the_torch_encoder_matches_the_numpy_one(size):
    rgb = _scene_like(*size)
    want = ColourTextureEncoder().encode(rgb)
    got = ColourTextureTorch().encode(torch.from_numpy(rgb))
    assert got.dtype == torch.float32 and tuple(got.shape) == want.shape
    assert np.abs(got.numpy() - want).max() < 1e-4 * max(1.0, np.abs(want).max())


def test_it_follows_the_encoders_settings_and_takes_arrays():
    settings = ColourTextureEncoder(sigmas=(1.0, 2.0), lightness_weight=0.5)
    rgb = _scene_like(240, 320, seed=1)
    want = settings.encode(rgb)
    got = ColourTextureTorch(settings).encode(rgb)  # a numpy array in, a tensor out
    assert tuple(got.shape) == (60, 80, 14) == want.shape
    assert np.abs(got.numpy() - want).max() < 1e-4 * np.abs(want).max()
