"""The tracking loss (:mod:`~pogs_bt.perception.tracking.render_loss`) as two Triton
kernels, forward and backward, for CUDA devices.

Why: with the math written out, the loss node still ran about 20 tensor ops each way,
every one a kernel launch (0.54 ms forward, 0.52 ms backward per iteration on an H100's
host, profiled 2026-12-17; the GPU work in them is microseconds on 77k pixels). Here the
forward is one kernel over pixel blocks writing a partial sum per block (then one sum:
deterministic, unlike atomics), and the backward one kernel that recomputes the
composite per pixel and writes the three gradients. Same math, same order of operations
per pixel as :class:`~pogs_bt.perception.tracking.render_loss._CompositeLoss`; the tests
compare both to autograd (``tests/test_render_loss.py``, ``gpu`` marker, or on the CPU
with ``TRITON_INTERPRET=1``).

Triton ships with CUDA builds of torch; importing this module fails without it (the
tracker then keeps the torch version).
"""

from __future__ import annotations

import torch
import triton
import triton.language as tl

from pogs_bt.perception.tracking.render_loss import LossWeights

BLOCK = 128  # pixels per program


@triton.jit
def _composite_px(alpha_p, dacc_p, bga_p, bgd_p, obsd_p, valid_p, offs, m, s_a, s_d, s_ba,
                 s_bd, s_od, HAS_VALID: tl.constexpr):  # fmt: skip
    a = tl.load(alpha_p + offs * s_a, mask=m, other=0.0)
    ba = tl.load(bga_p + offs * s_ba, mask=m, other=0.0)
    bd = tl.load(bgd_p + offs * s_bd, mask=m, other=0.0)
    through = 1.0 - a
    a_all = a + through * ba
    depth = (tl.load(dacc_p + offs * s_d, mask=m, other=0.0) + through * bd) / tl.maximum(
        a_all, 1e-6
    )
    known = (a_all > 0.5) & m
    if HAS_VALID:
        known = known & (tl.load(valid_p + offs, mask=m, other=0) != 0)
    od = tl.load(obsd_p + offs * s_od, mask=m, other=0.0)
    vm = known & (od > 0.0)
    e = depth - od
    return through, a_all, depth, known, vm, e, ba, bd


@triton.jit
def _features_px(acc_p, bgf_p, obsf_p, offs, m, through, s_acc, s_bgf, s_of,
                F: tl.constexpr, FP: tl.constexpr, HAS_BGF: tl.constexpr):  # fmt: skip
    ch = tl.arange(0, FP)
    m2 = m[:, None] & (ch < F)[None, :]
    f = tl.load(acc_p + offs[:, None] * s_acc + ch[None, :], mask=m2, other=0.0)
    bgf = tl.zeros_like(f)
    if HAS_BGF:
        bgf = tl.load(bgf_p + offs[:, None] * s_bgf + ch[None, :], mask=m2, other=0.0)
        f = f + through[:, None] * bgf
    diff = f - tl.load(obsf_p + offs[:, None] * s_of + ch[None, :], mask=m2, other=0.0)
    res = tl.sqrt(tl.sum(diff * diff, axis=1))
    return diff, res, bgf, ch


@triton.jit
def _forward(acc_p, alpha_p, dacc_p, bgf_p, bgd_p, bga_p, obsf_p, obsd_p, valid_p, part_p,
            n, s_acc, s_a, s_d, s_bgf, s_bd, s_ba, s_of, s_od, c_f, c_d, s2,
            F: tl.constexpr, FP: tl.constexpr, HAS_BGF: tl.constexpr,
            HAS_VALID: tl.constexpr, BLOCK: tl.constexpr):  # fmt: skip
    offs = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    m = offs < n
    through, _a_all, _depth, known, vm, e, _ba, _bd = _composite_px(
        alpha_p, dacc_p, bga_p, bgd_p, obsd_p, valid_p, offs, m, s_a, s_d, s_ba, s_bd, s_od,
        HAS_VALID,
    )  # fmt: skip
    e2 = e * e
    total = tl.sum(tl.where(vm, e2 / (e2 + s2), 0.0), axis=0) * c_d
    if F > 0:
        _diff, res, _bgf, _ch = _features_px(
            acc_p, bgf_p, obsf_p, offs, m, through, s_acc, s_bgf, s_of, F, FP, HAS_BGF
        )
        total += tl.sum(tl.where(known, res, 0.0), axis=0) * c_f
    tl.store(part_p + tl.program_id(0), total)


@triton.jit
def _backward(g_p, acc_p, alpha_p, dacc_p, bgf_p, bgd_p, bga_p, obsf_p, obsd_p, valid_p,
             gacc_p, galpha_p, gdacc_p, n, C, s_acc, s_a, s_d, s_bgf, s_bd, s_ba, s_of,
             s_od, c_f, c_d, s2, F: tl.constexpr, FP: tl.constexpr,
             HAS_BGF: tl.constexpr, HAS_VALID: tl.constexpr,
             BLOCK: tl.constexpr):  # fmt: skip
    offs = tl.program_id(0) * BLOCK + tl.arange(0, BLOCK)
    m = offs < n
    g = tl.load(g_p)
    through, a_all, depth, known, vm, e, ba, bd = _composite_px(
        alpha_p, dacc_p, bga_p, bgd_p, obsd_p, valid_p, offs, m, s_a, s_d, s_ba, s_bd, s_od,
        HAS_VALID,
    )  # fmt: skip
    den = e * e + s2
    # d gm / de = 2 e s^2 / (e^2 + s^2)^2
    g_depth = tl.where(vm, e, 0.0) / (den * den) * (g * (2.0 * s2 * c_d))
    g_dacc = g_depth / tl.maximum(a_all, 1e-6)
    g_alpha = -g_dacc * (depth * tl.where(a_all > 1e-6, 1.0, 0.0) * (1.0 - ba) + bd)
    if F > 0:
        diff, res, bgf, ch = _features_px(
            acc_p, bgf_p, obsf_p, offs, m, through, s_acc, s_bgf, s_of, F, FP, HAS_BGF
        )
        scale = tl.where(known, 1.0, 0.0) / tl.maximum(res, 1e-12) * (g * c_f)
        g_feat = diff * scale[:, None]
        if HAS_BGF:
            g_alpha = g_alpha - tl.sum(g_feat * bgf, axis=1)
        # one store over all C channels: those after the features (not in the loss:
        # their loads were masked, so diff and g_feat are 0 there) get 0
        tl.store(
            gacc_p + offs[:, None] * C + ch[None, :],
            g_feat,
            mask=m[:, None] & (ch < C)[None, :],
        )
    tl.store(galpha_p + offs, g_alpha, mask=m)
    tl.store(gdacc_p + offs, g_dacc, mask=m)


