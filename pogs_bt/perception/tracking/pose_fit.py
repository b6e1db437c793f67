"""The tracker's numerical core: every tracked object's Gaussians rendered at candidate
poses, the fit of a render to an observed frame, Adam on the poses, and the evidence a
pose set leaves (confidence, from depth agreement and silhouette; feature gain).

The policy around it (which objects move, when a pose is held, searched, refuted or
lost) is :class:`~pogs_bt.perception.tracking.tracker.Tracker`'s. Everything here is
written for a GPU step bound by kernel launches: the per-object pose math lives on the
host (:mod:`~pogs_bt.perception.tracking.pose_update`), the Gaussians are placed by two
constant matmuls, the loss and its gradient are written out (or two Triton kernels),
and an assessment waits for the device once. torch + numpy only.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from pogs_bt.geometry import exp_so3
from pogs_bt.perception.splat.model import Camera
from pogs_bt.perception.splat.rasterize import choose_backend, rasterize, rasterize_placements
from pogs_bt.perception.tracking.config import TrackerConfig
from pogs_bt.perception.tracking.observation import Observation
from pogs_bt.perception.tracking.pose_update import (
    HostAdam,
    ObjectMotion,
    PoseFrame,
    ScanPoses,
    object_motion,
)
from pogs_bt.perception.tracking.render_loss import (
    LossWeights,
    composite,
    composite_loss,
    composite_loss_autograd,
)
from pogs_bt.perception.tracking.se3 import right_matrix


class PoseFitter:
    """Renders, fits and judges poses of the tracked objects (``objects``: the scene
    model's, in the order their poses are given) against one observed frame at a time."""

    def __init__(self, model: Any, objects: list[Any], config: TrackerConfig):
        self.model = model
        self.cfg = config
        self.device = model.splat.device
        p = model.splat.params
        opac = torch.sigmoid(p["opacities"]).detach()
        idx, local = [], []
        for k, o in enumerate(objects):
            ids = torch.as_tensor(o.indices, device=self.device)
            if len(ids) > self.cfg.max_gaussians:
                ids = ids[opac[ids].topk(self.cfg.max_gaussians).indices]
            idx.append(ids)
            local.append(torch.full((len(ids),), k, device=self.device))
        self.idx = torch.cat(idx)
        self.local = torch.cat(local)
        self.G = len(objects)
        self.means0 = p["means"].detach()[self.idx]
        self.quats0 = F.normalize(p["quats"].detach()[self.idx], dim=-1)
        self.scales = torch.exp(p["scales"].detach()[self.idx])
        self.opac = opac[self.idx]
        self.feats = p["features"].detach()[self.idx] if "features" in p else None
        self.onehot = F.one_hot(self.local, self.G).to(self.means0.dtype)
        # per-Gaussian values rendered every step: features, then one weight per object
        self._values = (
            self.onehot if self.feats is None else torch.cat([self.feats, self.onehot], -1)
        )
        self.T0 = [o.T_world_obj.copy() for o in objects]
        self._scan = ScanPoses.of(self.T0)
        # constants made once, that place every Gaussian with its object's motion in one
        # matmul each for means and rotations (see _gaussians_eager): row n of
        # _place_means holds Gaussian n's homogeneous scan position in its object's
        # 4 columns (N, 4G); rows 4n..4n+3 of _place_quats the matrix q -> q * quats0[n]
        # in its object's 4 columns (4N, 4G)
        N = len(self.idx)
        means0_h = torch.cat([self.means0, torch.ones_like(self.means0[:, :1])], dim=1)
        self._place_means = (self.onehot[:, :, None] * means0_h[:, None, :]).reshape(N, 4 * self.G)
        times_scan_quat = right_matrix(self.quats0)  # (N, 4, 4)
        self._place_quats = (
            times_scan_quat[:, :, None, :] * self.onehot[:, None, :, None]
        ).reshape(4 * N, 4 * self.G)
        self._means0_np = self.means0.cpu().numpy()
        self._local_np = self.local.cpu().numpy()
        self._feats_np = None if self.feats is None else self.feats.cpu().numpy()
        self._bg_last: tuple[Observation, tuple] | None = None
        self._host_last: tuple[Observation, dict[str, Any]] | None = None
        self.background = model.splat.group_ids < 0
        self._bg_cache: dict[bytes, tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = {}
        self.backend = (
            choose_backend(self.device) if self.cfg.backend == "auto" else self.cfg.backend
        )
        self._n_features = 0 if self.feats is None else int(self.feats.shape[1])
        self._loss_weights = LossWeights(
            self.cfg.feature_weight, self.cfg.depth_weight, self.cfg.depth_scale
        )
        self._gaussians_at = self._gaussians_eager
        self._composite = composite
        self._loss_terms = composite_loss  # its gradient written out
        self.loss_kind = "written out"
        if self.cfg.fused_loss and self.device.type == "cuda" and not self.cfg.compile:
            try:
                from pogs_bt.perception.tracking.render_loss_fused import fused_composite_loss
            except ImportError:  # no Triton: the torch version
                pass
            else:
                self._loss_terms = fused_composite_loss
                self.loss_kind = "fused (Triton)"
        if self.cfg.compile and self.device.type == "cuda":
            self.loss_kind = f"autograd, torch.compile {self.cfg.compile_mode}"
            mode = self.cfg.compile_mode
            self._gaussians_at = torch.compile(self._gaussians_eager, dynamic=False, mode=mode)
            self._composite = torch.compile(composite, dynamic=False, mode=mode)
            # autograd's version: inductor fuses forward and backward itself
            self._loss_terms = torch.compile(composite_loss_autograd, dynamic=False, mode=mode)

    def _background(self, cam: Camera) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        key = cam.viewmat.cpu().numpy().tobytes() + bytes(str((cam.width, cam.height)), "ascii")
        if key not in self._bg_cache:
            if len(self._bg_cache) > 8:
                self._bg_cache.clear()
            with torch.no_grad():
                out = self.model.splat.render(
                    [cam],
                    backend=self.backend,
                    with_rgb=False,
                    with_features=True,
                    mask=self.background,
                )
                feats = out.features[0] if out.features is not None else None
                self._bg_cache[key] = (feats, out.depth_acc[0, ..., 0], out.alpha[0, ..., 0])
        return self._bg_cache[key]

    # --- rendering ----------------------------------------------------------------------
    def _pose_frame(self, poses: list[np.ndarray]) -> PoseFrame:
        """On the host: the per-object math is a few numbers (G objects), and each op on
        a GPU would cost a kernel launch both ways, as much as one over the whole image."""
        return self._scan.frame(poses)

    def _packed(self, motions: list[ObjectMotion]) -> tuple[np.ndarray, np.ndarray]:
        """B motions as :meth:`_gaussians_eager` takes them, on the host: ``[R | t]``
        transposed per object (B, 4G, 3) and the quaternions (B, 4G, 1)."""
        B, G = len(motions), self.G
        Rt = np.stack([np.concatenate([m.R, m.t[..., None]], axis=2) for m in motions])
        RtT = Rt.transpose(0, 1, 3, 2).reshape(B, 4 * G, 3)
        return RtT, np.stack([m.q for m in motions]).reshape(B, 4 * G, 1)

    def _on_device(self, a: np.ndarray, grad: bool = False) -> torch.Tensor:
        x = torch.from_numpy(np.ascontiguousarray(a)).to(self.device, self.means0.dtype)
        return x.requires_grad_() if grad else x

    def _placement(
        self, motion: ObjectMotion, grad: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One motion on the device (4G, 3) and (4G, 1); leaves that collect the loss'
        gradient with ``grad``."""
        RtT, q = self._packed([motion])
        return self._on_device(RtT[0], grad), self._on_device(q[0], grad)

    def _placements(self, motions: list[ObjectMotion]) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`_placement` of B motions, stacked: (B, 4G, 3) and (B, 4G, 1)."""
        RtT, q = self._packed(motions)
        return self._on_device(RtT), self._on_device(q)

    @staticmethod
    def _placement_grad(
        placement: tuple[torch.Tensor, torch.Tensor],
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The loss' gradient in R (G, 3, 3), t (G, 3) and q (G, 4), off the device."""
        g_RtT = placement[0].grad.cpu().numpy().astype(float)
        g_q = placement[1].grad.cpu().numpy().astype(float)
        G = len(g_q) // 4
        g_Rt = g_RtT.reshape(G, 4, 3).transpose(0, 2, 1)
        return g_Rt[:, :, :3], g_Rt[:, :, 3], g_q.reshape(G, 4)

    def _background_of(self, obs: Observation) -> tuple:
        if self._bg_last is None or self._bg_last[0] is not obs:
            self._bg_last = (obs, self._background(obs.camera))
        return self._bg_last[1]

    def _raster(
        self,
        obs: Observation,
        placement: tuple[torch.Tensor, torch.Tensor],
    ) -> tuple[torch.Tensor | None, torch.Tensor, torch.Tensor]:
        """What the loss needs of the objects alone, moved by ``placement``
        (:meth:`_placement`): blended features (H, W, F; None without), alpha and
        blend-weighted depth sum (H, W). No per-object weights: without them gsplat
        blends F + 1 channels (17 with 16 features, a count it has kernels for) instead
        of padding F + G + 1 to 32 (the assessment's render, :meth:`render_sets`,
        carries them).

        Written for few tensor ops on the device (each costs a kernel launch forward and
        backward, which on a GPU outweighs the arithmetic): the per-object motion is made
        on the host (:mod:`~pogs_bt.perception.tracking.pose_update`) and reaches the
        Gaussians through two constant matmuls.
        """
        means, quats = self._gaussians_at(*placement)
        cam = obs.camera
        out = rasterize(
            means,
            quats,
            self.scales,
            self.opac,
            cam.viewmat[None],
            cam.K[None],
            cam.width,
            cam.height,
            features=self.feats,
            backend=self.backend,
            layer=self.cfg.layer,
            expected_depth=False,
        )
        # squeeze, not [0]: a view both ways, where indexing costs a kernel backward
        acc = out.features.squeeze(0) if out.features is not None else None
        return acc, out.alpha.squeeze(0).squeeze(-1), out.depth_acc.squeeze(0).squeeze(-1)

    def render(self, obs: Observation, poses: list[np.ndarray]) -> dict[str, torch.Tensor]:
        """The objects at ``poses`` composited over the static background: alpha, depth,
        alpha of all (H, W), each object's weight (H, W, G) and, with features, the
        features and the background's (H, W, F)."""
        return {
            k: v if k == "bg_features" else v[0] for k, v in self.render_sets(obs, [poses]).items()
        }

    def render_sets(
        self, obs: Observation, pose_sets: list[list[np.ndarray]]
    ) -> dict[str, torch.Tensor]:
        """:meth:`render` of B pose sets at once, as one batch (each value with a
        leading B; the background's features (H, W, F) shared): one rasteriser call and
        one set of composite ops, where each op is a kernel launch on a GPU."""
        zero = np.zeros((self.G, 3))
        motions = [object_motion(self._pose_frame(p), zero, zero) for p in pose_sets]
        means, quats = self._gaussians_at(*self._placements(motions))
        cam = obs.camera
        acc, alpha_o, depth_acc = rasterize_placements(
            means,
            quats,
            self.scales,
            self.opac,
            cam.viewmat,
            cam.K,
            cam.width,
            cam.height,
            self._values,
            backend=self.backend,
            layer=self.cfg.layer,
        )
        bg_f, bg_dacc, bg_a = self._background_of(obs)
        alpha, depth, a_all, features = self._composite(
            acc, alpha_o, depth_acc, bg_f, bg_dacc, bg_a, self._n_features
        )
        res = {
            "alpha": alpha,
            "weights": acc[..., -self.G :],
            "depth": depth,
            "alpha_all": a_all,
        }
        if features is not None:
            res["features"] = features
            res["bg_features"] = bg_f
        return res

    def _gaussians_eager(
        self, RtT: torch.Tensor, q: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Every object Gaussian's mean and rotation under its object's motion (see
        :meth:`_placement`): pure tensor math between the pose updates and the
        rasteriser (compiled where asked), one matmul each with a constant that carries
        each Gaussian's scan value in its object's columns (no gather or slicing, which
        cost kernels backward)."""
        means = self._place_means @ RtT  # (N, 3), or (B, N, 3) for (B, 4G, 3)
        quats = self._place_quats @ q
        return means, quats.view(*quats.shape[:-2], -1, 4)

    def _loss(
        self, obs: Observation, acc: torch.Tensor, alpha: torch.Tensor, depth_acc: torch.Tensor
    ) -> torch.Tensor:
        """The fit of a render (:meth:`_raster`) to the frame: see
        :mod:`~pogs_bt.perception.tracking.render_loss`. Masked sums, no branching on
        tensor values: nothing here waits for the GPU."""
        return self._loss_terms(
            acc,
            alpha,
            depth_acc,
            self._background_of(obs),
            obs.features,
            obs.depth,
            obs.valid,
            self._n_features,
            self._loss_weights,
        )

    # --- optimisation -------------------------------------------------------------------
    def optimise(
        self,
        obs: Observation,
        poses: list[np.ndarray],
        moving: list[int],
        iterations: int,
        standing: tuple[int, ...] = (),
    ) -> tuple[list[np.ndarray], float]:
        """Adam on each moving object's pose update (rotation vector and translation in
        the object's frame) from ``poses``; the others are held. Objects in ``standing``
        only turn about their scanned up axis (their tilt is kept)."""
        c = self.cfg
        # the pose updates, their gradient's last steps and Adam live on the host in
        # numpy (see pose_update); the device gets two small tensors an iteration
        G = self.G
        x = np.zeros((G, 6))  # per object: w (rotation vector), v (translation)
        gamma = c.lr_decay ** (1.0 / max(iterations - 1, 1))
        adam = HostAdam(x.shape, np.repeat([c.lr_rot, c.lr_trans], 3), gamma)
        keep = np.zeros((G, 1))
        keep[moving] = 1.0
        loss = torch.zeros(())
        frame = self._pose_frame(poses)
        up = {g: poses[g][:3, :3].T @ self.T0[g][:3, 2] for g in standing}
        for _ in range(iterations):
            motion = object_motion(frame, x[:, :3], x[:, 3:])
            placement = self._placement(motion, grad=True)
            loss = self._loss(obs, *self._raster(obs, placement))
            if not loss.requires_grad:  # nothing of the moving objects is in view
                break
            loss.backward()
            adam.step(x, motion.backward(*self._placement_grad(placement)) * keep)
            for g, u in up.items():  # a turn about up alone keeps the tilt
                x[g, :3] = (x[g, :3] @ u) * u
        out = []
        for g, P in enumerate(poses):
            if g not in moving:
                out.append(P)
                continue
            D = np.eye(4)
            D[:3, :3] = exp_so3(x[g, :3])
            D[:3, 3] = x[g, 3:]
            out.append(P @ D)
        return out, float(loss.item())

    # --- evidence -----------------------------------------------------------------------
    def assess(self, obs: Observation, poses: list[np.ndarray]) -> list[dict[str, float]]:
        """Per object: visible fraction, depth agreement, silhouette IoU, feature gain.

        * ``visible``: the fraction of the object's Gaussians that project into the image;
        * ``depth``: of its rendered pixels with stereo depth, the fraction within
          ``depth_tolerance`` of the rendered depth (an occluder or an empty spot fails);
        * ``silhouette``: IoU of its rendered pixels and the observed points above the
          table that no other object claims, within its box;
        * ``features``: how much better the object explains its pixels' features than
          the background would (1: perfectly, 0: no better).

        confidence = sqrt(depth x silhouette), scaled down when less than half is in view.
        The feature gain stays out of it (a half-turned object explains its features
        nearly as well, and the gain differs by view) but can refute a pose outright:
        see :meth:`Tracker.unlike` (0.45-0.70 at true poses with the colour_texture encoder, 0.00
        at a look-alike place; the earlier colour_gradient gave 0.00-0.28 at true poses).
        """
        return self.assess_sets(obs, [poses])[0]

    @torch.no_grad()
    def assess_sets(
        self, obs: Observation, pose_sets: list[list[np.ndarray]]
    ) -> list[list[dict[str, float]]]:
        """:meth:`assess` of B pose sets of one frame at once (one batched render and
        one set of ops: a step judges its fit and the last poses, see Tracker.hold_still)."""
        c = self.cfg
        r = self.render_sets(obs, pose_sets)
        own = r["weights"] > 0.5  # (B, H, W, G)
        if obs.valid is not None:  # the robot's pixels say nothing about any object
            own = own & obs.valid[..., None]
        n = own.sum((1, 2))  # (B, G)
        has_depth = obs.depth > 0
        close = ((r["depth"] - obs.depth).abs() < c.depth_tolerance) & has_depth
        d_ok = (own & close[..., None]).sum((1, 2)) / (own & has_depth[..., None]).sum(
            (1, 2)
        ).clamp(min=1)
        # silhouette IoU within each object's padded box; foreground no other object claims
        box = self._span(own.any(2))[:, :, None, :] & self._span(own.any(1))[:, None, :, :]
        others = (own.sum(-1, keepdim=True) - own.int()) > 0
        fg = obs.above_table[..., None] & ~others
        sil = (own & fg & box).sum((1, 2)) / ((own | fg) & box).sum((1, 2)).clamp(min=1)
        feat = torch.ones_like(d_ok)
        if "features" in r and r.get("bg_features") is not None:
            ownf = own.to(r["features"].dtype)
            e_obj = ((r["features"] - obs.features).norm(dim=-1)[..., None] * ownf).sum((1, 2))
            e_bg = ((r["bg_features"] - obs.features).norm(dim=-1)[..., None] * ownf).sum((1, 2))
            feat = (1 - e_obj / e_bg.clamp(min=1e-6)).clamp(0, 1)
        stats = torch.stack([n.to(d_ok.dtype), d_ok, sil.to(d_ok.dtype), feat.to(d_ok.dtype)])
        stats = stats.cpu().numpy()  # (4, B, G): the one wait for the GPU per assessment
        return [
            self._evidence(stats[:, b], self.visible_fraction(obs, poses))
            for b, poses in enumerate(pose_sets)
        ]

    def _evidence(self, stats: np.ndarray, vis: list[float]) -> list[dict[str, float]]:
        """Per object, from its (4, G) stats (pixels, depth, silhouette, features) and
        visible fraction: the evidence and its confidence (see :meth:`assess`)."""
        out = []
        for g in range(self.G):
            pixels, depth_ok, silhouette, features = (float(x) for x in stats[:, g])
            ev = {"visible": vis[g], "pixels": pixels}
            if pixels < 6:
                out.append(
                    {**ev, "depth": 0.0, "silhouette": 0.0, "features": 0.0, "confidence": 0.0}
                )
                continue
            gate = min(1.0, vis[g] / 0.5)
            conf = gate * math.sqrt(depth_ok * silhouette)
            out.append(
                {
                    **ev,
                    "depth": depth_ok,
                    "silhouette": silhouette,
                    "features": features,
                    "confidence": conf,
                }
            )
        return out

    @staticmethod
    def _span(along: torch.Tensor, pad: int = 3) -> torch.Tensor:
        """(B, L, G) bool 'object present at this row/column' -> its [first, last] span,
        widened by ``pad`` on both sides."""
        f = along.float()
        inside = (f.cumsum(1) > 0) & (f.flip(1).cumsum(1).flip(1) > 0)
        grown = F.max_pool1d(inside.transpose(1, 2).float(), 2 * pad + 1, 1, pad)
        return grown.transpose(1, 2) > 0

    def _host(self, obs: Observation) -> dict[str, Any]:
        """The observation's camera, depth, features and valid mask as numpy, copied off
        the device once per observation (a search scores dozens of hypotheses on it)."""
        if self._host_last is None or self._host_last[0] is not obs:
            cam = obs.camera
            self._host_last = (
                obs,
                {
                    "K": cam.K.cpu().numpy(),
                    "Tcw": cam.viewmat.cpu().numpy(),
                    "depth": obs.depth.cpu().numpy(),
                    "features": None if obs.features is None else obs.features.cpu().numpy(),
                    "valid": None if obs.valid is None else obs.valid.cpu().numpy(),
                },
            )
        return self._host_last[1]

    def project(
        self, obs: Observation, g: int, T: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Object g's Gaussian means at pose T in the tracking image: camera depth, pixel
        column and row (int), and which land in the image in front of the camera."""
        h = self._host(obs)
        K, Tcw, cam = h["K"], h["Tcw"], obs.camera
        Tg = T @ np.linalg.inv(self.T0[g])
        pts = self._means0_np[self._local_np == g]
        pc = (pts @ Tg[:3, :3].T + Tg[:3, 3]) @ Tcw[:3, :3].T + Tcw[:3, 3]
        z = pc[:, 2]
        ok = z > 0.05
        u = np.floor(K[0, 0] * pc[:, 0] / np.where(ok, z, 1) + K[0, 2]).astype(int)
        v = np.floor(K[1, 1] * pc[:, 1] / np.where(ok, z, 1) + K[1, 2]).astype(int)
        ok &= (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
        return z, u, v, ok

    def visible_fraction(self, obs: Observation, poses: list[np.ndarray]) -> list[float]:
        valid = self._host(obs)["valid"]
        res = []
        for g, P in enumerate(poses):
            _z, u, v, ok = self.project(obs, g, P)
            if valid is not None:  # behind the robot is out of sight too
                ok[ok] = valid[v[ok], u[ok]]
            res.append(float(ok.mean()) if len(ok) else 0.0)
        return res

    def score(self, obs: Observation, g: int, T: np.ndarray) -> float:
        """Cheap: project the object's Gaussians; reward those landing on observed surface
        with matching features, punish those in front of it (they would be seen)."""
        z, u, v, ok = self.project(obs, g, T)
        if not ok.any():
            return -1.0
        host = self._host(obs)
        d = host["depth"][v[ok], u[ok]]
        zz = z[ok]
        known = d > 0
        agree = known & (np.abs(zz - d) < self.cfg.depth_tolerance)
        front = known & (zz < d - 2 * self.cfg.depth_tolerance)
        sim = np.ones(int(ok.sum()))
        if self.feats is not None:
            f_g = self._feats_np[self._local_np == g][ok]
            f_o = host["features"][v[ok], u[ok]]
            e = np.linalg.norm(f_g - f_o, axis=1)
            sim = np.exp(-((e / (np.median(np.linalg.norm(f_o, axis=1)) + 1e-6)) ** 2))
        return float((agree * sim).sum() - 0.5 * front.sum()) / len(z)

    def best_shift(self, obs: Observation, g: int, T: np.ndarray) -> tuple[float, np.ndarray]:
        """The best xy shift of object g's hypothesis T (within ``relocalize_shift``) by
        :meth:`score`, with its score: the score counts projected Gaussians landing on the
        observed surface, and a few centimetres off, the right yaw scores below wrong ones
        that happen to overlap."""
        c = self.cfg
        n = round(c.relocalize_shift / c.relocalize_shift_step)
        steps = np.arange(-n, n + 1) * c.relocalize_shift_step
        best = (-math.inf, T)
        for dx in steps:
            for dy in steps:
                moved = T.copy()
                moved[0, 3] += dx
                moved[1, 3] += dy
                score = self.score(obs, g, moved)
                if score > best[0]:
                    best = (score, moved)
        return best
