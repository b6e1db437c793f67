"""CPU rendering of the tabletop with open3d ray casting: RGB, depth, instance ids.

One ``RaycastingScene`` is built per world state (objects, arm and gripper as they
are at that instant) and shared by every camera and both images of a stereo pair.
Colour: solid-noise textures in each object's frame (or the mesh's UV texture),
an image on up-facing faces (the ArUco marker), a wood-like table texture, and
Lambertian shading with ambient light. Sensor effects (noise, exposure) are
applied per image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
import open3d.core as o3c

from pogs_bt.perception.cameras import Intrinsics
from pogs_bt.sim.meshes import Mesh

NO_HIT = -1
TABLE_ID = 0
ROBOT_ID = -2


def _noise_volume(seed: int, n: int = 64) -> np.ndarray:
    """A periodic 3D noise volume in [0, 1] (value noise, lightly smoothed)."""
    rng = np.random.default_rng(seed)
    vol = rng.random((n, n, n)).astype(np.float32)
    # one pass of periodic box smoothing makes blobs a few cells wide
    for axis in range(3):
        vol = (vol + np.roll(vol, 1, axis) + np.roll(vol, -1, axis)) / 3.0
    vol -= vol.min()
    vol /= vol.max()
    return vol


def _wood_texture(seed: int, n: int = 512) -> np.ndarray:
    rng = np.random.default_rng(seed + 1)
    y = np.linspace(0, 1, n)[:, None]
    x = np.linspace(0, 1, n)[None, :]
    grain = 0.5 + 0.5 * np.sin(2 * np.pi * (18 * y + 0.6 * np.sin(2 * np.pi * 3 * x)))
    speckle = rng.random((n, n))
    tex = 0.65 + 0.2 * grain + 0.15 * speckle
    return tex.astype(np.float32)


@dataclass
class RenderOutput:
    rgb: np.ndarray  # HxWx3 float [0, 1] (before sensor effects)
    depth: np.ndarray  # HxW float32 z-depth, m; 0 where nothing was hit
    instance: np.ndarray  # HxW int32: -1 nothing, 0 table, k object instance id, -2 robot


class Geometry:
    """Triangles of the world at one instant, with what each geometry id is."""

    def __init__(self) -> None:
        self.scene = o3d.t.geometry.RaycastingScene()
        self.kinds: list[
            tuple[int, Mesh | None, np.ndarray]
        ] = []  # (instance id, mesh, T_world_mesh)
        self.boxes: list[tuple[np.ndarray, np.ndarray]] = []  # world AABB of each mesh
        self.table: tuple[float, float, float, float, float] | None = None  # z, x0, y0, x1, y1

    def add(
        self,
        vertices_world: np.ndarray,
        faces: np.ndarray,
        instance: int,
        mesh: Mesh | None = None,
        T: np.ndarray | None = None,
    ) -> None:
        v = np.ascontiguousarray(vertices_world, np.float32)
        gid = self.scene.add_triangles(
            o3c.Tensor(v), o3c.Tensor(np.ascontiguousarray(faces, np.uint32))
        )
        assert gid == len(self.kinds)
        self.kinds.append((instance, mesh, np.eye(4) if T is None else T))
        self.boxes.append((v.min(axis=0), v.max(axis=0)))

    def set_table(self, z: float, bounds: tuple[float, float, float, float]) -> None:
        """The table top: a rectangle intersected analytically (it need not be in the BVH)."""
        self.table = (z, *bounds)

    def screen_mask(self, K: Intrinsics, T_world_camera: np.ndarray) -> np.ndarray:
        """Pixels whose rays may hit a mesh: the union of the meshes' projected boxes."""
        mask = np.zeros((K.height, K.width), bool)
        R, t = T_world_camera[:3, :3], T_world_camera[:3, 3]
        for lo, hi in self.boxes:
            corners = np.array(
                [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
            )
            cam = (corners - t) @ R
            if np.any(cam[:, 2] <= 1e-3):
                if np.all(cam[:, 2] <= 1e-3):
                    continue  # wholly behind the camera
                mask[:] = True  # straddles the camera plane: test every pixel
                return mask
            u = K.fx * cam[:, 0] / cam[:, 2] + K.cx
            v = K.fy * cam[:, 1] / cam[:, 2] + K.cy
            u0, u1 = int(max(0, np.floor(u.min()) - 1)), int(min(K.width, np.ceil(u.max()) + 2))
            v0, v1 = int(max(0, np.floor(v.min()) - 1)), int(min(K.height, np.ceil(v.max()) + 2))
            if u0 < u1 and v0 < v1:
                mask[v0:v1, u0:u1] = True
        return mask

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> dict[str, np.ndarray]:
        rays = np.empty((len(directions), 6), np.float32)
        rays[:, :3] = origins
        rays[:, 3:] = directions
        return self.cast_packed(rays)

    def cast_packed(self, rays: np.ndarray) -> dict[str, np.ndarray]:
        """Cast (N, 6) float32 rays (origin, direction) without copying them."""
        ans = self.scene.cast_rays(o3c.Tensor.from_numpy(rays))
        return {k: v.numpy() for k, v in ans.items()}


class Renderer:
    """Renders geometry for a camera; stateless apart from the texture tables."""

    def __init__(
        self,
        seed: int = 0,
        ambient: float = 0.4,
        light_direction: tuple[float, float, float] = (0.3, 0.2, -1.0),
        table_colour=(0.78, 0.72, 0.62),
    ) -> None:
        self.noise = _noise_volume(seed)
        self.wood = _wood_texture(seed)
        self.ambient = ambient
        d = np.asarray(light_direction, float)
        self.light = d / np.linalg.norm(d)
        self.table_colour = np.asarray(table_colour, np.float32)
        self._rays: dict[Intrinsics, np.ndarray] = {}

    def camera_rays(self, K: Intrinsics) -> np.ndarray:
        """Ray directions in the camera frame with z = 1, so hit distance = z-depth."""
        if K not in self._rays:
            u, v = np.meshgrid(
                np.arange(K.width, dtype=np.float32), np.arange(K.height, dtype=np.float32)
            )
            d = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], axis=-1)
            self._rays[K] = np.ascontiguousarray(d.reshape(-1, 3), np.float32)
        return self._rays[K]

    def render(self, geometry: Geometry, K: Intrinsics, T_world_camera: np.ndarray) -> RenderOutput:
        d_cam = self.camera_rays(K)
        R = T_world_camera[:3, :3].astype(np.float32)
        t = T_world_camera[:3, 3].astype(np.float32)
        dirs = d_cam @ R.T
        n = len(dirs)
        best_t = np.full(n, np.inf, np.float32)
        best_g = np.full(n, -1, np.int64)  # -1: the table (when best_t is finite)
        normals_all: np.ndarray | None = None
        # 1. the table top, analytically
        if geometry.table is not None:
            z, x0, y0, x1, y1 = geometry.table
            with np.errstate(divide="ignore", invalid="ignore"):
                t_tab = (z - t[2]) / dirs[:, 2]
            ok = np.isfinite(t_tab) & (t_tab > 0)
            px = t[0] + dirs[:, 0] * t_tab
            py = t[1] + dirs[:, 1] * t_tab
            ok &= (px >= x0) & (px <= x1) & (py >= y0) & (py <= y1)
            best_t[ok] = t_tab[ok]
        # 2. meshes, only for pixels their projected boxes cover
        cand = (
            np.flatnonzero(geometry.screen_mask(K, T_world_camera).ravel())
            if geometry.kinds
            else np.zeros(0, np.int64)
        )
        prim_ids = prim_uvs = None
        if len(cand):
            rays = np.empty((len(cand), 6), np.float32)
            rays[:, :3] = t
            rays[:, 3:] = dirs[cand]
            ans = geometry.cast_packed(rays)
            th = ans["t_hit"]
            closer = np.isfinite(th) & (th < best_t[cand])
            idx = cand[closer]
            best_t[idx] = th[closer]
            best_g[idx] = ans["geometry_ids"][closer].astype(np.int64)
            normals_all = np.zeros((n, 3), np.float32)
            normals_all[idx] = ans["primitive_normals"][closer]
            prim_ids = np.zeros(n, np.int64)
            prim_uvs = np.zeros((n, 2), np.float32)
            prim_ids[idx] = ans["primitive_ids"][closer]
            prim_uvs[idx] = ans["primitive_uvs"][closer]
        hit_idx = np.flatnonzero(np.isfinite(best_t))
        depth = np.zeros(n, np.float32)
        depth[hit_idx] = best_t[hit_idx]
        instance = np.full(n, NO_HIT, np.int32)
        rgb = np.zeros((n, 3), np.float32)
        gid = best_g[hit_idx]
        d = dirs[hit_idx]
        points = t + d * best_t[hit_idx, None]
        if normals_all is None:
            normals = np.zeros((len(hit_idx), 3), np.float32)
        else:
            normals = normals_all[hit_idx]
        normals[gid < 0] = (0.0, 0.0, 1.0)
        facing = np.einsum("ij,ij->i", normals, d)
        normals *= np.where(facing > 0, -1.0, 1.0).astype(np.float32)[:, None]  # towards the camera
        shade = self.ambient + (1 - self.ambient) * np.clip(
            normals @ -self.light.astype(np.float32), 0, 1
        )
        order = np.argsort(gid, kind="stable")
        sorted_gid = gid[order]
        starts = (
            np.concatenate([[0], np.flatnonzero(sorted_gid[1:] != sorted_gid[:-1]) + 1])
            if len(order)
            else np.zeros(0, np.int64)
        )
        ids = sorted_gid[starts]
        bounds = [*starts[1:], len(order)]
        colour = np.empty((len(hit_idx), 3), np.float32)
        inst_hit = np.empty(len(hit_idx), np.int32)
        for g, lo, hi in zip(ids, starts, bounds, strict=True):
            rows = order[lo:hi]
            if g < 0:
                inst_hit[rows] = TABLE_ID
                colour[rows] = self._table_colour(points[rows])
                continue
            inst, mesh, T = geometry.kinds[int(g)]
            inst_hit[rows] = inst
            if mesh is not None:
                pix = hit_idx[rows]
                uv_hits = (prim_ids[pix], prim_uvs[pix]) if mesh.uv is not None else (None, None)
                colour[rows] = self._mesh_colour(mesh, T, points[rows], *uv_hits, normals[rows])
            else:
                colour[rows] = 0.3 + 0.25 * self._solid(points[rows], 0.005)[:, None]
        instance[hit_idx] = inst_hit
        rgb[hit_idx] = colour * shade[:, None]
        H, W = K.height, K.width
        return RenderOutput(rgb.reshape(H, W, 3), depth.reshape(H, W), instance.reshape(H, W))

    # --- colour -------------------------------------------------------------------------
    def _solid(self, p_local: np.ndarray, scale: float) -> np.ndarray:
        n = self.noise.shape[0]
        fine = np.floor(p_local / scale).astype(np.int64) % n
        coarse = (np.floor(p_local / (scale * 4.3)).astype(np.int64) + 17) % n
        return (
            0.6 * self.noise[fine[:, 0], fine[:, 1], fine[:, 2]]
            + 0.4 * self.noise[coarse[:, 0], coarse[:, 1], coarse[:, 2]]
        )

    def _table_colour(self, p: np.ndarray) -> np.ndarray:
        n = self.wood.shape[0]  # a power of two: wrap with a mask
        ix = (p[:, 0] * 500.0).astype(np.int32) & (n - 1)  # 2 mm texels
        iy = (p[:, 1] * 500.0).astype(np.int32) & (n - 1)
        return self.table_colour[None, :] * self.wood.ravel()[iy * n + ix][:, None]

    def _mesh_colour(
        self,
        mesh: Mesh,
        T: np.ndarray,
        p: np.ndarray,
        prim: np.ndarray,
        bary: np.ndarray,
        normals_world: np.ndarray,
    ) -> np.ndarray:
        R, t = T[:3, :3].astype(np.float32), T[:3, 3].astype(np.float32)
        p_local = (p - t) @ R
        if mesh.uv is not None and mesh.image is not None:
            prim = prim.astype(np.int64)
            tri = mesh.faces[prim]
            uv = (
                (1 - bary[:, :1] - bary[:, 1:2]) * mesh.uv[tri[:, 0]]
                + bary[:, :1] * mesh.uv[tri[:, 1]]
                + bary[:, 1:2] * mesh.uv[tri[:, 2]]
            )
            h, w = mesh.image.shape[:2]
            px = np.clip((uv[:, 0] % 1.0) * (w - 1), 0, w - 1).astype(np.int64)
            py = np.clip((1 - uv[:, 1] % 1.0) * (h - 1), 0, h - 1).astype(np.int64)
            colour = mesh.image[py, px]
        else:
            noise = self._solid(p_local, mesh.texture_scale)
            c = 1 - mesh.texture_contrast + mesh.texture_contrast * 1.6 * noise
            colour = np.clip(np.asarray(mesh.colour, np.float32)[None, :] * c[:, None], 0, 1)
        if mesh.top_image is not None and mesh.top_extent is not None:
            n_local = normals_world @ R
            x0, y0, x1, y1 = mesh.top_extent
            on = (
                (n_local[:, 2] > 0.9)
                & (p_local[:, 0] >= x0)
                & (p_local[:, 0] <= x1)
                & (p_local[:, 1] >= y0)
                & (p_local[:, 1] <= y1)
            )
            if on.any():
                h, w = mesh.top_image.shape[:2]
                px = ((p_local[on, 0] - x0) / (x1 - x0) * (w - 1)).astype(np.int64)
                py = ((y1 - p_local[on, 1]) / (y1 - y0) * (h - 1)).astype(np.int64)
                colour[on] = mesh.top_image[py, px]
        return colour


class SensorModel:
    """Exposure gain and Gaussian read noise (std in 8-bit levels) -> uint8 RGB.

    Noise comes from a bank of pre-drawn normals read at a random offset per image:
    statistically the same per pixel, at a tenth of the cost of fresh draws.
    """

    def __init__(
        self, rng: np.random.Generator, noise_std: float, exposure: float, bank_size: int = 1 << 22
    ) -> None:
        self.rng, self.noise_std, self.exposure = rng, noise_std, exposure
        self.bank = (
            rng.standard_normal(bank_size, dtype=np.float32) * noise_std if noise_std > 0 else None
        )

    def apply(self, rgb: np.ndarray) -> np.ndarray:
        img = rgb * np.float32(self.exposure * 255.0)
        if self.bank is not None:
            n = img.size
            if n >= len(self.bank):
                img += self.rng.standard_normal(img.shape, dtype=np.float32) * self.noise_std
            else:
                start = int(self.rng.integers(0, len(self.bank) - n))
                img += self.bank[start : start + n].reshape(img.shape)
        return np.clip(img, 0, 255).astype(np.uint8)
