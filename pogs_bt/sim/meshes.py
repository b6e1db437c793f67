"""Meshes for the simulator: procedural built-in assets and user mesh files.

Built-in assets resemble the POGS experiments' objects. They are closed solids
built from a few generators (a star-shaped outline extruded with a height field,
tubes, boxes), irregular rather than boxes, sized like the real things, and
textured with a solid (3D) noise texture in the object's own frame so that the
texture moves with the object and stereo matching has something to match.

Frames: every asset is built in its *object frame*: origin at the centre of its
footprint on the support surface, z up, resting on z = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from pogs_bt.shapes import box, tube


@dataclass
class Mesh:
    """A triangle mesh with how to colour it.

    ``colour`` is the base RGB in [0, 1]; ``texture_scale`` the solid-noise cell size
    (m); ``uv``/``image`` a UV texture (per-vertex UVs) where the mesh file has one;
    ``top_image`` a picture mapped on the faces pointing up (the ArUco marker).
    """

    vertices: np.ndarray  # (V, 3) float
    faces: np.ndarray  # (F, 3) int
    colour: tuple[float, float, float] = (0.6, 0.6, 0.6)
    texture_scale: float = 0.004
    texture_contrast: float = 0.45
    uv: np.ndarray | None = None
    image: np.ndarray | None = None  # HxWx3 float [0, 1]
    top_image: np.ndarray | None = None
    top_extent: tuple[float, float, float, float] | None = (
        None  # x0, y0, x1, y1 in the object frame
    )
    parts: list[str] = field(default_factory=list)

    def transformed(self, T: np.ndarray) -> np.ndarray:
        return self.vertices @ T[:3, :3].T + T[:3, 3]

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def scaled(self, s: float) -> Mesh:
        m = Mesh(
            self.vertices * s,
            self.faces,
            self.colour,
            self.texture_scale * s,
            self.texture_contrast,
            self.uv,
            self.image,
            self.top_image,
            None if self.top_extent is None else tuple(v * s for v in self.top_extent),
            list(self.parts),
        )
        return m


def merge(*meshes: Mesh, colour: tuple[float, float, float] | None = None) -> Mesh:
    """Several closed parts as one mesh (parts may overlap; each stays closed)."""
    verts, faces, offset = [], [], 0
    for m in meshes:
        verts.append(m.vertices)
        faces.append(m.faces + offset)
        offset += len(m.vertices)
    first = meshes[0]
    return Mesh(
        np.concatenate(verts),
        np.concatenate(faces),
        colour or first.colour,
        first.texture_scale,
        first.texture_contrast,
    )


# --- generators -------------------------------------------------------------------------


def radial_solid(
    outline: np.ndarray,
    height,
    rings: int = 6,
    z0: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """A closed solid over a star-shaped outline: flat bottom at z0, top z = height(θ, ρ).

    ``outline`` is (N, 2) points around the origin, counter-clockwise; ρ in [0, 1] runs
    from the centre to the outline.
    """
    n = len(outline)
    theta = np.arctan2(outline[:, 1], outline[:, 0])
    rhos = np.linspace(0.0, 1.0, rings + 1)[1:]
    hfun = height if callable(height) else (lambda th, rho: np.full_like(th, float(height)))
    verts = [[0.0, 0.0, z0 + float(hfun(np.array([0.0]), np.array([0.0]))[0])]]  # top centre
    for rho in rhos:
        xy = outline * rho
        z = z0 + hfun(theta, np.full(n, rho))
        verts.extend(np.column_stack([xy, z]).tolist())
    bottom_ring_start = len(verts)
    verts.extend(np.column_stack([outline, np.full(n, z0)]).tolist())
    verts.append([0.0, 0.0, z0])  # bottom centre
    bottom_centre = len(verts) - 1
    faces = []
    ring = lambda k, i: 1 + k * n + (i % n)  # noqa: E731
    for i in range(n):
        faces.append([0, ring(0, i), ring(0, i + 1)])
    for k in range(rings - 1):
        for i in range(n):
            a, b, c, d = ring(k, i), ring(k, i + 1), ring(k + 1, i + 1), ring(k + 1, i)
            faces += [[a, d, c], [a, c, b]]
    top_outer = rings - 1
    for i in range(n):
        a, b = ring(top_outer, i), ring(top_outer, i + 1)
        c, d = bottom_ring_start + (i + 1) % n, bottom_ring_start + i
        faces += [[a, d, c], [a, c, b]]
    for i in range(n):
        faces.append([bottom_centre, bottom_ring_start + (i + 1) % n, bottom_ring_start + i])
    return np.asarray(verts, float), np.asarray(faces, np.int64)


def _mesh(parts: list[tuple[np.ndarray, np.ndarray]], colour, scale=0.004, contrast=0.45) -> Mesh:
    verts, faces, off = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces.append(f + off)
        off += len(v)
    return Mesh(
        np.concatenate(verts), np.concatenate(faces).astype(np.int64), colour, scale, contrast
    )


def _outline(fn, n: int = 96) -> np.ndarray:
    th = np.linspace(0, 2 * math.pi, n, endpoint=False)
    r = fn(th)
    return np.column_stack([r * np.cos(th), r * np.sin(th)])


# --- the built-in assets ----------------------------------------------------------------


def jigsaw() -> Mesh:
    """A jigsaw (the power tool): a 21 x 7.5 cm base shoe, motor housing, D-handle, blade."""
    plate = box((0.21, 0.075, 0.012), (0.0, 0.0, 0.006))

    def r(th: np.ndarray) -> np.ndarray:
        c, s = np.cos(th), np.sin(th)
        return 1.0 / np.sqrt((c / 0.095) ** 2 + (s / 0.034) ** 2)

    housing = radial_solid(
        _outline(r, 96), lambda th, rho: 0.075 - 0.02 * rho**3, rings=4, z0=0.012
    )
    arc = np.array(
        [
            [x, 0.0, 0.085 + 0.05 * math.sin(math.pi * (x + 0.085) / 0.15)]
            for x in np.linspace(-0.085, 0.065, 16)
        ]
    )
    arc[0, 2] = arc[-1, 2] = 0.07  # both ends dive into the housing
    handle = tube(arc, 0.015, 14)
    blade = box((0.004, 0.006, 0.03), (0.11, 0.0, 0.027))
    return _mesh([plate, housing, handle, blade], (0.15, 0.45, 0.75), 0.004)


def clothes_iron() -> Mesh:
    """A clothes iron: a pointed soleplate body (27 x 12 cm) and a looped handle."""

    def r(th: np.ndarray) -> np.ndarray:
        # teardrop: pointed towards +x
        return 0.07 + 0.065 * np.cos(th) ** 3 * (np.cos(th) > 0) + 0.01 * np.cos(2 * th)

    body = radial_solid(
        _outline(r, 120), lambda th, rho: 0.075 - 0.035 * rho**2 + 0.008 * np.cos(th), rings=6
    )
    arc = np.array(
        [
            [x, 0.0, 0.075 + 0.065 * math.sin(math.pi * (x + 0.06) / 0.16)]
            for x in np.linspace(-0.06, 0.10, 14)
        ]
    )
    handle = tube(arc, 0.016, 14)
    return _mesh([body, handle], (0.25, 0.35, 0.8), 0.004)


def shoe() -> Mesh:
    """A sneaker: foot outline 28 x 10 cm (7 cm wide at the heel), higher at the heel."""

    def r(th: np.ndarray) -> np.ndarray:
        c, s = np.cos(th), np.sin(th)
        return 1.0 / np.sqrt((c / (0.14 - 0.01 * c)) ** 2 + (s / (0.045 + 0.009 * c)) ** 2)

    def h(th: np.ndarray, rho: np.ndarray) -> np.ndarray:
        heel = 0.5 * (1 - np.cos(th))  # 1 at the heel (-x), 0 at the toe
        return 0.035 + 0.06 * heel * (1 - 0.5 * rho**4) - 0.015 * rho**3

    return _mesh([radial_solid(_outline(r, 120), h, rings=6)], (0.8, 0.15, 0.15), 0.004)


def drill() -> Mesh:
    """A cordless drill: motor body along +x, a chuck, a pistol grip and a battery block."""
    body = tube(
        np.array([[-0.09, 0, 0.19], [-0.03, 0, 0.195], [0.05, 0, 0.19]]), [0.035, 0.037, 0.032], 18
    )
    chuck = tube(np.array([[0.05, 0, 0.19], [0.09, 0, 0.19]]), [0.018, 0.012], 14)
    bit = tube(np.array([[0.09, 0, 0.19], [0.14, 0, 0.19]]), 0.004, 8)
    grip = tube(np.array([[-0.04, 0, 0.17], [-0.05, 0, 0.11], [-0.055, 0, 0.06]]), 0.022, 14)
    battery = box((0.11, 0.075, 0.06), (-0.05, 0.0, 0.03))
    return _mesh([body, chuck, bit, grip, battery], (0.9, 0.75, 0.1), 0.004)


def shelf() -> Mesh:
    """A small shelf: a 30 x 24 cm top at 12 cm on four legs."""
    parts = [box((0.30, 0.24, 0.02), (0, 0, 0.11))]
    for sx in (-1, 1):
        for sy in (-1, 1):
            parts.append(box((0.025, 0.025, 0.10), (sx * 0.13, sy * 0.10, 0.05)))
    return _mesh(parts, (0.55, 0.4, 0.25), 0.005)


def shoebox() -> Mesh:
    """An open shoe box / rack tray: 34 x 22 cm outside, 10 cm walls, 1 cm bottom."""
    L, W, H, t = 0.34, 0.22, 0.10, 0.01
    parts = [
        box((L, W, t), (0, 0, t / 2)),
        box((L, t, H), (0, W / 2 - t / 2, H / 2)),
        box((L, t, H), (0, -W / 2 + t / 2, H / 2)),
        box((t, W, H), (L / 2 - t / 2, 0, H / 2)),
        box((t, W, H), (-L / 2 + t / 2, 0, H / 2)),
    ]
    return _mesh(parts, (0.75, 0.65, 0.5), 0.005)


def aruco_platform(marker_id: int = 7, marker_size: float = 0.08) -> Mesh:
    """A wooden platform (16 x 16 x 3 cm) carrying an ArUco marker (DICT_4X4_50) on top."""
    m = _mesh([box((0.16, 0.16, 0.03), (0, 0, 0.015))], (0.7, 0.55, 0.35), 0.005)
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    img = cv2.aruco.generateImageMarker(dictionary, marker_id, 200, borderBits=1)
    img = cv2.copyMakeBorder(img, 20, 20, 20, 20, cv2.BORDER_CONSTANT, value=255)
    m.top_image = np.repeat(img[:, :, None], 3, axis=2).astype(np.float32) / 255.0
    half = marker_size / 2 * (240 / 200)  # the white quiet zone around the marker
    m.top_extent = (-half, -half, half, half)
    return m


BUILTIN_ASSETS = {
    "jigsaw": jigsaw,
    "clothes_iron": clothes_iron,
    "shoe": shoe,
    "drill": drill,
    "shelf": shelf,
    "shoebox": shoebox,
    "shoerack": shoebox,
    "aruco_platform": aruco_platform,
}


def load_mesh_file(path: Path, colour: tuple[float, float, float] = (0.6, 0.6, 0.6)) -> Mesh:
    """OBJ/PLY/GLB/STL through trimesh; UV textures are kept, vertex colours otherwise ignored.

    The mesh is moved so its footprint centre is at the origin, resting on z = 0.
    """
    import trimesh

    loaded = trimesh.load(str(path), force="mesh", process=False)
    verts = np.asarray(loaded.vertices, float)
    faces = np.asarray(loaded.faces, np.int64)
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    verts = verts - [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]]
    mesh = Mesh(verts, faces, colour)
    visual = getattr(loaded, "visual", None)
    uv = getattr(visual, "uv", None)
    material = getattr(visual, "material", None)
    image = getattr(material, "image", None) if material is not None else None
    if image is None and material is not None:
        image = getattr(material, "baseColorTexture", None)
    if uv is not None and image is not None:
        mesh.uv = np.asarray(uv, float)
        mesh.image = np.asarray(image.convert("RGB"), np.float32) / 255.0
    return mesh
