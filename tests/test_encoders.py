"""Offline visual encoders and the PCA basis that is saved with the model."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pogs_bt.perception.encoders import (
    ColourGradientEncoder,
    ColourTextureEncoder,
    FeaturePCA,
    RGBEncoder,
    make_encoder,
)


def _texture(seed: int, size: int = 64, stripes: bool = True) -> np.ndarray:
    """A patch of mean colour (0.5, 0.4, 0.3): striped, or flat."""
    base = np.array([0.5, 0.4, 0.3], np.float32)
    img = np.tile(base, (size, size, 1))
    if stripes:
        x = np.arange(size)[None, :, None]
        img = img + 0.25 * np.sign(np.sin(2 * np.pi * x / 8.0)).astype(np.float32)
    return np.clip(img, 0, 1)


@pytest.mark.parametrize(
    "encoder",
    [RGBEncoder(), ColourTextureEncoder(), ColourGradientEncoder()],
    ids=["rgb", "ct", "cg"],
)
def test_encoders_give_a_map_at_their_stride(encoder):
    out = encoder.encode(np.random.default_rng(0).random((72, 128, 3)).astype(np.float32))
    assert out.shape[:2] == (72 // encoder.stride, 128 // encoder.stride)
    assert out.dtype == np.float32 and np.isfinite(out).all()


def test_colour_gradient_tells_texture_apart_where_colour_cannot():
    striped, flat = _texture(0, stripes=True), _texture(0, stripes=False)
    cases = ((RGBEncoder(), False), (ColourTextureEncoder(), True), (ColourGradientEncoder(), True))
    for enc, should_differ in cases:
        a = enc.encode(striped)[4:-4, 4:-4].reshape(-1, enc.encode(striped).shape[-1]).mean(0)
        b = enc.encode(flat)[4:-4, 4:-4].reshape(-1, a.shape[0]).mean(0)
        gap = float(np.linalg.norm(a - b))
        assert (gap > 0.2) is should_differ, (enc.name, gap)


def test_stripe_orientation_is_encoded():
    vertical = _texture(0)
    horizontal = np.ascontiguousarray(np.transpose(vertical, (1, 0, 2)))
    enc = ColourGradientEncoder()
    a = enc.encode(vertical)[4:-4, 4:-4].mean((0, 1))
    b = enc.encode(horizontal)[4:-4, 4:-4].mean((0, 1))
    assert np.linalg.norm(a - b) > 0.2


def _blotches(seed: int = 0, size: int = 128) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.random((size, size, 3)).astype(np.float32), (0, 0), 2)
    return np.clip((img - 0.5) * 4 + 0.5, 0, 1)


def test_colour_texture_features_turn_with_the_surface():
    """A Gaussian keeps the feature it was trained with while its object turns on the
    table: the feature of a surface point does not depend on which way the image of it
    is turned. colour_gradient's does (its orientation channels), which is why it stopped
    being the default (the tracked objects fitted best half turned round)."""
    img = _blotches()
    turned = np.ascontiguousarray(np.rot90(img))
    inner = (slice(4, -4), slice(4, -4))
    for enc, invariant in ((ColourTextureEncoder(), True), (ColourGradientEncoder(), False)):
        a, b = np.rot90(enc.encode(img))[inner], enc.encode(turned)[inner]
        rel = float(np.abs(a - b).mean() / np.abs(b).mean())
        assert (rel < 1e-4) is invariant, (enc.name, rel)
    # a turn by 30 degrees (resampled, so only nearly the same)
    enc = ColourTextureEncoder()
    M = cv2.getRotationMatrix2D((64, 64), 30, 1)
    fa, fb = enc.encode(img), enc.encode(cv2.warpAffine(img, M, (128, 128)))
    fa_turned = cv2.warpAffine(fa, cv2.getRotationMatrix2D((16, 16), 30, 1), (32, 32))
    c = slice(10, 22)
    assert np.abs(fa_turned - fb)[c, c].mean() < 0.15 * np.abs(fb[c, c]).mean()


def test_the_offline_default_is_colour_texture():
    from pogs_bt.perception.scene_model import SceneModelConfig

    assert SceneModelConfig().encoder == "colour_texture"
    assert make_encoder("colour_texture").name == "colour_texture"


def test_pca_reduces_saves_and_loads(tmp_path):
    rng = np.random.default_rng(1)
    latent = rng.normal(size=(4000, 3))
    mixing = rng.normal(size=(3, 18))
    maps = [(latent @ mixing + 0.01 * rng.normal(size=(4000, 18))).reshape(40, 100, 18)]
    pca = FeaturePCA.fit(maps, 8)
    assert pca.components.shape == (8, 18)
    assert pca.explained[:3].sum() > 0.99  # three true dimensions
    out = pca.transform(maps[0])
    assert out.shape == (40, 100, 8)
    pca.save(tmp_path / "pca.npz")
    again = FeaturePCA.load(tmp_path / "pca.npz")
    assert np.allclose(again.transform(maps[0]), out)


def test_unknown_encoder_names_the_available_ones():
    with pytest.raises(KeyError, match="colour_gradient"):
        make_encoder("dino")


def test_dinov2_encoder_loads_local_weights_of_the_vit_s14_architecture(tmp_path):
    """Real loading code, randomly initialised weights (none can be downloaded here)."""
    import transformers  # a dev dependency: the real library, random-init weights

    config = transformers.Dinov2Config(
        patch_size=14,
        hidden_size=384,
        num_hidden_layers=12,
        num_attention_heads=6,
        intermediate_size=1536,
        image_size=518,
    )
    transformers.Dinov2Model(config).save_pretrained(tmp_path / "dinov2")
    enc = make_encoder("dinov2", weights=str(tmp_path / "dinov2"), max_size=112)
    rgb = np.random.default_rng(0).random((60, 112, 3)).astype(np.float32)
    out = enc.encode(rgb)
    assert out.shape == (4, 8, 384) and np.isfinite(out).all()
    pca = FeaturePCA.fit([out], 16)
    assert pca.transform(out).shape == (4, 8, 16)


def test_dinov2_without_weights_says_how_to_get_them(tmp_path):
    import transformers  # noqa: F401  the real loader is what says so

    with pytest.raises(FileNotFoundError, match="nothing is downloaded"):
        make_encoder("dinov2", weights=str(tmp_path / "absent"))
