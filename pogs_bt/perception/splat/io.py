"""Model files: tensors in safetensors, metadata in JSON, and a standard 3DGS PLY export.

A model directory holds ``model.safetensors`` (every parameter plus ``group_ids``)
and ``meta.json`` (format version, preset, backend, SH degree, feature dims, the
training frames' cameras, and whatever the scene model adds). A file written by a
newer format version is refused with a clear message rather than misread.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from pogs_bt.perception.splat.model import GaussianModel
from pogs_bt.perception.splat.ply import write_vertices

FORMAT_VERSION = 1
TENSORS = "model.safetensors"
META = "meta.json"


class ModelFormatError(ValueError):
    pass


def save_model(
    model: GaussianModel, directory: str | Path, meta: dict[str, Any] | None = None
) -> Path:
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().contiguous().cpu() for k, v in model.params.items()}
    tensors["group_ids"] = model.group_ids.detach().cpu().to(torch.int64)
    save_file(tensors, str(directory / TENSORS))
    info = {
        "format_version": FORMAT_VERSION,
        "num_gaussians": model.num_gaussians,
        "sh_degree": model.max_sh_degree,
        "feature_dim": model.feature_dim,
        **(meta or {}),
    }
    (directory / META).write_text(json.dumps(info, indent=1, default=_jsonable), encoding="utf-8")
    return directory


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray | torch.Tensor):
        return np.asarray(value.tolist() if isinstance(value, torch.Tensor) else value).tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot write {type(value).__name__} to meta.json")


def load_meta(directory: str | Path) -> dict[str, Any]:
    path = Path(directory) / META
    if not path.is_file():
        raise FileNotFoundError(f"{directory} is not a splat model (no {META})")
    meta = json.loads(path.read_text(encoding="utf-8"))
    version = int(meta.get("format_version", 0))
    if version > FORMAT_VERSION:
        raise ModelFormatError(
            f"{directory} was written by a newer pogs-bt (model format {version}; this version "
            f"reads up to {FORMAT_VERSION}): upgrade pogs-bt to load it"
        )
    return meta


def load_model(
    directory: str | Path, device: str | torch.device = "cpu"
) -> tuple[GaussianModel, dict]:
    meta = load_meta(directory)
    tensors = load_file(str(Path(directory) / TENSORS), device=str(device))
    group_ids = tensors.pop("group_ids")
    model = GaussianModel(tensors, sh_degree=int(meta["sh_degree"]), group_ids=group_ids)
    return model, meta


def export_ply(model: GaussianModel, path: str | Path) -> Path:
    """The standard 3DGS PLY (x, y, z, nx, ny, nz, f_dc_*, f_rest_*, opacity, scale_*, rot_*)."""
    p = {k: v.detach().cpu().numpy() for k, v in model.params.items()}
    n = len(p["means"])
    cols: dict[str, np.ndarray] = {
        "x": p["means"][:, 0],
        "y": p["means"][:, 1],
        "z": p["means"][:, 2],
        "nx": np.zeros(n),
        "ny": np.zeros(n),
        "nz": np.zeros(n),
    }
    for i in range(3):
        cols[f"f_dc_{i}"] = p["sh0"][:, 0, i]
    rest = p["shN"].transpose(0, 2, 1).reshape(n, -1)  # channel-major, as 3DGS writes it
    for i in range(rest.shape[1]):
        cols[f"f_rest_{i}"] = rest[:, i]
    cols["opacity"] = p["opacities"]
    for i in range(3):
        cols[f"scale_{i}"] = p["scales"][:, i]
    quats = p["quats"] / np.linalg.norm(p["quats"], axis=1, keepdims=True)
    for i in range(4):
        cols[f"rot_{i}"] = quats[:, i]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_vertices(path, {k: np.asarray(v, np.float32) for k, v in cols.items()})
    return path
