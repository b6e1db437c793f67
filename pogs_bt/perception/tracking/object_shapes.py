"""Each tracked object's shape in its own frame, measured once from its Gaussians: where a
search puts it (its top and bottom above its frame origin), where it would rest (a
subsample of its points), its middle, and its solid core (for "two objects cannot be in
one place"). The tracker's geometric rules read these; numpy only."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pogs_bt.geometry import rot_z, yaw_of


@dataclass
class ObjectShapes:
    """Per object ``g`` (the tracker's order), in its own frame (m)."""

    scan: list[np.ndarray]  # T_world_obj at the scan: the stance it stands in at rest
    top: list[float]  # 98th percentile of its points' height above the frame origin
    bottom: list[float]  # 2nd percentile
    points: list[np.ndarray]  # (<= 400, 3) a subsample of its Gaussian means
    middle: list[np.ndarray]  # (3,) the mean of its Gaussians
    reach: list[float]  # half the longer side of its footprint
    # (radius well inside its footprint, bottom and top of its solid part above the origin)
    core: list[tuple[float, float, float]]

    @classmethod
    def of(
        cls, model: Any, objects: list[Any], scan: list[np.ndarray], seed: int = 0
    ) -> ObjectShapes:
        """From the scene model's Gaussians of ``objects`` at their scan poses ``scan``
        (kept, not copied: the tracker's one list of them)."""
        means = model.splat.params["means"].detach().cpu().numpy()
        rng = np.random.default_rng(seed)
        shapes = cls(scan, [], [], [], [], [], [])
        for o, T in zip(objects, scan, strict=True):
            loc = (means[o.indices] - T[:3, 3]) @ T[:3, :3]
            z = loc[:, 2]
            shapes.top.append(float(np.percentile(z, 98)))
            shapes.bottom.append(float(np.percentile(z, 2)))
            shapes.points.append(loc[rng.choice(len(loc), min(len(loc), 400), replace=False)])
            shapes.middle.append(loc.mean(0))
            shapes.reach.append(0.5 * float(max(o.size[0], o.size[1])))
            shapes.core.append(
                (
                    0.3 * float(min(o.size[0], o.size[1])),
                    float(np.percentile(z, 10)),
                    float(np.percentile(z, 90)),
                )
            )
        return shapes

    def centre(self, g: int, T: np.ndarray) -> np.ndarray:
        """Object g's centre (the mean of its Gaussians) in the world, at pose T: an
        object's frame origin need not be near its middle."""
        return T[:3, :3] @ self.middle[g] + T[:3, 3]

    def points_at(self, g: int, T: np.ndarray) -> np.ndarray:
        """Object g's point subsample in the world at pose T."""
        return self.points[g] @ T[:3, :3].T + T[:3, 3]

    def up_cos(self, g: int, T: np.ndarray) -> float:
        """Cosine between object g's up axis at pose T and as scanned: 1 standing as it
        was scanned."""
        return float(T[:3, 2] @ self.scan[g][:3, 2])

    def levelled(self, g: int, T: np.ndarray) -> np.ndarray:
        """Object g at pose T with its scanned tilt put back about its centre, its yaw
        kept: how it stands at rest."""
        R0 = self.scan[g][:3, :3]
        R = rot_z(yaw_of(T) - yaw_of(self.scan[g])) @ R0
        centre = self.middle[g]
        out = np.eye(4)
        out[:3, :3] = R
        out[:3, 3] = T[:3, :3] @ centre + T[:3, 3] - R @ centre
        return out