def _pixel_stride(t: torch.Tensor) -> tuple[torch.Tensor, int]:
    """(t, stride between pixels) for an (H, W) or (H, W, C) tensor laid out pixel after
    pixel with unit channel stride (a channel slice of a render is); else a contiguous
    copy."""
    H, W = t.shape[:2]
    unit = t.dim() == 2 or t.stride(2) == 1 or t.shape[2] == 1
    if unit and (H == 1 or t.stride(0) == W * t.stride(1)):
        return t, t.stride(1)
    t = t.contiguous()
    return t, t.stride(1)


def _pow2(n: int) -> int:
    return 1 << max(0, (n - 1).bit_length())


class _FusedCompositeLoss(torch.autograd.Function):
    @staticmethod
    def forward(ctx, acc, alpha, depth_acc, bg_f, bg_dacc, bg_a, obs_f, obs_depth, obs_valid,
                n_features, weights: LossWeights):  # fmt: skip
        H, W = alpha.shape
        n = H * W
        hw = alpha.numel()
        consts = (weights.feature / hw, weights.depth / (0.05 * hw), weights.depth_scale**2)
        F = n_features if acc is not None and obs_f is not None else 0
        ins, strides = [], []
        dummy = alpha  # pointers to tensors a kernel does not read
        for t in (acc, alpha, depth_acc, bg_f, bg_dacc, bg_a, obs_f, obs_depth):
            if t is None:
                ins.append(dummy)
                strides.append(0)
            else:
                t, s = _pixel_stride(t)
                ins.append(t)
                strides.append(s)
        valid = obs_valid.contiguous().view(torch.uint8) if obs_valid is not None else dummy
        blocks = triton.cdiv(n, BLOCK)
        part = torch.empty(blocks, dtype=alpha.dtype, device=alpha.device)
        meta = {
            "F": F,
            "FP": _pow2(max(F, 1)),
            "HAS_BGF": bg_f is not None and F > 0,
            "HAS_VALID": obs_valid is not None,
            "BLOCK": BLOCK,
        }
        s_acc, s_a, s_d, s_bgf, s_bd, s_ba, s_of, s_od = strides
        _forward[(blocks,)](
            ins[0], ins[1], ins[2], ins[3], ins[4], ins[5], ins[6], ins[7], valid, part, n,
            s_acc, s_a, s_d, s_bgf, s_bd, s_ba, s_of, s_od, *consts, **meta,
        )  # fmt: skip
        ctx.save_for_backward(*ins, valid)
        ctx.strides, ctx.consts, ctx.meta = strides, consts, meta
        ctx.channels = 0 if acc is None else acc.shape[-1]
        ctx.has_acc = acc is not None
        return part.sum()

    @staticmethod
    def backward(ctx, g):
        acc, alpha, dacc, bgf, bgd, bga, obsf, obsd, valid = ctx.saved_tensors
        H, W = alpha.shape
        n = H * W
        C = max(ctx.channels, 1)
        g_acc = torch.empty(H, W, C, dtype=alpha.dtype, device=alpha.device)
        g_alpha = torch.empty(H, W, dtype=alpha.dtype, device=alpha.device)
        g_dacc = torch.empty(H, W, dtype=alpha.dtype, device=alpha.device)
        meta = dict(ctx.meta)
        F = meta["F"]
        meta["FP"] = _pow2(max(C, F, 1))  # the features' width, padded to all C channels
        s_acc, s_a, s_d, s_bgf, s_bd, s_ba, s_of, s_od = ctx.strides
        _backward[(triton.cdiv(n, BLOCK),)](
            g.contiguous(), acc, alpha, dacc, bgf, bgd, bga, obsf, obsd, valid, g_acc, g_alpha,
            g_dacc, n, C, s_acc, s_a, s_d, s_bgf, s_bd, s_ba, s_of, s_od, *ctx.consts, **meta,
        )  # fmt: skip
        if not ctx.has_acc:
            out_acc = None
        elif F == 0:  # the blended values are not in the loss without features
            out_acc = torch.zeros_like(acc)
        else:
            out_acc = g_acc
        return out_acc, g_alpha, g_dacc, None, None, None, None, None, None, None, None


def fused_composite_loss(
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
    """:func:`~pogs_bt.perception.tracking.render_loss.composite_loss` in two kernels
    (same arguments and value)."""
    bg_f, bg_dacc, bg_a = background
    return _FusedCompositeLoss.apply(
        acc, alpha, depth_acc, bg_f, bg_dacc, bg_a, obs_features, obs_depth, obs_valid,
        n_features, weights,
    )  # fmt: skip
