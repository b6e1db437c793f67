"""Stereo depth behind one interface: OpenCV semi-global matching, or a learned model.

SGBM settings follow OpenCV's recommendations (P1 = 8·3·b², P2 = 32·3·b²) with a
left-right consistency check (disp12MaxDiff), uniqueness and speckle filtering,
so wrong matches become holes (depth 0) rather than wrong depth.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np


def disparities_for(fx: float, baseline: float, min_depth: float = 0.2) -> int:
    """SGBM's disparity range (px, a multiple of 16, 64 to 256) that reaches down to
    ``min_depth`` (m) for a pair with focal length ``fx`` (px) and ``baseline`` (m)."""
    return int(min(256, max(64, np.ceil(fx * baseline / min_depth / 16) * 16)))


class StereoDepth(ABC):
    @abstractmethod
    def depth(self, left: np.ndarray, right: np.ndarray, fx: float, baseline: float) -> np.ndarray:
        """Depth of the left image in metres (float32), 0 where unknown."""


@dataclass
class SGBMStereo(StereoDepth):
    num_disparities: int = 128
    block_size: int = 5
    min_disparity: int = 0
    uniqueness: int = 8
    speckle_window: int = 80
    speckle_range: int = 2
    lr_max_diff: int = 1
    mode: int = cv2.STEREO_SGBM_MODE_SGBM_3WAY

    def __post_init__(self) -> None:
        n = int(np.ceil(self.num_disparities / 16) * 16)
        b = self.block_size
        self._matcher = cv2.StereoSGBM_create(
            minDisparity=self.min_disparity,
            numDisparities=n,
            blockSize=b,
            P1=8 * 3 * b * b,
            P2=32 * 3 * b * b,
            disp12MaxDiff=self.lr_max_diff,
            uniquenessRatio=self.uniqueness,
            speckleWindowSize=self.speckle_window,
            speckleRange=self.speckle_range,
            mode=self.mode,
        )

    def disparity(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        gl = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY) if left.ndim == 3 else left
        gr = cv2.cvtColor(right, cv2.COLOR_RGB2GRAY) if right.ndim == 3 else right
        return self._matcher.compute(gl, gr).astype(np.float32) / 16.0

    def depth(self, left: np.ndarray, right: np.ndarray, fx: float, baseline: float) -> np.ndarray:
        disp = self.disparity(left, right)
        depth = np.zeros_like(disp)
        valid = disp > max(self.min_disparity, 0) + 0.5
        depth[valid] = fx * baseline / disp[valid]
        return depth


class LearnedStereo(StereoDepth):
    """A learned stereo network (e.g. RAFT-Stereo) from a local file: a ``torch.export``
    program (``.pt2``, ``torch.export.save``) or a TorchScript module (``.pt``, the older
    format torch now deprecates).

    It takes (left, right) float tensors of shape (1, 3, H, W) in [0, 255] and returns
    disparity (px) of shape (1, 1, H, W) or (1, H, W). Weights are never downloaded: a
    missing file is a clear error.
    """

    def __init__(self, checkpoint: str | Path, device: str = "cpu") -> None:
        import torch

        path = Path(checkpoint)
        if not path.is_file():
            raise FileNotFoundError(
                f"learned stereo checkpoint not found: {path}. Export a model with "
                "torch.export (torch.export.save, .pt2) and point the camera's "
                "depth_checkpoint at it; or use sgbm."
            )
        self.torch = torch
        self.device = device
        if path.suffix == ".pt2":
            self.model = torch.export.load(str(path)).module().to(device)
        else:
            self.model = torch.jit.load(str(path), map_location=device).eval()

    def depth(self, left: np.ndarray, right: np.ndarray, fx: float, baseline: float) -> np.ndarray:
        torch = self.torch
        to = lambda img: torch.from_numpy(img).permute(2, 0, 1)[None].float().to(self.device)  # noqa: E731
        with torch.no_grad():
            disp = self.model(to(left), to(right)).squeeze().abs().cpu().numpy().astype(np.float32)
        depth = np.zeros_like(disp)
        valid = disp > 0.5
        depth[valid] = fx * baseline / disp[valid]
        return depth
