"""Checks a consumer runs on a camera frame before using it: its age and its image.

Perception data carries its time (``StereoFrame.t``, seconds on the run's clock), so
each consumer refuses a frame older than its own limit (:func:`check_fresh`); a black
image (lens covered, exposure or link failure) or a saturated one (blinding light)
holds nothing to fit, and is refused too (:func:`check_image`). Refusals are
:class:`~pogs_bt.perception.cameras.CameraFault` s naming the camera; consumers share
what they find through a :class:`CameraHealth` per camera, which the tree reads.

numpy only (no py_trees, no pydantic): tracking and its worker processes import it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pogs_bt.perception.cameras import CameraFault, StereoFrame


class StaleFrame(CameraFault):
    """A frame older than the consumer's limit."""

    def __init__(self, camera: str, why: str) -> None:
        super().__init__(camera, why, kind="stale")


class BadImage(CameraFault):
    """A black or saturated image (``kind`` says which)."""


def frame_age(frame: StereoFrame, now: float) -> float:
    """How old ``frame`` is at ``now`` (s, run clock): ``now - frame.t``."""
    return now - frame.t


def check_fresh(
    frame: StereoFrame, now: float, max_age_s: float, consumer: str = "this consumer"
) -> StereoFrame:
    """``frame`` when it is at most ``max_age_s`` old at ``now`` (s); else
    :class:`StaleFrame` naming the camera, the age and ``consumer``'s limit."""
    age = frame_age(frame, now)
    if age > max_age_s:
        raise StaleFrame(
            frame.camera,
            f"frame {age:.2f} s old, over {consumer}'s limit of {max_age_s:.2f} s "
            "(is the camera still streaming?)",
        )
    return frame


@dataclass(frozen=True)
class ImageQuality:
    """When an image is black or saturated; levels are 8-bit (0-255)."""

    dark_level: int = 8  # a pixel is dark when every channel is at or below this level
    bright_level: int = 250  # a pixel is saturated when every channel is at or above it
    max_fraction: float = 0.98  # black (saturated) when more of the pixels are dark (saturated)
    stride: int = 4  # look at every stride-th pixel in each direction (speed; >= 1)

    def __post_init__(self) -> None:
        if not 0 <= self.dark_level < self.bright_level <= 255:
            raise ValueError(
                f"image quality: need 0 <= dark_level < bright_level <= 255, got "
                f"{self.dark_level} and {self.bright_level}"
            )
        if not 0 < self.max_fraction <= 1:
            raise ValueError(
                f"image quality: max_fraction must be in (0, 1], got {self.max_fraction}"
            )
        if self.stride < 1:
            raise ValueError(f"image quality: stride must be at least 1, got {self.stride}")


def image_fault(rgb: np.ndarray, quality: ImageQuality | None = None) -> tuple[str, str] | None:
    """``(kind, why)`` for a black or saturated uint8 image (HxW or HxWx3), else None."""
    q = quality or ImageQuality()
    img = np.asarray(rgb)[:: q.stride, :: q.stride]
    if img.size == 0:
        return "black", "empty image"
    hi = img.max(axis=2) if img.ndim == 3 else img
    lo = img.min(axis=2) if img.ndim == 3 else img
    dark = float(np.mean(hi <= q.dark_level))
    if dark > q.max_fraction:
        return "black", (
            f"black frame: {100 * dark:.1f}% of pixels at level {q.dark_level} or below "
            f"(mean {float(img.mean()):.1f}); is the lens covered or the exposure failing?"
        )
    bright = float(np.mean(lo >= q.bright_level))
    if bright > q.max_fraction:
        return "saturated", (
            f"saturated frame: {100 * bright:.1f}% of pixels at level {q.bright_level} or "
            "above; too much light or exposure?"
        )
    return None


def check_image(frame: StereoFrame, quality: ImageQuality | None = None) -> StereoFrame:
    """``frame`` when its left image is neither black nor saturated; else :class:`BadImage`."""
    fault = image_fault(frame.left, quality)
    if fault is not None:
        raise BadImage(frame.camera, fault[1], kind=fault[0])
    return frame


def check_frame(
    frame: StereoFrame,
    now: float,
    max_age_s: float,
    consumer: str = "this consumer",
    quality: ImageQuality | None = None,
) -> StereoFrame:
    """Both checks: fresh (:func:`check_fresh`), then a usable image (:func:`check_image`)."""
    return check_image(check_fresh(frame, now, max_age_s, consumer), quality)


@dataclass
class CameraHealth:
    """What the consumers of one camera last found, so the tree sees it (``camera_ok``).

    Each consumer's last verdict is kept apart (a tracker and a condition judge the same
    camera at different rates); the camera is at fault while any consumer's last verdict
    is a fault. ``checked_t`` is when a consumer last judged a frame (s, run clock);
    ``fault`` and ``kind`` are the first faulting consumer's (why, and the short tag).
    A frame too old for one consumer's own limit (``stale``) says nothing about the
    camera and is not recorded here.
    """

    camera: str
    checked_t: float | None = None
    verdicts: dict[str, tuple[str, str]] = field(default_factory=dict)  # consumer -> (kind, why)

    @property
    def kind(self) -> str:
        return next((k for k, _ in self.verdicts.values() if k), "")

    @property
    def fault(self) -> str:
        return next((why for k, why in self.verdicts.values() if k), "")

    def report(
        self, now: float, fault: CameraFault | None = None, consumer: str = ""
    ) -> str | None:
        """Record ``consumer``'s verdict at ``now`` (None: the frame was fine). Returns
        ``"camera_fault"`` when the camera's fault begins or changes kind,
        ``"camera_recovered"`` when it ends, else None: the events to record, once per
        episode."""
        if fault is not None and fault.kind == "stale":
            return None
        self.checked_t = now
        before = self.kind
        self.verdicts[consumer] = ("", "") if fault is None else (fault.kind, fault.why)
        after = self.kind
        if after == before:
            return None
        return "camera_fault" if after else "camera_recovered"
