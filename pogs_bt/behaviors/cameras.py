"""Camera health in the tree: the ``camera_ok`` condition, and :func:`report_camera`,
through which every consumer of a camera (tracking, servo, this condition) records
what it found in its frames, so that one ``camera_fault`` event marks the start of
each fault and one ``camera_recovered`` its end (``events.jsonl``)."""

from __future__ import annotations

from typing import Any

from py_trees.common import Status
from pydantic import Field

from pogs_bt.behaviors.base import Condition, NodeParams, PogsBehaviour
from pogs_bt.perception.cameras import CameraFault
from pogs_bt.perception.frame_checks import CameraHealth, check_image
from pogs_bt.plugins import behavior

IMAGE_FAULTS = ("black", "saturated")


def camera_health(rt: Any, camera: str) -> CameraHealth:
    """The run's health record of ``camera`` (made on first use)."""
    registry: dict[str, CameraHealth] = rt.camera_health
    return registry.setdefault(camera, CameraHealth(camera))


def report_camera(b: PogsBehaviour, camera: str, fault: CameraFault | None) -> None:
    """Record a consumer's verdict on a frame of ``camera`` (None: it was fine) and the
    event it starts or ends, attributed to ``b``."""
    event = camera_health(b.rt, camera).report(b.rt.clock.now(), fault, b.pogs_path)
    if event == "camera_fault" and fault is not None:
        b.emit("camera_fault", camera=camera, fault=fault.kind, why=fault.why)
    elif event == "camera_recovered":
        b.emit("camera_recovered", camera=camera)


@behavior
class CameraOk(Condition):
    type_name = "camera_ok"
    services = ("cameras",)
    summary = "Holds while the camera delivers fresh frames that are neither black nor saturated."

    class Params(NodeParams):
        camera: str = Field("static", description="The camera to check.")
        max_age_s: float = Field(
            1.0, gt=0, description="Its newest frame may be at most this old, s."
        )
        check_image: bool = Field(
            True,
            description="Also fail on a black or saturated image: a consumer's verdict "
            "within max_age_s (tracking, servo), else this node reads and checks a frame.",
        )

    def update(self) -> Status:
        p = self.params()
        cameras = self.rt.service("cameras")
        if p.camera not in cameras:
            self.feedback_message = f"no camera '{p.camera}'; cameras: {', '.join(cameras)}"
            return Status.FAILURE
        camera, now = cameras[p.camera], self.rt.clock.now()
        newest = camera.newest_t()
        if newest is None or now - newest > p.max_age_s:
            why = (
                "no frame yet"
                if newest is None
                else f"no new frame for {now - newest:.2f} s (limit {p.max_age_s:.2f} s)"
            )
            report_camera(self, p.camera, CameraFault(p.camera, why))
            self.feedback_message = f"camera '{p.camera}': {why}"
            return Status.FAILURE
        health = camera_health(self.rt, p.camera)
        if p.check_image:
            judged = (
                health.checked_t is not None
                and now - health.checked_t <= p.max_age_s
                and health.kind in ("", *IMAGE_FAULTS)
            )
            if not judged:  # nobody looked lately: look here (one frame per max_age_s)
                try:
                    check_image(camera.read(p.max_age_s))
                except CameraFault as exc:
                    report_camera(self, p.camera, exc)
                else:
                    report_camera(self, p.camera, None)
            if health.fault:
                self.feedback_message = f"camera '{p.camera}': {health.fault}"
                return Status.FAILURE
        self.feedback_message = f"camera '{p.camera}': frame {now - newest:.2f} s old"
        return Status.SUCCESS
