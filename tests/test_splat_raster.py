"""The PyTorch rasteriser against analytic cases and finite differences; the gsplat
backend against it on a GPU (marked ``gpu``)."""

from __future__ import annotations

import math

import pytest
import torch

from pogs_bt.perception.splat.model import Camera, GaussianModel
from pogs_bt.perception.splat.rasterize import gsplat_available, rasterize, rasterize_placements

W, H = 48, 32


def cam(dtype=torch.float64):
    K = torch.tensor([[[40.0, 0, 23.5], [0, 40.0, 15.5], [0, 0, 1]]], dtype=dtype)
    return torch.eye(4, dtype=dtype)[None], K


def one_gaussian(z=2.0, s=0.05, o=0.8, colour=(0.2, 0.6, 0.9), dtype=torch.float64):
    means = torch.tensor([[0.0, 0.0, z]], dtype=dtype)
    quats = torch.tensor([[1.0, 0, 0, 0]], dtype=dtype)
    scales = torch.tensor([[s, s, s]], dtype=dtype)
    op = torch.tensor([o], dtype=dtype)
    feats = torch.tensor([colour], dtype=dtype)
    return means, quats, scales, op, feats


def test_one_gaussian_matches_the_analytic_footprint_opacity_and_depth():
    V, K = cam()
    means, quats, scales, op, feats = one_gaussian()
    r = rasterize(means, quats, scales, op, V, K, W, H, features=feats)
    fx, z, s, o = 40.0, 2.0, 0.05, 0.8
    var = (fx * s / z) ** 2 + 0.3  # projected variance plus the 0.3 px^2 low-pass
    cx, cy = 23.5, 15.5
    for px, py in [(23, 15), (26, 15), (23, 18), (21, 13), (20, 12)]:
        d2 = (px + 0.5 - cx) ** 2 + (py + 0.5 - cy) ** 2
        alpha = o * math.exp(-0.5 * d2 / var)
        if alpha < 1 / 255:  # contributions under 1/255 are dropped, as in 3DGS/gsplat
            assert r.alpha[0, py, px, 0].item() == 0.0
            continue
        assert r.alpha[0, py, px, 0].item() == pytest.approx(alpha, rel=1e-6)
        assert r.features[0, py, px, 1].item() == pytest.approx(0.6 * alpha, rel=1e-6)
        assert r.depth[0, py, px, 0].item() == pytest.approx(z, rel=1e-9)
    assert r.alpha[0, 0, 0, 0].item() == 0.0  # beyond 3 sigma: nothing


def test_front_gaussian_occludes_the_back_one_by_its_opacity():
    V, K = cam()
    means = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 3.0]], dtype=torch.float64)
    quats = torch.tensor([[1.0, 0, 0, 0]] * 2, dtype=torch.float64)
    scales = torch.tensor([[0.2] * 3, [0.6] * 3], dtype=torch.float64)
    op = torch.tensor([0.6, 0.9], dtype=torch.float64)
    feats = torch.tensor([[1.0, 0.0], [0.0, 1.0]], dtype=torch.float64)
    r = rasterize(means, quats, scales, op, V, K, W, H, features=feats)
    # at the centre both are ~fully strong: front gets 0.6, back gets 0.9 of what is left
    f = r.features[0, 15, 23]
    assert f[0].item() == pytest.approx(0.6, rel=1e-2)
    assert f[1].item() == pytest.approx(0.4 * 0.9, rel=1e-2)
    assert r.alpha[0, 15, 23, 0].item() == pytest.approx(0.6 + 0.4 * 0.9, rel=1e-2)
    expected = (0.6 * 1.0 + 0.36 * 3.0) / 0.96
    assert r.depth[0, 15, 23, 0].item() == pytest.approx(expected, rel=1e-2)


