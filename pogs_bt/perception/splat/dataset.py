"""Posed image datasets in the nerfstudio ``transforms.json`` convention.

Keys read: ``fl_x, fl_y, cx, cy, w, h`` (global or per frame), and per frame
``file_path``, ``transform_matrix`` (camera-to-world, OpenGL axes: x right, y up,
z backwards), optional ``depth_file_path`` (16-bit PNG in millimetres, or .npy in
metres) and our ``feature_file_path`` (.npy, H_f x W_f x C teacher features at
their own resolution). ``ply_file_path`` names the seed point cloud. Written
files follow the same rules, so other tools (nerfstudio, gsplat's examples)
read our captures and we read theirs.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass
class Frame:
    image_path: Path
    T_world_camera: np.ndarray  # OpenCV optical frame
    K: np.ndarray
    width: int
    height: int
    depth_path: Path | None = None
    feature_path: Path | None = None
    mask_path: Path | None = None
    ignore_path: Path | None = None  # pixels not of the scene (the robot's own fingers)
    meta: dict = field(default_factory=dict)

    def image(self) -> np.ndarray:
        """RGB float32 [0, 1], (H, W, 3)."""
        img = cv2.imread(str(self.image_path), cv2.IMREAD_COLOR)
        if img is None:
            raise FileNotFoundError(f"cannot read image {self.image_path}")
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB).astype(np.float32) / 255.0

    def depth(self) -> np.ndarray | None:
        """Depth in metres (H, W), 0 where unknown."""
        if self.depth_path is None:
            return None
        if self.depth_path.suffix == ".npy":
            return np.load(self.depth_path).astype(np.float32)
        raw = cv2.imread(str(self.depth_path), cv2.IMREAD_UNCHANGED)
        if raw is None:
            raise FileNotFoundError(f"cannot read depth {self.depth_path}")
        return raw.astype(np.float32) / 1000.0

    def ignore(self) -> np.ndarray | None:
        """(H, W) bool: pixels that show no part of the scene (train on the rest)."""
        if self.ignore_path is None:
            return None
        img = cv2.imread(str(self.ignore_path), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise FileNotFoundError(f"cannot read ignore mask {self.ignore_path}")
        return img > 127

    def features(self) -> np.ndarray | None:
        return None if self.feature_path is None else np.load(self.feature_path).astype(np.float32)

    def masks(self) -> tuple[list[np.ndarray], list[str]]:
        """Instance masks (H, W) bool and their labels ("" when unlabelled); none when absent."""
        if self.mask_path is None:
            return [], []
        with np.load(self.mask_path) as d:
            packed, shape = d["packed"], tuple(d["shape"])
            labels = [str(x) for x in d["labels"]]
        n = int(np.prod(shape))
        flat = np.unpackbits(packed, count=n) if n else np.zeros(0, np.uint8)
        stack = flat.reshape(shape).astype(bool)
        return list(stack), labels


@dataclass
class Dataset:
    root: Path
    frames: list[Frame]
    ply_path: Path | None
    meta: dict

    def split(self, every: int = 8) -> tuple[list[int], list[int]]:
        """Train / held-out view indices: every ``every``-th view is held out."""
        test = [i for i in range(len(self.frames)) if every > 0 and i % every == every // 2]
        train = [i for i in range(len(self.frames)) if i not in test]
        return train, test


def load_dataset(root: str | Path) -> Dataset:
    root = Path(root)
    path = root / "transforms.json" if root.is_dir() else root
    if not path.is_file():
        raise FileNotFoundError(f"no transforms.json in {root}")
    root = path.parent
    meta = json.loads(path.read_text(encoding="utf-8"))
    frames = []
    for i, f in enumerate(meta.get("frames", [])):
        get = lambda k, f=f: f.get(k, meta.get(k))  # noqa: E731
        missing = [k for k in ("fl_x", "fl_y", "cx", "cy", "w", "h") if get(k) is None]
        if missing:
            raise ValueError(f"{path}: frame {i} lacks {missing} (neither per frame nor global)")
        K = np.array([[get("fl_x"), 0, get("cx")], [0, get("fl_y"), get("cy")], [0, 0, 1.0]])
        c2w = np.asarray(f["transform_matrix"], float)
        frames.append(
            Frame(
                image_path=root / f["file_path"],
                T_world_camera=c2w @ GL_TO_CV,
                K=K,
                width=int(get("w")),
                height=int(get("h")),
                depth_path=root / f["depth_file_path"] if f.get("depth_file_path") else None,
                feature_path=root / f["feature_file_path"] if f.get("feature_file_path") else None,
                mask_path=root / f["mask_file_path"] if f.get("mask_file_path") else None,
                ignore_path=root / f["ignore_file_path"] if f.get("ignore_file_path") else None,
                meta={k: v for k, v in f.items() if k not in ("file_path", "transform_matrix")},
            )
        )
    if not frames:
        raise ValueError(f"{path}: no frames")
    ply = root / meta["ply_file_path"] if meta.get("ply_file_path") else None
    return Dataset(root, frames, ply, meta)


def write_frame_files(
    root: Path,
    index: int,
    rgb: np.ndarray,
    depth: np.ndarray | None = None,
    features: np.ndarray | None = None,
) -> dict[str, str]:
    """Write one view's files; returns the frame's path keys (relative to root)."""
    (root / "images").mkdir(parents=True, exist_ok=True)
    entry = {"file_path": f"images/{index:04d}.png"}
    img = rgb if rgb.dtype == np.uint8 else np.clip(rgb * 255, 0, 255).astype(np.uint8)
    cv2.imwrite(str(root / entry["file_path"]), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    if depth is not None:
        (root / "depths").mkdir(exist_ok=True)
        entry["depth_file_path"] = f"depths/{index:04d}.png"
        mm = np.clip(np.nan_to_num(depth) * 1000.0, 0, 65535).astype(np.uint16)
        cv2.imwrite(str(root / entry["depth_file_path"]), mm)
    if features is not None:
        entry.update(write_features(root, index, features))
    return entry


def write_ignore(root: Path, index: int, ignore: np.ndarray) -> dict[str, str]:
    (root / "ignore").mkdir(parents=True, exist_ok=True)
    rel = f"ignore/{index:04d}.png"
    cv2.imwrite(str(root / rel), np.asarray(ignore, np.uint8) * 255)
    return {"ignore_file_path": rel}


def write_features(root: Path, index: int, features: np.ndarray) -> dict[str, str]:
    (root / "features").mkdir(parents=True, exist_ok=True)
    rel = f"features/{index:04d}.npy"
    np.save(root / rel, features.astype(np.float16))
    return {"feature_file_path": rel}


def write_masks(
    root: Path, index: int, masks: list[np.ndarray], labels: list[str]
) -> dict[str, str]:
    """One view's instance masks, bit-packed (masks may overlap, so not an id image)."""
    (root / "masks").mkdir(parents=True, exist_ok=True)
    rel = f"masks/{index:04d}.npz"
    stack = np.stack([np.asarray(m, bool) for m in masks]) if masks else np.zeros((0, 0, 0), bool)
    np.savez_compressed(
        root / rel,
        packed=np.packbits(stack.ravel()),
        shape=np.array(stack.shape),
        labels=np.array(labels, dtype=str),
    )
    return {"mask_file_path": rel}


