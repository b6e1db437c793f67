"""An example pogs-bt plugin package.

Installing it (``pip install -e examples/pogs_bt_example_plugin``) advertises the
module under the entry-point group ``pogs_bt.behaviors``; importing it registers
its node types with the ``@behavior`` decorator, exactly like the built-ins.
A mission may instead name the module under ``plugins:``.
"""

from __future__ import annotations

from py_trees.common import Status
from pydantic import Field

from pogs_bt.behaviors.base import Condition, NodeParams, OutputKey, PogsBehaviour, ReadKey
from pogs_bt.plugins import behavior


@behavior
class Countdown(PogsBehaviour):
    """Count down over several ticks, then write how many ticks it took."""

    type_name = "countdown"
    summary = "Count down from N, one per tick (RUNNING meanwhile), then write N to a key."

    class Params(NodeParams):
        start: int = Field(3, ge=0, description="Ticks to count down.")
        result: OutputKey = Field("countdown_ticks", description="Where the tick count goes.")

    def initialise(self) -> None:
        self.remaining = self.params().start
        self.ticks = 0

    def update(self) -> Status:
        if self.remaining <= 0:
            self.write("result", self.ticks)
            self.feedback_message = f"lift-off after {self.ticks} ticks"
            return Status.SUCCESS
        self.feedback_message = f"{self.remaining}..."
        self.remaining -= 1
        self.ticks += 1
        return Status.RUNNING


@behavior
class IsEven(Condition):
    """Whether an integer on the blackboard is even."""

    type_name = "is_even"
    summary = "Succeed when the integer under `key` is even."

    class Params(NodeParams):
        key: ReadKey = Field(description="Key holding an integer.")

    def update(self) -> Status:
        value = self.read("key")
        self.feedback_message = f"{value} is {'even' if value % 2 == 0 else 'odd'}"
        return Status.SUCCESS if value % 2 == 0 else Status.FAILURE