def _scene(seed=0, n=6):
    g = torch.Generator().manual_seed(seed)
    means = torch.randn(n, 3, generator=g, dtype=torch.float64) * 0.15 + torch.tensor([0, 0, 1.5])
    quats = torch.randn(n, 4, generator=g, dtype=torch.float64)
    log_scales = torch.log(torch.rand(n, 3, generator=g, dtype=torch.float64) * 0.08 + 0.04)
    logit_op = torch.randn(n, generator=g, dtype=torch.float64) * 0.5
    sh0 = torch.randn(n, 1, 3, generator=g, dtype=torch.float64) * 0.5
    feats = torch.randn(n, 4, generator=g, dtype=torch.float64)
    return dict(
        means=means,
        quats=quats,
        scales=log_scales,
        opacities=logit_op,
        sh0=sh0,
        shN=torch.zeros(n, 0, 3, dtype=torch.float64),
        features=feats,
    )


def _loss(params, weights, group_q=None, group_t=None):
    model = GaussianModel({k: v for k, v in params.items()}, sh_degree=0)
    n = len(params["means"])
    model.group_ids = torch.tensor([0, 0, 1, 1, -1, 0] * (n // 6) + [0] * (n % 6))
    V, K = cam()
    c = Camera(V[0], K[0], W, H)
    r = model.render([c], with_features=True, group_quats=group_q, group_trans=group_t)
    out = torch.cat([r.rgb, r.features, r.depth, r.alpha], dim=-1)
    _loss.model = model  # the model's Parameters hold the gradients
    return (out * weights).sum()


@pytest.mark.parametrize("n", [6, 90])  # 90: several 32-Gaussian layers per tile
@pytest.mark.parametrize("name", ["means", "scales", "opacities", "sh0", "features", "quats"])
def test_gradients_match_finite_differences(name, n):
    params = _scene(n=n)
    weights = torch.rand(
        1, H, W, 3 + 4 + 1 + 1, generator=torch.Generator().manual_seed(1), dtype=torch.float64
    )
    _loss({k: v.clone() for k, v in params.items()}, weights).backward()
    analytic = _loss.model.params[name].grad.flatten()
    eps = 1e-6
    base = params[name].flatten()
    idx = torch.randperm(len(base), generator=torch.Generator().manual_seed(2))[:12]
    for i in idx:
        plus = {k: v.clone() for k, v in params.items()}
        minus = {k: v.clone() for k, v in params.items()}
        plus[name].view(-1)[i] += eps
        minus[name].view(-1)[i] -= eps
        numeric = (_loss(plus, weights) - _loss(minus, weights)) / (2 * eps)
        assert analytic[i].item() == pytest.approx(numeric.item(), rel=1e-4, abs=1e-6), (
            name,
            int(i),
        )


def test_gradients_of_group_poses_match_finite_differences():
    params = _scene()
    weights = torch.rand(
        1, H, W, 9, generator=torch.Generator().manual_seed(3), dtype=torch.float64
    )
    q = torch.tensor([[0.99, 0.05, -0.03, 0.08], [1.0, 0.0, 0.02, -0.04]], dtype=torch.float64)
    t = torch.tensor([[0.01, -0.02, 0.03], [-0.02, 0.01, 0.0]], dtype=torch.float64)
    qv, tv = q.clone().requires_grad_(True), t.clone().requires_grad_(True)
    _loss(params, weights, qv, tv).backward()
    eps = 1e-6
    for tensor, grad, which in ((q, qv.grad, "q"), (t, tv.grad, "t")):
        for i in range(tensor.numel()):
            plus, minus = tensor.clone(), tensor.clone()
            plus.view(-1)[i] += eps
            minus.view(-1)[i] -= eps
            args_p = (plus, t) if which == "q" else (q, plus)
            args_m = (minus, t) if which == "q" else (q, minus)
            numeric = (_loss(params, weights, *args_p) - _loss(params, weights, *args_m)) / (
                2 * eps
            )
            assert grad.view(-1)[i].item() == pytest.approx(numeric.item(), rel=1e-4, abs=1e-6)


def test_group_transform_moves_only_its_group():
    params = _scene()
    model = GaussianModel(params, sh_degree=0)
    model.group_ids = torch.tensor([0, 0, 1, 1, -1, 0])
    q = torch.tensor([[1.0, 0, 0, 0], [math.cos(0.5), 0, 0, math.sin(0.5)]], dtype=torch.float64)
    t = torch.tensor([[0.1, 0, 0], [0, 0, 0]], dtype=torch.float64)
    means, _ = model.transformed(q, t)
    m0 = params["means"]
    assert torch.allclose(
        means[[0, 1, 5]], m0[[0, 1, 5]] + torch.tensor([0.1, 0, 0], dtype=torch.float64)
    )
    assert torch.allclose(means[4], m0[4])
    rot = means[2]
    c, s = math.cos(1.0), math.sin(1.0)
    assert torch.allclose(
        rot,
        torch.tensor(
            [c * m0[2, 0] - s * m0[2, 1], s * m0[2, 0] + c * m0[2, 1], m0[2, 2]],
            dtype=torch.float64,
        ),
    )


def test_info_carries_what_densification_needs():
    params = {k: v.float() for k, v in _scene().items()}
    model = GaussianModel(params, sh_degree=0)
    V, K = cam(torch.float32)
    r = model.render([Camera(V[0], K[0], W, H)])
    info = r.info
    assert info["means2d"].shape == (1, 6, 2) and info["radii"].shape == (1, 6, 2)
    info["means2d"].retain_grad()
    r.rgb.sum().backward()
    assert info["means2d"].grad is not None and info["means2d"].grad.abs().sum() > 0
    assert {"width", "height", "n_cameras", "gaussian_ids"} <= set(info)


@pytest.mark.gpu
@pytest.mark.skipif(not gsplat_available(), reason="needs a CUDA GPU with gsplat")
def test_gsplat_and_torch_backends_agree_on_images_and_gradients():
    torch.manual_seed(0)
    n = 2000
    dev = "cuda"
    means = torch.randn(n, 3, device=dev) * 0.3 + torch.tensor([0, 0, 2.0], device=dev)
    quats = torch.randn(n, 4, device=dev)
    scales = torch.rand(n, 3, device=dev) * 0.03 + 0.01
    op = torch.rand(n, device=dev) * 0.8 + 0.1
    feats = torch.rand(n, 8, device=dev)
    V = torch.eye(4, device=dev)[None]
    K = torch.tensor([[[200.0, 0, 159.5], [0, 200, 119.5], [0, 0, 1]]], device=dev)
    outs = {}
    for backend in ("torch", "gsplat"):
        m = means.clone().requires_grad_(True)
        f = feats.clone().requires_grad_(True)
        r = rasterize(m, quats, scales, op, V, K, 320, 240, features=f, backend=backend)
        (r.features.square().sum() + r.depth.sum()).backward()
        outs[backend] = (r.features.detach(), r.alpha.detach(), m.grad, f.grad)
        outs[backend + " depth"] = (r.depth.detach(), r.depth_acc.detach())
    ft, at, gmt, gft = outs["torch"]
    fg, ag, gmg, gfg = outs["gsplat"]
    # both backends' last channel is the accumulated depth (gsplat's RGB+D)
    (dt, dat), (dg, dag) = outs["torch depth"], outs["gsplat depth"]
    assert (dat - dag).abs().mean() < 1e-3 and (dt * at - dat).abs().max() < 1e-4
    assert (dt - dg)[ag[..., 0] > 0.5].abs().mean() < 1e-3
    # Stated tolerances. Images: the two differ only where transmittance is about to
    # fall under 1e-4 (gsplat stops before that Gaussian, we let it attenuate without
    # contributing) and in float32 summation order.
    assert (ft - fg).abs().max() < 1e-2 and (ft - fg).abs().mean() < 2e-4
    assert (at - ag).abs().max() < 1e-2 and (at - ag).abs().mean() < 2e-4
    cos = torch.nn.functional.cosine_similarity
    print(
        "max/mean |image diff|",
        (ft - fg).abs().max().item(),
        (ft - fg).abs().mean().item(),
        "grad cosine features",
        cos(gft.flatten(), gfg.flatten(), dim=0).item(),
        "means",
        cos(gmt.flatten(), gmg.flatten(), dim=0).item(),
    )
    assert cos(gft.flatten(), gfg.flatten(), dim=0) > 0.999
    assert cos(gmt.flatten(), gmg.flatten(), dim=0) > 0.99
    assert (gft - gfg).norm() / gfg.norm() < 2e-2  # relative L2 error of the feature gradients


def test_accumulated_depth_is_expected_depth_times_alpha_and_can_come_alone():
    torch.manual_seed(0)
    n = 300
    means = torch.randn(n, 3) * 0.2 + torch.tensor([0, 0, 2.0])
    quats, scales = torch.randn(n, 4), torch.rand(n, 3) * 0.03 + 0.01
    op = torch.rand(n) * 0.8 + 0.1
    V = torch.eye(4)[None]
    K = torch.tensor([[[100.0, 0, 31.5], [0, 100, 23.5], [0, 0, 1]]])
    full = rasterize(means, quats, scales, op, V, K, 64, 48)
    acc_only = rasterize(means, quats, scales, op, V, K, 64, 48, expected_depth=False)
    assert acc_only.depth is None
    assert torch.allclose(acc_only.depth_acc, full.depth_acc)
    assert torch.allclose(full.depth * full.alpha, full.depth_acc, atol=1e-5)
    assert full.depth_acc.max() > 1.0  # depth is ~2 m where a Gaussian covers a pixel


def test_mask_renders_only_the_chosen_gaussians():
    params = {k: v.float() for k, v in _scene().items()}
    model = GaussianModel(params, sh_degree=0)
    keep = torch.tensor([True, False, True, False, True, False])
    sub = GaussianModel({k: v[keep] for k, v in params.items()}, sh_degree=0)
    V, K = cam(torch.float32)
    c = Camera(V[0], K[0], W, H)
    with torch.no_grad():
        masked = model.render([c], with_features=True, mask=keep)
        alone = sub.render([c], with_features=True)
    assert torch.allclose(masked.rgb, alone.rgb) and torch.allclose(masked.features, alone.features)


def _placements_match_single_renders(backend: str, dev: str, dtype) -> None:
    """Two placements of the same Gaussians in one batched call render exactly as each
    on its own."""
    g = torch.Generator().manual_seed(3)
    n = 300
    base = (torch.randn(n, 3, generator=g, dtype=dtype) * 0.2 + torch.tensor([0, 0, 1.5])).to(dev)
    means = torch.stack([base, base + torch.tensor([0.05, -0.02, 0.1], dtype=dtype, device=dev)])
    quats = torch.randn(2, n, 4, generator=g, dtype=dtype).to(dev)
    scales = (torch.rand(n, 3, generator=g, dtype=dtype) * 0.03 + 0.01).to(dev)
    op = (torch.rand(n, generator=g, dtype=dtype) * 0.8 + 0.1).to(dev)
    feats = torch.rand(n, 5, generator=g, dtype=dtype).to(dev)
    V = torch.eye(4, dtype=dtype, device=dev)
    K = torch.tensor([[60.0, 0, 31.5], [0, 60, 23.5], [0, 0, 1]], dtype=dtype, device=dev)
    acc, alpha, dacc = rasterize_placements(
        means, quats, scales, op, V, K, 64, 48, feats, backend=backend
    )
    assert acc.shape == (2, 48, 64, 5) and alpha.shape == dacc.shape == (2, 48, 64)
    for b in range(2):
        r = rasterize(
            means[b], quats[b], scales, op, V[None], K[None], 64, 48, features=feats,
            backend=backend, expected_depth=False,
        )  # fmt: skip
        torch.testing.assert_close(acc[b], r.features[0], rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(alpha[b], r.alpha[0, ..., 0], rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(dacc[b], r.depth_acc[0, ..., 0], rtol=1e-5, atol=1e-6)
    assert alpha[0].sum() > 10 and (alpha[0] - alpha[1]).abs().max() > 0.1  # two images


def test_batched_placements_render_as_each_alone():
    _placements_match_single_renders("torch", "cpu", torch.float64)


@pytest.mark.gpu
@pytest.mark.skipif(not gsplat_available(), reason="needs a CUDA GPU with gsplat")
def test_batched_placements_render_as_each_alone_with_gsplat():
    _placements_match_single_renders("gsplat", "cuda", torch.float32)
