"""Scene files (YAML) and the live state of a simulated tabletop.

A scene names the table, the objects (label, mesh, scale, pose or ``random``),
the cameras and the light. Object poses are ``T_world_obj`` with world = robot
base; the table top is the plane z = ``table.height``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from pogs_bt.errors import MissionError
from pogs_bt.mission.yamlpos import load_yaml_file, locate_errors, plain
from pogs_bt.paths import PathPolicy, PathRefused
from pogs_bt.sim.meshes import BUILTIN_ASSETS, Mesh, load_mesh_file

BUILTIN_SCENES = Path(__file__).resolve().parent / "scenes"


MAX_MESH_BYTES = 100_000_000  # a mesh file larger than this is refused before it is read
MAX_OBJECTS = 64


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class TableSpec(_Strict):
    size: tuple[float, float] = Field((1.0, 0.9), description="Table top x, y size, m.")
    centre: tuple[float, float] = Field(
        (-0.55, 0.0), description="Table centre x, y, m (base frame)."
    )
    height: float = Field(0.0, description="Table top z, m (the robot base sits on the table).")
    colour: tuple[float, float, float] = (0.78, 0.72, 0.62)


class PoseSpec(_Strict):
    xyz: tuple[float, ...] = Field(description="x, y (resting on what is below) or x, y, z, m.")
    yaw: float = Field(0.0, description="Rotation about world z, rad.")


class ObjectSpec(_Strict):
    label: str = Field(max_length=200, description="The object's name, e.g. 'clothes iron'.")
    mesh: str = Field(
        max_length=1024, description="Built-in asset name or a mesh file (OBJ/PLY/GLB/STL)."
    )
    scale: float = Field(1.0, gt=0, le=20, description="Scale of the mesh.")
    colour: tuple[float, float, float] | None = None
    pose: PoseSpec | Literal["random"] = "random"
    movable: bool = Field(True, description="False for furniture the human never moves.")


class CameraSpec(_Strict):
    width: int = Field(640, ge=16, le=4096, description="Image width, px.")
    height: int = Field(360, ge=16, le=4096, description="Image height, px.")
    hfov_deg: float = Field(84.0, gt=10, lt=170)
    baseline: float = Field(0.12, gt=0, le=1, description="Stereo baseline, m.")
    fps: float = Field(15.0, gt=0, le=240, description="Frames per second.")
    timeout_s: float = Field(
        1.0,
        gt=0,
        le=60,
        description="read() raises a camera fault when no frame came for this long, s.",
    )
    xyz: tuple[float, float, float] | None = Field(None, description="Static camera position.")
    look_at: tuple[float, float, float] | None = Field(None, description="Point it looks at.")
    mount: Literal["static", "wrist"] = "static"


class LightSpec(_Strict):
    direction: tuple[float, float, float] = (0.3, 0.2, -1.0)
    ambient: float = Field(0.4, ge=0, le=1)


class SceneSpec(_Strict):
    scene: str
    description: str = ""
    table: TableSpec = Field(default_factory=TableSpec)
    objects: list[ObjectSpec] = Field(default_factory=list, max_length=MAX_OBJECTS)
    cameras: dict[str, CameraSpec] = Field(
        default_factory=lambda: {
            "static": CameraSpec(xyz=(-1.25, 0.0, 0.6), look_at=(-0.55, 0.0, 0.0)),
            "wrist": CameraSpec(mount="wrist", baseline=0.063, hfov_deg=90.0),
        }
    )
    light: LightSpec = Field(default_factory=LightSpec)


def load_scene(name_or_path: str | Path, paths: PathPolicy | None = None) -> tuple[SceneSpec, Path]:
    """A built-in scene by name, or a scene file; relative mesh paths resolve against it.

    A file is read within the input bounds and, given ``paths`` (a mission's), only
    inside the mission's folders; its problems are a located :class:`MissionError`."""
    path = Path(name_or_path)
    if not path.suffix:  # a built-in scene's name, nothing else
        known = builtin_scene_names()
        if str(name_or_path) not in known:
            raise FileNotFoundError(f"scene '{name_or_path}' not found; built-in scenes: {known}")
        path = BUILTIN_SCENES / f"{name_or_path}.yaml"
    elif paths is not None:
        paths.readable(path, "scene file")
    if not path.is_file():
        known = sorted(p.stem for p in BUILTIN_SCENES.glob("*.yaml"))
        raise FileNotFoundError(f"scene '{name_or_path}' not found; built-in scenes: {known}")
    raw = load_yaml_file(path)
    try:
        spec = SceneSpec.model_validate(plain(raw))
    except ValidationError as exc:
        raise MissionError(locate_errors(exc, raw, model=SceneSpec)) from None
    return spec, path


def builtin_scene_names() -> list[str]:
    return sorted(p.stem for p in BUILTIN_SCENES.glob("*.yaml"))


class SimObject:
    """An object in the world: its mesh (object frame) and its pose."""

    def __init__(self, index: int, spec: ObjectSpec, mesh: Mesh) -> None:
        self.index = index
        self.instance_id = index + 1
        self.label = spec.label
        self.spec = spec
        self.mesh = mesh
        self.movable = spec.movable
        self.T_world_obj = np.eye(4)
        self.held = False

    @property
    def footprint_radius(self) -> float:
        return float(np.max(np.linalg.norm(self.mesh.vertices[:, :2], axis=1)))

    def world_vertices(self) -> np.ndarray:
        return self.mesh.transformed(self.T_world_obj)


def build_objects(
    spec: SceneSpec, scene_dir: Path, paths: PathPolicy | None = None
) -> list[SimObject]:
    """The scene's objects with their meshes; a mesh file is read only inside the scene's
    folder or (given ``paths``) the mission's folders, and only up to MAX_MESH_BYTES."""
    objects = []
    for i, obj in enumerate(spec.objects):
        if obj.mesh in BUILTIN_ASSETS:
            mesh = BUILTIN_ASSETS[obj.mesh]()
        else:
            path = Path(obj.mesh)
            path = path if path.is_absolute() else scene_dir / path
            if not path.is_file():
                raise FileNotFoundError(
                    f"object '{obj.label}': mesh '{obj.mesh}' is neither a built-in asset "
                    f"({', '.join(sorted(BUILTIN_ASSETS))}) nor a file ({path})"
                )
            if paths is not None:
                scene_paths = dataclasses.replace(paths, extra_roots=[scene_dir])
                scene_paths.readable(path, f"object '{obj.label}' mesh")
            if path.stat().st_size > MAX_MESH_BYTES:
                raise PathRefused(
                    f"object '{obj.label}': mesh {path} is larger than {MAX_MESH_BYTES} bytes"
                )
            mesh = load_mesh_file(path)
        if obj.scale != 1.0:
            mesh = mesh.scaled(obj.scale)
        if obj.colour is not None:
            mesh.colour = obj.colour
        objects.append(SimObject(i, obj, mesh))
    return objects
