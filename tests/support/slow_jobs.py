"""Test-only behaviours: a compute job that runs until cancelled, and one that crashes."""

from __future__ import annotations

import time
from pathlib import Path

from py_trees.common import Status
from pydantic import BaseModel, ConfigDict, Field

from pogs_bt.behaviors.base import JobBehaviour, NodeParams, PogsBehaviour
from pogs_bt.jobs import JobContext, ThreadJob
from pogs_bt.plugins import behavior
from pogs_bt.world import WorldBackend, register_backend


@behavior
class SpinUntilCancelled(JobBehaviour):
    type_name = "spin_until_cancelled"
    summary = "Busy compute job that only ends when cancelled; writes a marker file then."

    class Params(NodeParams):
        marker: str = Field(description="File written (with the cancel time) on cancellation.")
        started: str = Field("", description="File written when the job starts.")
        linger_s: float = Field(
            0.0, ge=0, description="Seconds it goes on after the cancel (a slow last step)."
        )

    def make_job(self) -> ThreadJob:
        p = self.params()

        def work(ctx: JobContext) -> None:
            if p.started:
                Path(p.started).write_text(str(time.monotonic()))
            while not ctx.cancelled:
                time.sleep(0.005)
                ctx.report(None, "spinning")
            Path(p.marker).write_text(str(time.monotonic()))
            if p.linger_s:
                time.sleep(p.linger_s)
                Path(p.marker + ".done").write_text(str(time.monotonic()))

        return ThreadJob("spin", work)


@behavior
class Crash(PogsBehaviour):
    type_name = "crash"
    summary = "Raise a ZeroDivisionError on its second tick."

    def initialise(self) -> None:
        self.n = 0

    def update(self) -> Status:
        self.n += 1
        if self.n > 1:
            return Status.SUCCESS if 1 / 0 else Status.FAILURE
        return Status.RUNNING


@behavior
class TrainLike(JobBehaviour):
    type_name = "train_like"
    summary = "A compute job taking a little wall time; sim time must hold still meanwhile."

    class Params(NodeParams):
        seconds: float = Field(0.3, description="Wall seconds of work.")

    def make_job(self) -> ThreadJob:
        seconds = self.params().seconds

        def work(ctx: JobContext) -> str:
            t0 = time.monotonic()
            while time.monotonic() - t0 < seconds:
                ctx.check_cancelled()
                ctx.report((time.monotonic() - t0) / seconds, "training")
                time.sleep(0.01)
            return "model"

        return ThreadJob("train", work)


class SlowStartSettings(BaseModel):
    model_config = ConfigDict(extra="forbid")

    started: str = Field(description="File written when the world starts being set up.")
    delay_s: float = Field(30.0, ge=0, description="How long setting it up takes, s.")


class SlowStartWorld:
    """A world that takes ``delay_s`` to set up (a camera that is slow to open)."""

    def __init__(self, settings: SlowStartSettings, clock) -> None:
        self.clock = clock
        Path(settings.started).write_text(str(time.monotonic()))
        deadline = time.monotonic() + settings.delay_s
        while time.monotonic() < deadline:
            time.sleep(0.01)

    def close(self) -> None:
        """Nothing to release."""


register_backend(
    WorldBackend(
        "slow_start",
        SlowStartSettings,
        lambda settings, mission, clock: SlowStartWorld(settings, clock),
        "Test only: a world slow to set up.",
    )
)
