"""A picture of a scene model: captured views beside rendered ones, objects coloured.

One row per view: the captured image, the splat's render from the same camera, and
the render with every object painted its own colour (background dimmed) and named at
its centre. OpenCV only, so it works wherever the model trains.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch

from pogs_bt.perception.splat.dataset import Dataset
from pogs_bt.perception.splat.model import Camera

PALETTE = (
    np.array(
        [
            [230, 25, 75],
            [60, 180, 75],
            [0, 130, 200],
            [245, 130, 48],
            [145, 30, 180],
            [70, 240, 240],
            [240, 50, 230],
            [210, 245, 60],
        ],
        np.float32,
    )
    / 255.0
)


def object_colours(group_ids: torch.Tensor, n_objects: int) -> torch.Tensor:
    """(N, 3) colour per Gaussian: its object's palette colour, grey for the background."""
    cols = torch.full((len(group_ids), 3), 0.25, device=group_ids.device)
    pal = torch.tensor(PALETTE, device=group_ids.device)
    for k in range(n_objects):
        cols[group_ids == k] = pal[k % len(pal)]
    return cols


def _to_bgr8(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(np.clip(img * 255, 0, 255).astype(np.uint8), cv2.COLOR_RGB2BGR)


@torch.no_grad()
def scene_picture(
    model, dataset: Dataset, path: str | Path, views: list[int] | None = None, width: int = 320
) -> Path:
    """Write the picture for ``model`` (a SceneModel) on ``dataset``'s views to ``path``."""
    splat = model.splat
    idx = views if views is not None else np.linspace(0, len(dataset.frames) - 1, 3).astype(int)
    colours = object_colours(splat.group_ids, len(model.objects))
    rows = []
    for i in idx:
        f = dataset.frames[int(i)]
        cam = Camera.from_pose(f.T_world_camera, f.K, f.width, f.height, splat.device)
        cam = cam.scaled(width / f.width)
        out = splat.render([cam])
        rgb = out.rgb[0].clamp(0, 1).cpu().numpy()
        p = splat.params
        from pogs_bt.perception.splat.rasterize import rasterize

        seg = rasterize(
            p["means"],
            p["quats"],
            torch.exp(p["scales"]),
            torch.sigmoid(p["opacities"]),
            cam.viewmat[None],
            cam.K[None],
            cam.width,
            cam.height,
            features=colours,
        ).features[0]
        seg = (0.35 * rgb + 0.65 * seg.cpu().numpy()).clip(0, 1)
        captured = cv2.resize(f.image(), (cam.width, cam.height), interpolation=cv2.INTER_AREA)
        panels = [_to_bgr8(captured), _to_bgr8(rgb), _to_bgr8(seg)]
        K = cam.K.cpu().numpy()
        T = f.T_world_camera
        for o in model.objects:
            c = (o.T_world_obj[:3, 3] - T[:3, 3]) @ T[:3, :3]
            if c[2] <= 0.05:
                continue
            u, v = int(K[0, 0] * c[0] / c[2] + K[0, 2]), int(K[1, 1] * c[1] / c[2] + K[1, 2])
            if 0 <= u < cam.width and 0 <= v < cam.height:
                cv2.putText(
                    panels[2],
                    o.name,
                    (u - 20, v),
                    cv2.FONT_HERSHEY_SIMPLEX,
                    0.35,
                    (255, 255, 255),
                    1,
                    cv2.LINE_AA,
                )
        for img, title in zip(panels, ("captured", "rendered", "objects"), strict=True):
            cv2.putText(
                img,
                title,
                (4, 12),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.4,
                (255, 255, 255),
                1,
                cv2.LINE_AA,
            )
        rows.append(np.concatenate(panels, axis=1))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.concatenate(rows, axis=0))
    return path
