"""The tracking loss of one render, composited over the static background, as one
autograd node with its gradient written out.

Why: on a GPU a tracker iteration is bound by kernel launches, not arithmetic (H200,
profiled: 42 ms of GPU work in 589 ms of host time over five steps). Autograd's version
of this math records some 25 ops forward and replays about 35 backward, each a launch;
written out, the backward is about 20 ops and the forward (:func:`composite`, then the
sums) records nothing. ``tests/test_render_loss.py`` checks value and gradient against
autograd on the same composition.

The loss, per pixel ``p`` the objects' render covers over the background:

* composite: ``a_all = alpha + (1 - alpha) bg_alpha``, ``depth = (depth_acc + (1 -
  alpha) bg_depth_acc) / a_all``, ``features = f_obj + (1 - alpha) bg_features``;
* ``known``: ``a_all > 0.5`` (and the frame's valid mask): pixels nothing renders carry
  no evidence;
* ``feature_weight * sum(known |features - observed|) / HW``
  ``+ depth_weight * sum(known, has depth: gm(depth - observed)) / (0.05 HW)``, with
  ``gm(e) = e^2 / (e^2 + depth_scale^2)`` (Geman-McClure: residuals well past the scale
  stop pulling).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F


@dataclass(frozen=True)
class LossWeights:
    feature: float
    depth: float
    depth_scale: float  # m


def composite(
    acc: torch.Tensor,
    alpha: torch.Tensor,
    depth_acc: torch.Tensor,
    bg_f: torch.Tensor | None,
    bg_dacc: torch.Tensor,
    bg_a: torch.Tensor,
    n_features: int,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """The objects' render over the static background: (alpha, depth, alpha of all,
    features or None). ``acc``: blended values, the first ``n_features`` features;
    ``depth_acc``: the objects' blend-weighted depth sum."""
    through = 1.0 - alpha
    a_all = torch.addcmul(alpha, through, bg_a)  # one op for x + y z
    depth = torch.addcmul(depth_acc, through, bg_dacc) / a_all.clamp(min=1e-6)
    features = None
    if n_features:
        f_obj = acc[..., :n_features]
        features = f_obj if bg_f is None else torch.addcmul(f_obj, through[..., None], bg_f)
    return alpha, depth, a_all, features


def composite_loss_autograd(
    acc: torch.Tensor,
    alpha: torch.Tensor,
    depth_acc: torch.Tensor,
    background: tuple[torch.Tensor | None, torch.Tensor, torch.Tensor],
    obs_features: torch.Tensor | None,
    obs_depth: torch.Tensor,
    obs_valid: torch.Tensor | None,
    n_features: int,
    weights: LossWeights,
) -> torch.Tensor:
    """:func:`composite_loss` by autograd on :func:`composite`: what ``torch.compile`` is
    given (inductor fuses forward and backward itself), and the reference the written-out
    gradient is tested against."""
    _, depth, alpha_all, features = composite(acc, alpha, depth_acc, *background, n_features)
    loss = torch.zeros((), device=depth.device)
    # pixels nothing renders (the table under where an object stood at scan time was
    # never seen) carry no evidence: left out, else they pull objects back there
    known = alpha_all > 0.5
    if obs_valid is not None:
        known = known & obs_valid
    if features is not None:
        res = (features - obs_features).norm(dim=-1)
        loss = loss + weights.feature * (res * known).sum() / known.numel()
    valid = (obs_depth > 0) & known
    e2 = (depth - obs_depth) ** 2
    gm = e2 / (e2 + weights.depth_scale**2)
    return loss + weights.depth * (gm * valid).sum() / (valid.numel() * 0.05)


