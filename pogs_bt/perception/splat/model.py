"""The Gaussian splat model: a dict of parameters, plus per-group rigid transforms.

Parameters (gsplat's naming, so its strategies act on them directly):
``means`` (N, 3) m, ``quats`` (N, 4) wxyz, ``scales`` (N, 3) log-metres,
``opacities`` (N,) logits, ``sh0`` (N, 1, 3), ``shN`` (N, K-1, 3) and ``features``
(N, F) for extra channels (the visual features) that render like colour.
``group_ids`` (N,) assigns each Gaussian to an object (-1: background); a rigid
transform per group moves its means and rotations at render time, and is
differentiable: the tracker optimises exactly these.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from pogs_bt.perception.splat.raster_torch import quat_to_rotmat
from pogs_bt.perception.splat.rasterize import Backend, Render, rasterize
from pogs_bt.perception.splat.sh import num_sh_bases, rgb_to_sh0


def quat_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product of wxyz quaternions (..., 4)."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        dim=-1,
    )


def nearest_neighbour_distance(points: torch.Tensor, k: int = 3) -> torch.Tensor:
    """Mean distance to the k nearest other points, (N,), on ``points``' device.

    A k-d tree on the host: the exact all-pairs search it replaces took 9 s for a
    60 000-point scan cloud on 2 CPU cores (minutes on a loaded machine, with no
    cancellation check inside), the tree 0.1 s; a duplicate point counts as a neighbour
    at distance 0, as before.
    """
    from scipy.spatial import cKDTree

    n = len(points)
    if n < 2:
        return torch.full((n,), float("inf"), dtype=points.dtype, device=points.device)
    kk = min(k, n - 1)
    host = points.detach().cpu().double().numpy()
    d, _ = cKDTree(host).query(host, k=kk + 1, workers=-1)
    mean = d[:, 1:].mean(axis=1)  # column 0: the point itself
    return torch.as_tensor(mean, dtype=points.dtype, device=points.device)


@dataclass
class Camera:
    """A pinhole camera for rendering: world-to-camera ``viewmat`` (OpenCV axes) and ``K``
    in the rasterisers' pixel convention (see :meth:`from_pose`)."""

    viewmat: torch.Tensor  # (4, 4)
    K: torch.Tensor  # (3, 3)
    width: int
    height: int

    @classmethod
    def from_pose(
        cls,
        T_world_camera: np.ndarray,
        K: np.ndarray,
        width: int,
        height: int,
        device: torch.device | str = "cpu",
    ) -> Camera:
        """``K`` in OpenCV's convention (pixel i's centre at coordinate i); stored in the
        rasterisers' (gsplat's: pixel i spans [i, i + 1], its centre at i + 0.5), so a
        render lines up with the camera's image to the sub-pixel."""
        view = np.linalg.inv(np.asarray(T_world_camera, float))
        Kr = np.asarray(K, float).copy()
        Kr[0, 2] += 0.5
        Kr[1, 2] += 0.5
        return cls(
            torch.tensor(view, dtype=torch.float32, device=device),
            torch.tensor(Kr, dtype=torch.float32, device=device),
            width,
            height,
        )

    def scaled(self, factor: float) -> Camera:
        """The same camera at ``factor`` times the resolution (pixel edges scale)."""
        K = self.K.clone()
        K[:2] *= factor
        return Camera(self.viewmat, K, round(self.width * factor), round(self.height * factor))


