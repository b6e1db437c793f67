"""The simulator's mask source: its instance map turned into detections with labels,
with the errors a real detector (Detic, SAM) makes, all configurable and seeded (missed
masks, eroded or dilated edges, merged neighbours), so grouping is exercised on
imperfect masks. It reads the truth only through ``StereoFrame.extras`` of simulated
frames."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pogs_bt.perception.cameras import StereoFrame
from pogs_bt.perception.masks import Detection, MaskSource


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
