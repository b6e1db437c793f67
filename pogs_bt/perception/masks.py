"""2D instance masks per view, behind one interface, for the grouping field.

* :class:`SimDetector` turns the simulator's instance map into detections with labels,
  with the errors a real detector (Detic, SAM) makes, all configurable and seeded:
  missed masks, eroded or dilated edges, merged neighbours, so grouping is exercised
  on imperfect masks. It is the one perception-side reader of simulator ground truth,
  by design, and only through ``StereoFrame.extras``.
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


@dataclass
class SimDetectorErrors:
    miss_rate: float = 0.0  # probability that an object's mask is missing in a view
    edge_px: int = 0  # erode (negative) or dilate (positive) every mask by this many pixels
    merge_rate: float = 0.0  # probability that two touching masks come out as one
    min_area_px: int = 30  # smaller visible parts are not detected


class SimDetector(MaskSource):
    """Detections from the simulator's instance ids, with configurable detector errors."""

    def __init__(self, errors: SimDetectorErrors | None = None, seed: int = 0) -> None:
        self.errors = errors or SimDetectorErrors()
        self.rng = np.random.default_rng(seed)

    def detect(self, frame: StereoFrame) -> list[Detection]:
        if "instance" not in frame.extras:
            raise ValueError("SimDetector needs simulator frames (StereoFrame.extras['instance'])")
        inst = frame.extras["instance"]
        labels: dict[int, str] = frame.extras.get("labels", {})
        e = self.errors
        dets: list[Detection] = []
        for iid, label in sorted(labels.items()):
            mask = inst == iid
            if mask.sum() < e.min_area_px or self.rng.random() < e.miss_rate:
                continue
            if e.edge_px:
                k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * abs(e.edge_px) + 1,) * 2)
                op = cv2.dilate if e.edge_px > 0 else cv2.erode
                mask = op(mask.astype(np.uint8), k).astype(bool)
                if mask.sum() < e.min_area_px:
                    continue
            dets.append(Detection(mask, label, 1.0))
        if e.merge_rate > 0 and len(dets) > 1:
            dets = self._merge(dets)
        return dets

    def _merge(self, dets: list[Detection]) -> list[Detection]:
        kernel = np.ones((5, 5), np.uint8)
        out: list[Detection] = []
        used = set()
        for i, a in enumerate(dets):
            if i in used:
                continue
            grown = cv2.dilate(a.mask.astype(np.uint8), kernel).astype(bool)
            for j in range(i + 1, len(dets)):
                if j in used:
                    continue
                b = dets[j]
                if (grown & b.mask).any() and self.rng.random() < self.errors.merge_rate:
                    a = Detection(
                        a.mask | b.mask, a.label if a.mask.sum() >= b.mask.sum() else b.label
                    )
                    used.add(j)
            out.append(a)
        return out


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
