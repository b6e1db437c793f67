"""``pogs-bt sim snapshot``: the static camera's image, depth and instance map side by side."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pogs_bt.clock import SimClock
from pogs_bt.motion.config import RobotSettings
from pogs_bt.perception.cameras import StereoFrame
from pogs_bt.sim.world import SimSettings, SimWorld


def colour_depth(
    depth: np.ndarray, near: float | None = None, far: float | None = None
) -> np.ndarray:
    """Depth as a turbo colour map (RGB uint8); holes black."""
    valid = depth > 0
    if not valid.any():
        return np.zeros((*depth.shape, 3), np.uint8)
    near = float(np.percentile(depth[valid], 1)) if near is None else near
    far = float(np.percentile(depth[valid], 99)) if far is None else far
    norm = np.clip((depth - near) / max(far - near, 1e-6), 0, 1)
    img = cv2.applyColorMap((255 * (1 - norm)).astype(np.uint8), cv2.COLORMAP_TURBO)[:, :, ::-1]
    img[~valid] = 0
    return img


def colour_instances(instance: np.ndarray) -> np.ndarray:
    """A distinct colour per instance id; table grey, robot dark, nothing black."""
    rng = np.random.default_rng(3)
    palette = (rng.random((256, 3)) * 200 + 55).astype(np.uint8)
    img = palette[np.clip(instance, 0, 255) % 256]
    img[instance == 0] = (120, 120, 120)
    img[instance == -2] = (40, 40, 60)
    img[instance == -1] = (0, 0, 0)
    return img


def _label(img: np.ndarray, text: str) -> np.ndarray:
    out = img.copy()
    cv2.putText(out, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA)
    return out


def snapshot_image(frame: StereoFrame) -> np.ndarray:
    depth = frame.depth if frame.depth is not None else frame.extras["true_depth"]
    what = "stereo depth (SGBM)" if frame.depth is not None else "true depth"
    inst = frame.extras["instance"]
    labelled = colour_instances(inst)
    for iid, name in frame.extras["labels"].items():
        ys, xs = np.nonzero(inst == iid)
        if len(xs):
            cv2.putText(
                labelled,
                name,
                (int(xs.mean()) - 20, int(ys.mean())),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.45,
                (255, 255, 255),
                1,
                cv2.LINE_AA,
            )
    return np.concatenate(
        [
            _label(frame.left, f"{frame.camera} left"),
            _label(colour_depth(depth), what),
            _label(labelled, "instances"),
        ],
        axis=1,
    )


def snapshot(
    scene: str, out: Path, camera: str = "static", seed: int = 0, depth: str = "stereo"
) -> Path:
    world = SimWorld(RobotSettings(), SimClock(), SimSettings(scene=scene, depth=depth), seed)
    try:
        if camera not in world.cameras:
            raise KeyError(
                f"scene {scene} has no camera '{camera}'; cameras: {sorted(world.cameras)}"
            )
        frame = world.cameras[camera].read()
    finally:
        world.close()
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), cv2.cvtColor(snapshot_image(frame), cv2.COLOR_RGB2BGR))
    return out
