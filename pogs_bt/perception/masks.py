"""2D instance masks per view, behind one interface, for the grouping field.

The simulator's detector (its instance map with a real detector's errors) is
:class:`pogs_bt.sim.masks.SimDetector`, offered by the simulated world.

* :class:`TabletopMasks` needs no labels and no ground truth: pixels whose depth lies
  above the table plane, split into connected components (each a candidate object).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import cv2
import numpy as np

from pogs_bt.perception.cameras import StereoFrame


@dataclass
class Detection:
    mask: np.ndarray  # (H, W) bool
    label: str  # "" when the detector has no labels
    score: float = 1.0


class MaskSource(ABC):
    @abstractmethod
    def detect(self, frame: StereoFrame) -> list[Detection]: ...


class TabletopMasks(MaskSource):
    """Label-free masks: depth points above the table plane, split into connected parts."""

    def __init__(
        self,
        plane: np.ndarray,
        min_height: float = 0.008,
        min_area_px: int = 60,
        max_height: float = 0.5,
    ) -> None:
        self.plane = np.asarray(plane, float)  # a x + b y + c z + d = 0, normal up
        self.min_height, self.max_height, self.min_area_px = min_height, max_height, min_area_px

    def detect(self, frame: StereoFrame) -> list[Detection]:
        depth = frame.depth
        if depth is None:
            raise ValueError(f"camera {frame.camera} gave no depth; TabletopMasks needs depth")
        K, T = frame.intrinsics, frame.T_world_camera
        h, w = depth.shape
        us, vs = np.meshgrid(np.arange(w), np.arange(h))
        z = depth
        cam = np.stack([(us - K.cx) / K.fx * z, (vs - K.cy) / K.fy * z, z], axis=-1)
        world = cam @ T[:3, :3].T + T[:3, 3]
        height = world @ self.plane[:3] + self.plane[3]
        above = (z > 0) & (height > self.min_height) & (height < self.max_height)
        above = cv2.morphologyEx(above.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        n, comp = cv2.connectedComponents(above, connectivity=8)
        dets = []
        for k in range(1, n):
            mask = comp == k
            if mask.sum() >= self.min_area_px:
                dets.append(Detection(mask, "", 1.0))
        return dets
