"""A camera frame prepared for tracking (:class:`Observation`): the encoder's features,
stereo depth and world points at the tracking resolution, the robot's own pixels masked."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import torch

from pogs_bt.perception.splat.model import Camera


@dataclass
class Observation:
    """One frame prepared for tracking: features, depth and camera at tracking size."""

    t: float
    camera: Camera
    features: torch.Tensor  # (H, W, F)
    depth: torch.Tensor  # (H, W) m, 0 unknown
    above_table: torch.Tensor  # (H, W) bool: observed points above the table plane
    points: np.ndarray  # (H, W, 3) world points of the observed depth (nan unknown)
    T_world_camera: np.ndarray
    # (H, W) bool: pixels that may show objects; False where the robot is (self-filter).
    # None: all of them.
    valid: torch.Tensor | None = None
    source: str = ""  # the camera's name (StereoFrame.camera)


def prepare_observation(
    model: Any,
    frame: Any,
    depth: np.ndarray,
    width: int,
    device: torch.device,
    t: float | None = None,
    exclude: np.ndarray | None = None,
) -> Observation:
    """A StereoFrame (and its depth) at the tracking resolution ``width``, for ``model``
    (its encoder makes the features).

    ``exclude``: pixels (frame resolution) that show no object, e.g. the robot itself;
    they carry no evidence (no depth, no features, not foreground).
    """
    K = frame.intrinsics
    stride = getattr(model.encoder(), "stride", 4)
    w = width
    h = round(K.height * w / K.width)
    rgb = frame.left.astype(np.float32) / 255.0 if frame.left.dtype == np.uint8 else frame.left
    if stride <= 4:  # cheap encoders run at the tracking size times their stride
        rgb = cv2.resize(rgb, (w * stride, h * stride), interpolation=cv2.INTER_AREA)
    feats = model.observe_features(rgb)
    if feats.shape[:2] != (h, w):  # learned ones at their own size, resized after
        feats = cv2.resize(feats, (w, h), interpolation=cv2.INTER_LINEAR).reshape(h, w, -1)
    d = cv2.resize(
        np.nan_to_num(depth).astype(np.float32), (w, h), interpolation=cv2.INTER_NEAREST_EXACT
    )
    cam = Camera.from_pose(frame.T_world_camera, K.K, K.width, K.height, device).scaled(w / K.width)
    Kt = cam.K.cpu().numpy()
    T = frame.T_world_camera
    us, vs = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)  # centres, K's convention
    ray = np.stack([(us - Kt[0, 2]) / Kt[0, 0], (vs - Kt[1, 2]) / Kt[1, 1], np.ones_like(us)], -1)
    pts = (ray * d[..., None]) @ T[:3, :3].T + T[:3, 3]
    pts[d <= 0] = np.nan
    valid = None
    if exclude is not None and np.any(exclude):
        ex = cv2.resize(exclude.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA) > 0.01
        d = np.where(ex, 0.0, d).astype(np.float32)
        pts[ex] = np.nan
        valid = torch.as_tensor(~ex, device=device)
    above = (d > 0) & (pts[..., 2] > model.table_z + 0.01)
    return Observation(
        frame.t if t is None else t,
        cam,
        torch.as_tensor(feats, device=device),
        torch.as_tensor(d, device=device),
        torch.as_tensor(above, device=device),
        pts,
        T,
        valid,
        str(getattr(frame, "camera", "") or ""),
    )