def update_frames(
    root: Path, entries: dict[int, dict[str, str]], extra: dict | None = None
) -> None:
    """Add keys to frames of an existing transforms.json (features, masks written later)."""
    path = Path(root) / "transforms.json"
    meta = json.loads(path.read_text(encoding="utf-8"))
    for i, e in entries.items():
        meta["frames"][i].update(e)
    meta.update(extra or {})
    path.write_text(json.dumps(meta, indent=1), encoding="utf-8")


def write_transforms(
    root: Path,
    frames: list[dict],
    K: np.ndarray,
    width: int,
    height: int,
    T_world_cameras: list[np.ndarray],
    ply_file: str | None = None,
    extra: dict | None = None,
) -> Path:
    """transforms.json for frames written with :func:`write_frame_files`."""
    out = {
        "camera_model": "OPENCV",
        "fl_x": float(K[0, 0]),
        "fl_y": float(K[1, 1]),
        "cx": float(K[0, 2]),
        "cy": float(K[1, 2]),
        "w": int(width),
        "h": int(height),
        "k1": 0.0,
        "k2": 0.0,
        "p1": 0.0,
        "p2": 0.0,
        **(extra or {}),
    }
    out["frames"] = [
        {**f, "transform_matrix": (np.asarray(T) @ GL_TO_CV).tolist()}
        for f, T in zip(frames, T_world_cameras, strict=True)
    ]
    if ply_file:
        out["ply_file_path"] = ply_file
    path = root / "transforms.json"
    path.write_text(json.dumps(out, indent=1), encoding="utf-8")
    return path