class _CompositeLoss(torch.autograd.Function):
    @staticmethod
    def forward(
        ctx,
        acc: torch.Tensor | None,  # (H, W, C): the objects' features first, then the rest
        alpha: torch.Tensor,  # (H, W)
        depth_acc: torch.Tensor,  # (H, W)
        bg_f: torch.Tensor | None,
        bg_dacc: torch.Tensor,
        bg_a: torch.Tensor,
        obs_f: torch.Tensor | None,
        obs_depth: torch.Tensor,
        obs_valid: torch.Tensor | None,
        n_features: int,
        weights: LossWeights,
    ) -> torch.Tensor:
        hw = alpha.numel()
        c_f, c_d = weights.feature / hw, weights.depth / (0.05 * hw)
        s2 = weights.depth_scale**2
        _, depth, a_all, feats = composite(acc, alpha, depth_acc, bg_f, bg_dacc, bg_a, n_features)
        known = a_all > 0.5
        if obs_valid is not None:
            known &= obs_valid
        kf = known.to(alpha.dtype)
        loss = torch.zeros((), dtype=alpha.dtype, device=alpha.device)
        diff = res = None
        if feats is not None:
            diff = feats - obs_f
            res = torch.linalg.vector_norm(diff, dim=-1)
            loss = torch.dot(res.flatten(), kf.flatten()) * c_f
        vm = kf * (obs_depth > 0)
        e = depth - obs_depth
        e2 = e * e
        den = e2 + s2
        loss = torch.add(loss, torch.dot((e2 / den).flatten(), vm.flatten()), alpha=c_d)
        ctx.save_for_backward(a_all, depth, kf, vm, e, den, diff, res, bg_f, bg_a, bg_dacc)
        ctx.n_features, ctx.channels, ctx.c_f, ctx.c_d, ctx.s2 = (
            n_features,
            0 if acc is None else acc.shape[-1],
            c_f,
            c_d,
            s2,
        )
        return loss

    @staticmethod
    def backward(ctx, g: torch.Tensor):
        a_all, depth, kf, vm, e, den, diff, res, bg_f, bg_a, bg_dacc = ctx.saved_tensors
        # depth term: d gm / de = 2 e s^2 / (e^2 + s^2)^2
        g_depth = (e * vm) / (den * den) * (g * (2.0 * ctx.s2 * ctx.c_d))
        g_dacc = g_depth / a_all.clamp(min=1e-6)  # d depth / d (composited depth sum)
        # d depth / d a_all = -depth / a_all where the clamp passes; a_all and the
        # composited depth sum both depend on alpha through (1 - alpha)
        g_alpha = -g_dacc * (depth * (a_all > 1e-6) * (1.0 - bg_a) + bg_dacc)
        g_acc = None  # without features the blended values are not in the loss
        if diff is not None:
            g_feat = diff * (kf / res.clamp(min=1e-12))[..., None] * (g * ctx.c_f)
            if bg_f is not None:
                g_alpha = g_alpha - (g_feat * bg_f).sum(-1)
            pad = ctx.channels - ctx.n_features  # the blended values after the features
            g_acc = F.pad(g_feat, (0, pad)) if pad else g_feat
        return g_acc, g_alpha, g_dacc, None, None, None, None, None, None, None, None


def composite_loss(
    acc: torch.Tensor | None,
    alpha: torch.Tensor,
    depth_acc: torch.Tensor,
    background: tuple[torch.Tensor | None, torch.Tensor, torch.Tensor],
    obs_features: torch.Tensor | None,
    obs_depth: torch.Tensor,
    obs_valid: torch.Tensor | None,
    n_features: int,
    weights: LossWeights,
) -> torch.Tensor:
    """The loss (a 0-dim tensor) of the objects' render (``acc`` (H, W, C) blended values,
    of which the first ``n_features`` are features, 0 for none; ``alpha`` and
    ``depth_acc`` (H, W)) over ``background`` = (features or None, blend-weighted depth
    sum, alpha), against the frame's features, depth (0: unknown) and valid mask."""
    bg_f, bg_dacc, bg_a = background
    return _CompositeLoss.apply(
        acc,
        alpha,
        depth_acc,
        bg_f,
        bg_dacc,
        bg_a,
        obs_features,
        obs_depth,
        obs_valid,
        n_features,
        weights,
    )
