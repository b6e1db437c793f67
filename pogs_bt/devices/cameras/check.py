"""``pogs-bt camera check``: open a real world's cameras and say whether they work.

For each camera: its rectified resolution and baseline, the frames per second it
delivered over a few seconds (its frames' stamps) and those dropped (replaced before
they were read: here, all but the last), how long one frame takes to rectify with its
depth, the
fraction of pixels with depth (the camera's own: what the scan and the tracker read), the
median depth, and a picture ``camera_check_<name>.png``: left, right and depth side by
side, with the depth's colour scale in metres.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pogs_bt.clock import WallClock
from pogs_bt.devices.cameras.config import CameraConfig, open_camera
from pogs_bt.errors import PogsError
from pogs_bt.paths import PathPolicy
from pogs_bt.perception.cameras import CameraFault, StereoFrame


def depth_picture(frame: StereoFrame, depth: np.ndarray, path: Path, far: float = 2.0) -> Path:
    """Left, right and ``depth`` (m; 0: none, drawn black) side by side, with a colour
    scale from 0 to ``far`` m, as a PNG."""
    valid = depth > 0
    scaled = np.clip(depth / far, 0, 1)
    colour = cv2.applyColorMap((255 * (1 - scaled)).astype(np.uint8), cv2.COLORMAP_TURBO)
    colour[~valid] = 0
    h = frame.left.shape[0]
    bar = np.linspace(0, 1, h)[:, None].repeat(24, axis=1)
    bar_colour = cv2.applyColorMap((255 * (1 - bar)).astype(np.uint8), cv2.COLORMAP_TURBO)
    for k in range(5):
        y = int(k * (h - 12) / 4) + 10
        cv2.putText(
            bar_colour, f"{far * k / 4:.1f}", (0, y), cv2.FONT_HERSHEY_PLAIN, 0.7, (255, 255, 255)
        )
    row = np.hstack(
        [
            cv2.cvtColor(frame.left, cv2.COLOR_RGB2BGR),
            cv2.cvtColor(frame.right, cv2.COLOR_RGB2BGR),
            colour,
            bar_colour,
        ]
    )
    cv2.imwrite(str(path), row)
    return path


def check_camera(
    name: str,
    config: CameraConfig,
    paths: PathPolicy,
    seconds: float,
    out_dir: Path,
) -> dict[str, Any]:
    """Open camera ``name``, read it for ``seconds`` (wall), and report (see the module
    docstring); a camera that gives nothing is reported with its fault."""
    clock = WallClock()
    try:
        camera = open_camera(name, config, clock, paths, T_world_mount=lambda: np.eye(4))
    except (PogsError, ValueError, OSError) as exc:  # its report says why; the others go on
        return {"camera": name, "driver": config.driver, "source": config.source,
                "frames": 0, "fault": str(exc)}  # fmt: skip
    frame, fault, stamps = None, "", []
    try:
        start = time.monotonic()
        while time.monotonic() - start < seconds:  # the camera's own rate: its stamps
            t = camera.newest_t()
            if t is not None and (not stamps or t != stamps[-1]):
                stamps.append(t)
            time.sleep(0.2 / camera.fps)
        try:
            began = time.monotonic()
            frame = camera.read()  # rectified, with its depth
            read_s = time.monotonic() - began
        except CameraFault as exc:
            fault = exc.why
        dropped = getattr(camera, "dropped", None)
    finally:
        camera.close()
    report: dict[str, Any] = {
        "camera": name,
        "driver": config.driver,
        "source": config.source,
        "width": camera.intrinsics.width,
        "height": camera.intrinsics.height,
        "fx_px": round(camera.intrinsics.fx, 2),
        "baseline_m": round(camera.baseline, 5),
        "frames": len(stamps),
        "fps": round((len(stamps) - 1) / (stamps[-1] - stamps[0]), 2) if len(stamps) > 1 else None,
        "dropped": dropped,
    }
    if fault:
        report["fault"] = fault
    if frame is None:
        return report
    report["read_s"] = round(read_s, 3)  # one frame rectified, with its depth
    depth = frame.depth if frame.depth is not None else np.zeros(frame.left.shape[:2], np.float32)
    valid = depth > 0
    report["valid_depth"] = round(float(valid.mean()), 3)
    report["median_depth_m"] = round(float(np.median(depth[valid])), 3) if valid.any() else None
    out_dir.mkdir(parents=True, exist_ok=True)
    np.save(out_dir / f"camera_check_{name}_depth.npy", depth)
    report["picture"] = str(depth_picture(frame, depth, out_dir / f"camera_check_{name}.png"))
    return report


def format_report(report: dict[str, Any]) -> str:
    """One camera's report as the lines the command prints."""
    if "width" not in report:  # it did not open
        return (
            f"camera {report['camera']} ({report['driver']}, {report['source']}): {report['fault']}"
        )
    lines = [
        f"camera {report['camera']} ({report['driver']}, {report['source']}): "
        f"{report['width']}x{report['height']} rectified, fx {report['fx_px']} px, "
        f"baseline {1000 * report['baseline_m']:.1f} mm"
    ]
    fps = "n/a" if report["fps"] is None else f"{report['fps']:.1f}"
    lines.append(f"  {report['frames']} frames, {fps} fps, {report['dropped']} dropped")
    if "valid_depth" in report:
        median = report["median_depth_m"]
        lines.append(
            f"  depth on {100 * report['valid_depth']:.0f}% of the pixels, median "
            + ("n/a" if median is None else f"{median:.3f} m")
            + f"; picture {report['picture']}"
        )
    if "fault" in report:
        lines.append(f"  fault: {report['fault']}")
    return "\n".join(lines)
