"""A tile-based, differentiable Gaussian rasteriser in pure PyTorch (CPU or any device).

Same maths as 3DGS / gsplat's classic mode: EWA projection with a 0.3 px² low-pass,
per-axis 3-sigma screen extents, 16 x 16 pixel tiles, front-to-back alpha blending
with alpha clamped to 0.99, contributions under 1/255 dropped and blending stopped
once transmittance falls below 1e-4.

How it stays fast on a CPU: Gaussians are binned to the tiles their extents touch
and depth-sorted per tile (integer keys, no gradients); tiles are then processed in
chunks of similar list length, so each chunk is one dense (tiles x 256 px x K)
computation with little padding. Autograd differentiates everything from the 3D
parameters to the pixels; ``means2d`` is a leaf of that graph (as in gsplat) so
densification strategies can read its gradient.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

TILE = 8
ALPHA_MIN = 1.0 / 255.0
ALPHA_MAX = 0.99
T_MIN = 1e-4


def quat_to_rotmat(q: torch.Tensor) -> torch.Tensor:
    """Unit quaternions (..., 4) wxyz -> rotation matrices (..., 3, 3)."""
    w, x, y, z = q.unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - w * z),
            2 * (x * z + w * y),
            2 * (x * y + w * z),
            1 - 2 * (x * x + z * z),
            2 * (y * z - w * x),
            2 * (x * z - w * y),
            2 * (y * z + w * x),
            1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(*q.shape[:-1], 3, 3)


def project(
    means: torch.Tensor,
    quats: torch.Tensor,
    scales: torch.Tensor,
    viewmats: torch.Tensor,
    Ks: torch.Tensor,
    width: int,
    height: int,
    near: float,
    far: float,
    eps2d: float = 0.3,
) -> tuple[torch.Tensor, ...]:
    """For C cameras: screen means (C, N, 2), conics (C, N, 3), depths (C, N), radii (C, N, 2)
    int32 (zero where culled) and visibility (C, N)."""
    R, t = viewmats[:, :3, :3], viewmats[:, :3, 3]
    p = torch.einsum("cij,nj->cni", R, means) + t[:, None, :]
    z = p[..., 2]
    zc = z.clamp(min=near)
    fx, fy = Ks[:, 0, 0][:, None], Ks[:, 1, 1][:, None]
    cx, cy = Ks[:, 0, 2][:, None], Ks[:, 1, 2][:, None]
    # as gsplat/3DGS: clamp far-off-axis projections so the Jacobian stays sane
    tan_x, tan_y = 0.5 * width / fx, 0.5 * height / fy
    tx = zc * torch.minimum(
        torch.maximum(p[..., 0] / zc, -(cx / fx + 0.3 * tan_x)), (width - cx) / fx + 0.3 * tan_x
    )
    ty = zc * torch.minimum(
        torch.maximum(p[..., 1] / zc, -(cy / fy + 0.3 * tan_y)), (height - cy) / fy + 0.3 * tan_y
    )
    zero = torch.zeros_like(zc)
    J = torch.stack(
        [fx / zc, zero, -fx * tx / (zc * zc), zero, fy / zc, -fy * ty / (zc * zc)], dim=-1
    ).reshape(*zc.shape, 2, 3)
    Rq = quat_to_rotmat(F.normalize(quats, dim=-1))
    M = Rq * scales[:, None, :]
    cov3d = M @ M.transpose(1, 2)
    cov_cam = R[:, None] @ cov3d[None] @ R[:, None].transpose(-1, -2)
    cov2d = J @ cov_cam @ J.transpose(-1, -2)
    a = cov2d[..., 0, 0] + eps2d
    b = cov2d[..., 0, 1]
    c = cov2d[..., 1, 1] + eps2d
    det = a * c - b * b
    det_ok = det > 1e-12
    inv_det = 1.0 / torch.where(det_ok, det, torch.ones_like(det))
    conics = torch.stack([c * inv_det, -b * inv_det, a * inv_det], dim=-1)
    means2d = torch.stack([fx * p[..., 0] / zc + cx, fy * p[..., 1] / zc + cy], dim=-1)
    with torch.no_grad():
        rx = torch.ceil(3.0 * torch.sqrt(a.clamp(min=0)))
        ry = torch.ceil(3.0 * torch.sqrt(c.clamp(min=0)))
        mx, my = means2d[..., 0], means2d[..., 1]
        visible = (
            (z > near)
            & (z < far)
            & det_ok
            & (mx + rx > 0)
            & (mx - rx < width)
            & (my + ry > 0)
            & (my - ry < height)
        )
        radii = torch.stack([rx, ry], dim=-1).to(torch.int32) * visible[..., None]
    return means2d, conics, z, radii, visible


def _bin(
    means2d: torch.Tensor,
    radii: torch.Tensor,
    depths: torch.Tensor,
    visible: torch.Tensor,
    width: int,
    height: int,
) -> tuple[torch.Tensor, torch.Tensor, int, int]:
    """(tile id, Gaussian id) pairs sorted by tile then depth; and the tile grid size."""
    ntx, nty = math.ceil(width / TILE), math.ceil(height / TILE)
    ids = torch.nonzero(visible).squeeze(1)
    if len(ids) == 0:
        empty = torch.zeros(0, dtype=torch.int64, device=means2d.device)
        return empty, empty, ntx, nty
    m = means2d[ids].detach()
    r = radii[ids].to(m.dtype)
    x0 = ((m[:, 0] - r[:, 0]) / TILE).floor().clamp(0, ntx - 1).long()
    x1 = ((m[:, 0] + r[:, 0]) / TILE).floor().clamp(0, ntx - 1).long()
    y0 = ((m[:, 1] - r[:, 1]) / TILE).floor().clamp(0, nty - 1).long()
    y1 = ((m[:, 1] + r[:, 1]) / TILE).floor().clamp(0, nty - 1).long()
    nx, ny = x1 - x0 + 1, y1 - y0 + 1
    counts = nx * ny
    gauss = torch.repeat_interleave(torch.arange(len(ids), device=m.device), counts)
    offsets = torch.cumsum(counts, 0) - counts
    local = torch.arange(len(gauss), device=m.device) - offsets[gauss]
    tx = x0[gauss] + local % nx[gauss]
    ty = y0[gauss] + local // nx[gauss]
    tile = ty * ntx + tx
    depth_rank = torch.empty_like(ids)
    depth_rank[torch.argsort(depths[ids].detach())] = torch.arange(len(ids), device=m.device)
    key = tile * len(ids) + depth_rank[gauss]
    order = torch.argsort(key)
    return tile[order], ids[gauss[order]], ntx, nty


class _Layer(torch.autograd.Function):
    """One layer of L depth-sorted Gaussians over the P pixels of A tiles, fused.

    Forward: Gaussian falloff at each pixel, alpha (clamped to 0.99, dropped under
    1/255), front-to-back blending from the incoming transmittance. Backward is
    written out (suffix sums, recomputed falloff) so that no (A, P, L) intermediate
    beyond alpha and the weights is kept, and autograd sees only the gathers.
    Gaussians met once transmittance is below 1e-4 contribute nothing (gsplat's early
    stop) but still attenuate it, so alpha = 1 - transmittance stays smooth.

    Inputs: means2d (A, L, 2), conics (A, L, 3), opacities (A, L), values (A, L, D),
    trans_in (A, P, 1); constants pixels (A, P, 2) and slot (A, L) (real entries).
    Outputs: contribution (A, P, D), transmittance after the layer (A, P, 1).
    """

    @staticmethod
    def _falloff(mu, con, pix):
        dx = pix[:, :, None, 0] - mu[:, None, :, 0]
        dy = pix[:, :, None, 1] - mu[:, None, :, 1]
        power = (
            -0.5 * (con[:, None, :, 0] * dx * dx + con[:, None, :, 2] * dy * dy)
            - con[:, None, :, 1] * dx * dy
        )
        return dx, dy, power

    @staticmethod
    def forward(ctx, mu, con, op, values, trans_in, pix, slot):
        _, _, power = _Layer._falloff(mu, con, pix)
        raw = op[:, None, :] * torch.exp(power.clamp(max=0.0))
        keep = slot[:, None, :] & (power <= 0) & (raw >= ALPHA_MIN)
        alpha = raw.clamp(max=ALPHA_MAX) * keep
        one_minus = 1.0 - alpha
        local = torch.cumprod(one_minus, dim=-1)
        excl = torch.cat([torch.ones_like(local[..., :1]), local[..., :-1]], dim=-1)
        t_excl = trans_in * excl
        w = alpha * t_excl * (t_excl > T_MIN)
        contrib = torch.einsum("apk,akd->apd", w, values)
        trans_out = trans_in * local[..., -1:]
        ctx.save_for_backward(mu, con, op, values, trans_in, pix, alpha, w, trans_out)
        return contrib, trans_out

    @staticmethod
    def backward(ctx, g_contrib, g_trans):
        mu, con, _op, values, trans_in, pix, alpha, w, trans_out = ctx.saved_tensors
        g_values = torch.einsum("apk,apd->akd", w, g_contrib)
        s = torch.einsum("akd,apd->apk", values, g_contrib)
        ws = w * s
        total = ws.sum(-1, keepdim=True)
        tail = total - torch.cumsum(ws, dim=-1) + trans_out * g_trans
        t_excl_live = w / alpha.clamp(min=1e-12)
        g_alpha = t_excl_live * s - tail / (1.0 - alpha)
        g_trans_in = (total + trans_out * g_trans) / trans_in.clamp(min=1e-12)
        # through alpha = op * exp(power), where not clamped and kept
        g_alpha = g_alpha * ((alpha > 0) & (alpha < ALPHA_MAX))
        dx, dy, power = _Layer._falloff(mu, con, pix)
        falloff = torch.exp(power.clamp(max=0.0))
        g_op = (g_alpha * falloff).sum(1)
        g_power = g_alpha * alpha  # d alpha / d power = op * falloff = alpha (unclamped here)
        a, b, c = con[:, None, :, 0], con[:, None, :, 1], con[:, None, :, 2]
        g_mu = torch.stack(
            [(g_power * (a * dx + b * dy)).sum(1), (g_power * (c * dy + b * dx)).sum(1)], dim=-1
        )
        g_con = torch.stack(
            [
                (g_power * (-0.5 * dx * dx)).sum(1),
                (g_power * (-dx * dy)).sum(1),
                (g_power * (-0.5 * dy * dy)).sum(1),
            ],
            dim=-1,
        )
        return g_mu, g_con, g_op, g_values, g_trans_in, None, None


def rasterize_camera(
    means2d: torch.Tensor,
    conics: torch.Tensor,
    opacities: torch.Tensor,
    values: torch.Tensor,
    radii: torch.Tensor,
    depths: torch.Tensor,
    visible: torch.Tensor,
    width: int,
    height: int,
    layer: int = 32,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Blend ``values`` (N, D) front to back: image (H, W, D) and alpha (H, W, 1).

    Every tile walks its depth-sorted list ``layer`` Gaussians at a time, carrying its
    pixels' transmittance; a tile leaves the walk once all its pixels are saturated
    (transmittance < 1e-4). Opaque surfaces are thus paid for only down to where they
    hide everything, as gsplat's per-pixel early exit does.
    """
    device, dtype = values.device, values.dtype
    D = values.shape[1]
    P = TILE * TILE
    tiles, gids, ntx, nty = _bin(means2d, radii, depths, visible, width, height)
    n_all = nty * ntx
    colour_acc = torch.zeros(n_all, P, D, device=device, dtype=dtype)
    alpha_acc = torch.zeros(n_all, P, 1, device=device, dtype=dtype)
    if len(tiles) > 0:
        uniq, counts = torch.unique_consecutive(tiles, return_counts=True)
        starts = torch.cumsum(counts, 0) - counts
        py, px = torch.meshgrid(
            torch.arange(TILE, device=device), torch.arange(TILE, device=device), indexing="ij"
        )
        pix_local = torch.stack([px.reshape(-1), py.reshape(-1)], dim=-1).to(dtype) + 0.5
        origin = torch.stack([(uniq % ntx) * TILE, (uniq // ntx) * TILE], dim=-1).to(dtype)
        pix_x = (origin[:, None, 0] + pix_local[None, :, 0])[:, :, None]  # (T, P, 1)
        pix_y = (origin[:, None, 1] + pix_local[None, :, 1])[:, :, None]
        trans = torch.ones(len(uniq), P, 1, device=device, dtype=dtype)  # of the active tiles
        ar = torch.arange(layer, device=device)
        active = torch.arange(len(uniq), device=device)
        contributions: list[tuple[torch.Tensor, torch.Tensor]] = []
        finished: list[tuple[torch.Tensor, torch.Tensor]] = []
        px_all, py_all = pix_x, pix_y
        offset = 0
        while len(active) > 0:
            lens = (counts[active] - offset).clamp(min=0, max=layer)
            slot = ar[None, :] < lens[:, None]  # (A, L)
            gather = (starts[active][:, None] + offset + ar[None, :]).clamp(max=len(gids) - 1)
            g = gids[gather]
            pix = torch.stack([px_all[..., 0], py_all[..., 0]], dim=-1)
            contrib, trans = _Layer.apply(
                means2d[g], conics[g], opacities[g], values[g], trans, pix, slot
            )
            contributions.append((active, contrib))
            offset += layer
            still = (counts[active] > offset) & (trans.detach().amax(dim=(1, 2)) > T_MIN)
            if not bool(still.all()):
                finished.append((active[~still], trans[~still]))
                active, trans = active[still], trans[still]
                px_all, py_all = px_all[still], py_all[still]
        ids = torch.cat([c[0] for c in contributions])
        vals = torch.cat([c[1] for c in contributions])
        colour_tiles = torch.zeros(len(uniq), P, D, device=device, dtype=dtype).index_add(
            0, ids, vals
        )
        done_ids = torch.cat([f[0] for f in finished])
        done_t = torch.cat([f[1] for f in finished])
        trans_tiles = torch.ones(len(uniq), P, 1, device=device, dtype=dtype).index_copy(
            0, done_ids, done_t
        )
        colour_acc = colour_acc.index_copy(0, uniq, colour_tiles)
        alpha_acc = alpha_acc.index_copy(0, uniq, 1.0 - trans_tiles)
    img = torch.cat([colour_acc, alpha_acc], dim=-1)
    img = (
        img.reshape(nty, ntx, TILE, TILE, D + 1)
        .permute(0, 2, 1, 3, 4)
        .reshape(nty * TILE, ntx * TILE, D + 1)
    )
    img = img[:height, :width]
    return img[..., :D], img[..., D:]


@torch.no_grad()
def top_weights(
    means2d: torch.Tensor,
    conics: torch.Tensor,
    opacities: torch.Tensor,
    radii: torch.Tensor,
    depths: torch.Tensor,
    visible: torch.Tensor,
    width: int,
    height: int,
    k: int = 16,
    layer: int = 32,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The ``k`` largest blending weights of every pixel and whose they are.

    Returns ids (H, W, k) int64 (-1: no Gaussian) and weights (H, W, k). For fixed
    geometry any per-Gaussian value renders as ``sum(weights * value[ids])``, which is
    how grouping trains many steps on one rasterisation per view. The same walk as
    :func:`rasterize_camera`, without gradients.
    """
    device, dtype = means2d.device, means2d.dtype
    P = TILE * TILE
    tiles, gids, ntx, nty = _bin(means2d, radii, depths, visible, width, height)
    n_all = nty * ntx
    out_w = torch.zeros(n_all, P, k, device=device, dtype=dtype)
    out_i = torch.full((n_all, P, k), -1, device=device, dtype=torch.int64)
    if len(tiles) > 0:
        uniq, counts = torch.unique_consecutive(tiles, return_counts=True)
        starts = torch.cumsum(counts, 0) - counts
        py, px = torch.meshgrid(
            torch.arange(TILE, device=device), torch.arange(TILE, device=device), indexing="ij"
        )
        pix_local = torch.stack([px.reshape(-1), py.reshape(-1)], dim=-1).to(dtype) + 0.5
        origin = torch.stack([(uniq % ntx) * TILE, (uniq // ntx) * TILE], dim=-1).to(dtype)
        pix = origin[:, None, :] + pix_local[None]  # (T, P, 2)
        trans = torch.ones(len(uniq), P, 1, device=device, dtype=dtype)
        best_w = torch.zeros(len(uniq), P, k, device=device, dtype=dtype)
        best_i = torch.full((len(uniq), P, k), -1, device=device, dtype=torch.int64)
        ar = torch.arange(layer, device=device)
        active = torch.arange(len(uniq), device=device)
        offset = 0
        while len(active) > 0:
            lens = (counts[active] - offset).clamp(min=0, max=layer)
            slot = ar[None, :] < lens[:, None]
            gather = (starts[active][:, None] + offset + ar[None, :]).clamp(max=len(gids) - 1)
            g = gids[gather]
            _, _, power = _Layer._falloff(means2d[g], conics[g], pix[active])
            raw = opacities[g][:, None, :] * torch.exp(power.clamp(max=0.0))
            keep = slot[:, None, :] & (power <= 0) & (raw >= ALPHA_MIN)
            alpha = raw.clamp(max=ALPHA_MAX) * keep
            local = torch.cumprod(1.0 - alpha, dim=-1)
            excl = torch.cat([torch.ones_like(local[..., :1]), local[..., :-1]], dim=-1)
            t_excl = trans[active] * excl
            w = alpha * t_excl * (t_excl > T_MIN)
            cand_w = torch.cat([best_w[active], w], dim=-1)
            cand_i = torch.cat([best_i[active], g[:, None, :].expand(-1, P, -1)], dim=-1)
            top_w, top_j = cand_w.topk(k, dim=-1)
            best_w[active] = top_w
            best_i[active] = torch.where(top_w > 0, cand_i.gather(-1, top_j), -1)
            trans[active] = trans[active] * local[..., -1:]
            offset += layer
            still = (counts[active] > offset) & (trans[active].amax(dim=(1, 2)) > T_MIN)
            active = active[still]
        out_w = out_w.index_copy(0, uniq, best_w)
        out_i = out_i.index_copy(0, uniq, best_i)

    def image(t: torch.Tensor) -> torch.Tensor:
        return (
            t.reshape(nty, ntx, TILE, TILE, k)
            .permute(0, 2, 1, 3, 4)
            .reshape(nty * TILE, ntx * TILE, k)[:height, :width]
        )

    return image(out_i), image(out_w)
