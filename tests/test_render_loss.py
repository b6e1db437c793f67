"""The tracking loss with its gradient written out agrees with autograd's."""

from __future__ import annotations

import os

import pytest
import torch

from pogs_bt.perception.tracking.render_loss import (
    LossWeights,
    composite_loss,
    composite_loss_autograd,
)

WEIGHTS = LossWeights(feature=1.0, depth=0.3, depth_scale=0.01)


def _inputs(
    features: bool,
    background_features: bool,
    valid: bool,
    seed: int = 0,
    size: tuple[int, int] = (6, 7),
):
    """A small render and frame in float64, with every case the loss branches on: pixels
    the render leaves empty (alpha_all under 0.5), no stereo depth, invalid pixels, and
    depth residuals both inside and far past the robust scale."""
    g = torch.Generator().manual_seed(seed)
    (H, W), F_, G = size, 4, 3
    r = lambda *s: torch.rand(*s, generator=g, dtype=torch.float64)  # noqa: E731
    alpha = r(H, W)
    alpha[0] = 0.0  # nothing of the objects here
    depth_acc = alpha * (0.8 + 0.1 * r(H, W))
    acc = r(H, W, (F_ if features else 0) + G)
    bg_a = r(H, W)
    bg_a[0, :3] = 0.0  # ... nor of the background: unknown
    bg_dacc = bg_a * (0.9 + 0.05 * r(H, W))
    bg_f = r(H, W, F_) if features and background_features else None
    obs_f = r(H, W, F_) if features else None
    obs_depth = 0.85 + 0.03 * (r(H, W) - 0.5)
    obs_depth[2, :2] = 0.0  # no stereo depth
    obs_depth[3, 4] = 2.0  # an occluder's depth, far past the scale
    obs_valid = (r(H, W) > 0.2) if valid else None
    return (acc, alpha, depth_acc), (bg_f, bg_dacc, bg_a), obs_f, obs_depth, obs_valid, F_


@pytest.mark.parametrize(
    "features, background_features, valid",
    [(True, True, True), (True, False, False), (False, False, True), (True, True, False)],
)
def test_written_out_gradient_matches_autograd(features, background_features, valid):
    (acc, alpha, depth_acc), bg, obs_f, obs_depth, obs_valid, F_ = _inputs(
        features, background_features, valid
    )
    n_features = F_ if features else 0
    leaves = [t.clone().requires_grad_() for t in (acc, alpha, depth_acc)]
    ours = composite_loss(*leaves, bg, obs_f, obs_depth, obs_valid, n_features, WEIGHTS)
    ours.backward()
    ref_leaves = [t.clone().requires_grad_() for t in (acc, alpha, depth_acc)]
    ref = composite_loss_autograd(*ref_leaves, bg, obs_f, obs_depth, obs_valid, n_features, WEIGHTS)
    ref.backward()
    assert ref.item() > 0
    assert ours.item() == pytest.approx(ref.item(), rel=1e-12)
    for k, (mine, theirs) in enumerate(zip(leaves, ref_leaves, strict=True)):
        if theirs.grad is None:  # the blended values without features: not in the loss
            assert k == 0 and not features and (mine.grad is None or not mine.grad.any())
            continue
        assert theirs.grad.abs().max() > 0
        torch.testing.assert_close(mine.grad, theirs.grad, rtol=1e-9, atol=1e-12)


def test_gradient_matches_finite_differences():
    """Against numbers, not only against autograd: a central difference on every input."""
    (acc, alpha, depth_acc), bg, obs_f, obs_depth, obs_valid, F_ = _inputs(True, True, True, 1)
    # keep the masks (alpha_all > 0.5, the clamp) away from their edges under the step
    inputs = (acc, alpha.clamp(0.05, 0.95), depth_acc)

    def f(a, al, d):
        return composite_loss(a, al, d, bg, obs_f, obs_depth, obs_valid, F_, WEIGHTS)

    torch.autograd.gradcheck(
        f, tuple(t.clone().requires_grad_() for t in inputs), eps=1e-7, atol=1e-6
    )


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_written_out_gradient_matches_autograd_on_the_gpu():
    """The same in float32 on a GPU."""
    (acc, alpha, depth_acc), bg, obs_f, obs_depth, obs_valid, F_ = _inputs(True, True, True, 2)
    up = lambda t: None if t is None else t.float().cuda()  # noqa: E731
    bg = tuple(up(t) for t in bg)
    leaves = [up(t).requires_grad_() for t in (acc, alpha, depth_acc)]
    ref_leaves = [up(t).requires_grad_() for t in (acc, alpha, depth_acc)]
    args = (bg, up(obs_f), up(obs_depth), up(obs_valid), F_, WEIGHTS)
    composite_loss(*leaves, *args).backward()
    composite_loss_autograd(*ref_leaves, *args).backward()
    for mine, theirs in zip(leaves, ref_leaves, strict=True):
        torch.testing.assert_close(mine.grad, theirs.grad, rtol=1e-4, atol=1e-6)


def _fused_device() -> str | None:
    """Where the Triton kernels can run: CUDA, or the CPU under Triton's interpreter
    (``TRITON_INTERPRET=1``, set before the kernels are first built)."""
    try:
        import pogs_bt.perception.tracking.render_loss_fused  # noqa: F401
    except ImportError:
        return None
    if torch.cuda.is_available():
        return "cuda"
    return "cpu" if os.environ.get("TRITON_INTERPRET") == "1" else None


@pytest.mark.gpu
@pytest.mark.parametrize(
    "features, background_features, valid, size",
    [
        (True, True, True, (6, 7)),
        (True, False, False, (6, 7)),
        (False, False, True, (6, 7)),
        (True, True, False, (37, 29)),  # several pixel blocks, the last one partial
    ],
)
def test_fused_kernels_match_autograd(features, background_features, valid, size):
    """The two Triton kernels give autograd's value and gradients, also on inputs laid
    out as a render gives them (the depth sum a channel slice of the image)."""
    from pogs_bt.perception.tracking.render_loss_fused import fused_composite_loss

    device = _fused_device()
    if device is None:
        pytest.skip("needs CUDA, or TRITON_INTERPRET=1 with triton installed")
    (acc, alpha, depth_acc), bg, obs_f, obs_depth, obs_valid, F_ = _inputs(
        features, background_features, valid, 3, size
    )
    n_features = F_ if features else 0
    on = lambda t: None if t is None else t.to(device)  # noqa: E731
    # as gsplat's output: features and depth sum are channel slices of one image
    image = torch.cat([acc, depth_acc[..., None]], -1).to(device)
    bg = tuple(on(t) for t in bg)
    args = (bg, on(obs_f), on(obs_depth), on(obs_valid), n_features, WEIGHTS)
    leaf_img, leaf_alpha = image.clone().requires_grad_(), on(alpha).requires_grad_()
    ours = fused_composite_loss(leaf_img[..., :-1], leaf_alpha, leaf_img[..., -1], *args)
    ours.backward()
    ref_img, ref_alpha = image.clone().requires_grad_(), on(alpha).requires_grad_()
    ref = composite_loss_autograd(ref_img[..., :-1], ref_alpha, ref_img[..., -1], *args)
    ref.backward()
    assert ref.item() > 0
    assert ours.item() == pytest.approx(ref.item(), rel=1e-10)
    assert ref_alpha.grad.abs().max() > 0
    torch.testing.assert_close(leaf_alpha.grad, ref_alpha.grad, rtol=1e-9, atol=1e-12)
    torch.testing.assert_close(leaf_img.grad, ref_img.grad, rtol=1e-9, atol=1e-12)