class GaussianModel:
    """Gaussians as a ParameterDict plus object groups."""

    def __init__(
        self,
        params: dict[str, torch.Tensor],
        sh_degree: int = 3,
        group_ids: torch.Tensor | None = None,
    ) -> None:
        self.params = torch.nn.ParameterDict(
            {
                k: v if isinstance(v, torch.nn.Parameter) else torch.nn.Parameter(v)
                for k, v in params.items()
            }
        )
        self.max_sh_degree = sh_degree
        self.active_sh_degree = sh_degree
        n = len(self.params["means"])
        self.group_ids = (
            group_ids
            if group_ids is not None
            else torch.full((n,), -1, dtype=torch.long, device=self.params["means"].device)
        )

    # --- construction -------------------------------------------------------------------
    @classmethod
    def from_points(
        cls,
        points: np.ndarray | torch.Tensor,
        colours: np.ndarray | torch.Tensor,
        feature_dim: int = 0,
        sh_degree: int = 3,
        initial_opacity: float = 0.5,
        device: str | torch.device = "cpu",
        scale_factor: float = 1.0,
    ) -> GaussianModel:
        """Seed from a coloured point cloud; scales from mean 3-NN distances."""
        pts = torch.as_tensor(np.asarray(points), dtype=torch.float32, device=device)
        rgb = torch.as_tensor(np.asarray(colours), dtype=torch.float32, device=device).clamp(0, 1)
        n = len(pts)
        dist = nearest_neighbour_distance(pts).clamp(min=1e-4) * scale_factor
        quats = torch.zeros(n, 4, device=device)
        quats[:, 0] = 1.0
        shN = torch.zeros(n, num_sh_bases(sh_degree) - 1, 3, device=device)
        params = {
            "means": pts,
            "quats": quats,
            "scales": torch.log(dist)[:, None].repeat(1, 3),
            "opacities": torch.full(
                (n,), math.log(initial_opacity / (1 - initial_opacity)), device=device
            ),
            "sh0": rgb_to_sh0(rgb)[:, None, :],
            "shN": shN,
        }
        if feature_dim > 0:
            params["features"] = torch.zeros(n, feature_dim, device=device)
        return cls(params, sh_degree)

    # --- access -------------------------------------------------------------------------
    @property
    def num_gaussians(self) -> int:
        return len(self.params["means"])

    @property
    def device(self) -> torch.device:
        return self.params["means"].device

    @property
    def feature_dim(self) -> int:
        return self.params["features"].shape[1] if "features" in self.params else 0

    def sh(self) -> torch.Tensor:
        return torch.cat([self.params["sh0"], self.params["shN"]], dim=1)

    # --- rendering ----------------------------------------------------------------------
    def transformed(
        self, group_quats: torch.Tensor | None = None, group_trans: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Means and quats with each group's rigid transform applied (about the world origin).

        ``group_quats`` (G, 4) wxyz and ``group_trans`` (G, 3): group g's Gaussians move by
        x -> R_g x + t_g. Gaussians with group id -1, or beyond G, do not move.
        """
        means, quats = self.params["means"], self.params["quats"]
        if group_quats is None:
            return means, quats
        G = group_quats.shape[0]
        gid = self.group_ids
        moving = (gid >= 0) & (gid < G)
        if not bool(moving.any()):
            return means, quats
        idx = gid.clamp(min=0, max=G - 1)
        q = F.normalize(group_quats, dim=-1)[idx]
        R = quat_to_rotmat(q)
        t = group_trans[idx] if group_trans is not None else torch.zeros_like(means)
        new_means = torch.where(moving[:, None], torch.einsum("nij,nj->ni", R, means) + t, means)
        new_quats = torch.where(moving[:, None], quat_multiply(q, quats), quats)
        return new_means, new_quats

    def render(
        self,
        cameras: list[Camera],
        backend: Backend = "torch",
        with_rgb: bool = True,
        with_features: bool = False,
        group_quats: torch.Tensor | None = None,
        group_trans: torch.Tensor | None = None,
        background: torch.Tensor | None = None,
        mask: torch.Tensor | None = None,
    ) -> Render:
        """Render into cameras of one size; ``mask`` (N,) bool restricts which Gaussians draw."""
        means, quats = self.transformed(group_quats, group_trans)
        p = self.params
        scales = torch.exp(p["scales"])
        opacities = torch.sigmoid(p["opacities"])
        sh = self.sh() if with_rgb else None
        feats = p["features"] if (with_features and "features" in p) else None
        if mask is not None:
            means, quats, scales, opacities = (
                means[mask],
                quats[mask],
                scales[mask],
                opacities[mask],
            )
            sh = sh[mask] if sh is not None else None
            feats = feats[mask] if feats is not None else None
        viewmats = torch.stack([c.viewmat for c in cameras])
        Ks = torch.stack([c.K for c in cameras])
        w, h = cameras[0].width, cameras[0].height
        return rasterize(
            means,
            quats,
            scales,
            opacities,
            viewmats,
            Ks,
            w,
            h,
            sh=sh,
            sh_degree=self.active_sh_degree,
            features=feats,
            backend=backend,
            background=background,
        )
